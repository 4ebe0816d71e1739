"""How the procedure reaches a point with the finger: position IK within the arm's limits whose
solutions keep the finger, not the palm or wrist, lowest (:class:`FingerReach`), and the hand's
clearance above the finger pad that decides it (:func:`hand_clearance`).

Position-only IK leaves the hand's orientation free, so a solution may put the palm on the glass
before the finger. Two solvers are there (``ik``):

- ``"posture"`` (the default): :class:`~jaxcal.kinematics.ik_posture.PostureIK` from one rest
  posture (the finger-down solution at the middle of the screen the description expects), with
  the hand's clearance and the tool's orientation in its secondary task: the posture follows the
  target continuously over the area it reaches finger-down, and a target outside it is refused.
- ``"starts"``: the earlier default: from the nearest of many finger-down postures (random
  configurations whose palm and wrist stay 2 cm above the finger pad), pulled lightly toward
  ``home``; a solution on the glass that still leaves the palm too low is solved again from the
  ``RETRY_STARTS`` nearest finger-down postures. Which start is nearest changes from one target
  to the next, and so does the posture (``bench kinematics`` measures both).
- ``"posture+starts"``: ``"posture"`` where it reaches finger-down; elsewhere ``"posture"``
  again from the ``"starts"`` solution, or that solution: it reaches every target either one
  does, and its posture jumps where one family of postures gives way to another.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from jaxcal.errors import check_choice
from jaxcal.kinematics.fk import ForwardKinematics
from jaxcal.kinematics.ik import IKOptions, IKSolver
from jaxcal.kinematics.ik_posture import PostureIK
from jaxcal.robot.description import RobotDescription, load_robot
from jaxcal.robot.servo_table import MotorConfig

#: how far under the glass a target is put [m]: gear play makes the contact height of one
#: descent reproducible only to about +-2 mm (twin), so a target exactly on the glass can miss.
#: The height grid's nodes, M4's physics and the refined targets all press this deep.
PRESS_M = 0.006
#: a descent (reference points, height grid) starts from this far above its first step [m]
DESCENT_CLEARANCE_M = 0.01
#: IK residual [m] below which a point counts as reached (workspace, retries)
WORKSPACE_TOL_M = 5e-4
#: a solution on the glass that leaves the palm too low is solved again from this many
#: finger-down postures nearest to the target (the nearest acceptable one is kept)
RETRY_STARTS = 8
#: the procedure's IK solvers (see the module's text); the first is the default
IK_METHODS = ("posture", "starts", "posture+starts")


def hand_clearance(robot, q, pad_geom: str, clearance_geoms: tuple[str, ...]) -> np.ndarray:
    """How far [m] the lowest point of the hand's other parts (``clearance_geoms``; NICO's: palm,
    wrist, lower arm) lies above the lowest point of the tool's ``pad_geom``, nominal geometry,
    per configuration (n, n_joints); both are the robot description's ``[tool]`` keys."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in clearance_geoms]
    pad = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, pad_geom)
    q = np.atleast_2d(q)
    # the loop only poses the model; the geometry is done on all configurations at once (per
    # configuration in Python it cost ~7 s for the reach's 65,536-posture table)
    z = np.empty((len(q), len(ids) + 1))  # the geoms' centre heights [m], the pad's last
    R2 = np.empty((len(q), len(ids), 3))  # the third rows of the geoms' rotation matrices
    for k, qk in enumerate(q):
        d.qpos[robot.qpos_adr] = qk
        mujoco.mj_kinematics(m, d)
        z[k] = d.geom_xpos[[*ids, pad], 2]
        R2[k] = d.geom_xmat[ids, 6:9]
    low = np.full(len(q), np.inf)
    for j, g in enumerate(ids):
        size = m.geom_size[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            a = np.abs(R2[:, j])
            ext = a[:, 0] * size[0] + a[:, 1] * size[1] + a[:, 2] * size[2]
        else:  # capsule along its z
            ext = np.abs(R2[:, j, 2]) * size[1] + size[0]
        low = np.minimum(low, z[:, j] - ext)
    return low - (z[:, -1] - m.geom_size[pad][0])


def tool_tilt_deg(robot, q, site: str, axis) -> np.ndarray:
    """How far [deg] the tool's ``axis`` (in ``site``'s frame) points away from straight down,
    nominal geometry, per configuration (n, n_joints)."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
    q = np.atleast_2d(q)
    down = np.empty(len(q))
    a = np.asarray(axis, dtype=float)
    for k, qk in enumerate(q):
        d.qpos[robot.qpos_adr] = qk
        mujoco.mj_kinematics(m, d)
        down[k] = -(d.site_xmat[sid].reshape(3, 3) @ a)[2]
    return np.degrees(np.arccos(np.clip(down, -1.0, 1.0)))


@dataclasses.dataclass(frozen=True)
class _Compiled:
    solver: IKSolver
    seeds_q: np.ndarray  # (m, n_joints) finger-down postures
    seeds_tree: cKDTree  # of their fingertip positions


#: the compiled IK per robot model and limits in this process (building one takes seconds)
_COMPILED: dict = {}
#: the posture solvers per compiled IK, rest posture and clearance in this process
_POSTURE: dict = {}


def _compiled(robot, lower, upper, hand: tuple[str, tuple[str, ...]], pointing) -> _Compiled:
    m = robot.mj_model
    fingerprint = b"".join(
        np.ascontiguousarray(a).tobytes()
        for a in (m.body_pos, m.body_quat, m.jnt_axis, m.jnt_pos, m.site_pos, m.key_qpos)
    )
    key = (fingerprint, np.asarray(lower).tobytes(), np.asarray(upper).tobytes(), hand, pointing)
    if key not in _COMPILED:
        home = np.clip(robot.keyframe("home"), lower, upper)
        table = np.clip(robot.sample_configurations(65536, seed=1), lower, upper)
        table = table[hand_clearance(robot, table, *hand) > 0.02]
        if pointing is not None:  # starts with the tool pointing down: the solutions do too
            site, axis, max_tilt = pointing
            table = table[tool_tilt_deg(robot, table, site, axis) <= max_tilt]
        fk = ForwardKinematics(robot)
        solver = IKSolver(
            fk,
            IKOptions(rest_gain=0.05),
            rest_q=home,
            limits=(lower, upper),
            start_table=table,
        )
        tips = np.asarray(fk.position(table), dtype=float)
        _COMPILED[key] = _Compiled(solver, table, cKDTree(tips))
    return _COMPILED[key]


class FingerReach:
    """The procedure's IK for ``robot`` within the arm's limits ``lower``, ``upper`` (n,) [rad];
    a solution counts as finger-lowest when the hand's ``clearance_geoms`` (NICO's: palm, wrist,
    lower arm) stay ``min_clearance_m`` above the ``pad_geom``. ``ik``: one of
    :data:`IK_METHODS` (see the module); ``rest_point`` (3,) [m]: where the ``"posture"``
    solver's rest posture puts the tool (default: ``home``'s posture). Built and compiled once
    per robot model, limits and hand in a process."""

    def __init__(
        self,
        robot,
        lower,
        upper,
        min_clearance_m: float,
        pad_geom: str,
        clearance_geoms: tuple[str, ...],
        pointing: tuple[str, tuple[float, float, float], float] | None = None,
        ik: str = IK_METHODS[0],
        rest_point=None,
    ):
        self.robot, self.min_clearance_m = robot, float(min_clearance_m)
        self.ik = check_choice("IK solver", ik, IK_METHODS)
        self.hand = (str(pad_geom), tuple(clearance_geoms))
        self.pointing = (
            None if pointing is None else (str(pointing[0]), tuple(pointing[1]), float(pointing[2]))
        )
        self._c = _compiled(robot, lower, upper, self.hand, self.pointing)
        self.solver: IKSolver = self._c.solver
        self.fk: ForwardKinematics = self.solver.fk
        self._rest_point = None if rest_point is None else np.asarray(rest_point, float)
        self._posture_ik: PostureIK | None = None

    @property
    def posture_ik(self) -> PostureIK:
        """The ``"posture"`` solver, built on first use (its rest posture: the ``"starts"``
        solution at ``rest_point`` where that is finger-down, else ``home``)."""
        if self._posture_ik is None:
            s = self.solver
            rest = np.clip(self.robot.keyframe("home"), s.lower, s.upper)
            if self._rest_point is not None:
                q, res = self._solve_starts(self._rest_point[None])
                if res[0] < WORKSPACE_TOL_M and self.finger_lowest(q)[0]:
                    rest = q[0]
            key = (id(self._c), rest.tobytes(), self.min_clearance_m)
            if key not in _POSTURE:
                hand = (*self.hand, self.min_clearance_m)
                pointing = None if self.pointing is None else self.pointing[1:]
                _POSTURE[key] = PostureIK(self.fk, rest, s.lower, s.upper, hand, pointing)
            self._posture_ik = _POSTURE[key]
        return self._posture_ik

    @property
    def start_table(self) -> np.ndarray:
        """The finger-down postures (m, n_joints) the solver starts from."""
        return self._c.seeds_q

    def solve(self, points, q_init=None) -> tuple[np.ndarray, np.ndarray]:
        """(q (n, n_joints), residual (n,) [m]) of position IK for ``points`` (n, 3)."""
        res = self.solver.solve(np.asarray(points, float), q_init=q_init)
        return np.asarray(res.q, float), np.asarray(res.residual, float)

    def finger_lowest(self, q) -> np.ndarray:
        """Whether only the finger would meet the glass in configurations ``q`` (n, n_joints),
        and a tool with an axis points down (within its ``max_tilt_deg``)."""
        low = hand_clearance(self.robot, q, *self.hand) >= self.min_clearance_m
        if self.pointing is not None:
            site, axis, max_tilt = self.pointing
            low &= tool_tilt_deg(self.robot, q, site, axis) <= max_tilt
        return low

    def solve_glass(self, points) -> tuple[np.ndarray, np.ndarray]:
        """IK for points on (or just above or below) the glass whose solution keeps the finger
        lowest, by the solver ``ik`` (see the module). Where no solution is finger-lowest, the
        one of least residual stays, and the workspace refuses the point."""
        points = np.asarray(points, float).reshape(-1, 3)
        if self.ik == "starts":
            return self._solve_starts(points)
        q, res = self.posture_ik.solve(points)
        bad = np.flatnonzero(~self.reached(q, res))
        if (
            len(bad) and self.ik == "posture+starts"
        ):  # again from the other solver's solution, which may lie in another basin
            q_s, r_s = self._solve_starts(points[bad])
            q2, r2 = self.posture_ik.solve(points[bad], q_start=q_s)
            ok2, ok_s = self.reached(q2, r2), self.reached(q_s, r_s)
            for j, i in enumerate(bad):
                if ok2[j]:
                    q[i], res[i] = q2[j], r2[j]
                elif ok_s[j] or r_s[j] < res[i]:
                    q[i], res[i] = q_s[j], r_s[j]
        return q, res

    def reached(self, q, res) -> np.ndarray:
        """Whether solutions ``q`` (n, n_joints) with IK residuals ``res`` (n,) [m] reach their
        targets (within ``WORKSPACE_TOL_M``) finger-down."""
        return (res < WORKSPACE_TOL_M) & self.finger_lowest(q)

    def _solve_starts(self, points) -> tuple[np.ndarray, np.ndarray]:
        """The ``"starts"`` solver: where the first solution leaves the palm or wrist too low,
        the point is solved again from the ``RETRY_STARTS`` finger-down postures whose fingertip
        lies nearest, and the nearest start that converges with the finger lowest wins (else the
        first solution stays)."""
        points = np.asarray(points, float).reshape(-1, 3)
        q, res = map(np.array, self.solve(points))  # writable copies
        bad = np.flatnonzero(~self.finger_lowest(q))
        if len(bad):
            c = self._c
            k = min(RETRY_STARTS, len(c.seeds_q))
            _, idx = c.seeds_tree.query(points[bad], k=k)
            idx = np.asarray(idx).reshape(len(bad), k)
            n = len(bad) * k
            size = 1 << max(0, (n - 1).bit_length())  # padded: few distinct shapes to compile
            pts = np.repeat(points[bad], k, axis=0)
            qi = c.seeds_q[idx.ravel()]
            pts = np.r_[pts, np.repeat(pts[:1], size - n, axis=0)]
            qi = np.r_[qi, np.repeat(qi[:1], size - n, axis=0)]
            q2, r2 = self.solve(pts, q_init=qi)
            nj = self.fk.n_joints
            q2, r2 = q2[:n].reshape(len(bad), k, nj), r2[:n].reshape(len(bad), k)
            good = (r2 < WORKSPACE_TOL_M) & self.finger_lowest(q2.reshape(-1, nj)).reshape(
                len(bad), k
            )
            for row, i in enumerate(bad):
                ok = np.flatnonzero(good[row])
                if len(ok):
                    q[i], res[i] = q2[row, ok[0]], r2[row, ok[0]]
        return q, res


def reach_for(
    robot, description: RobotDescription | None = None, ik: str = IK_METHODS[0]
) -> FingerReach:
    """The procedure's finger-down IK on the model ``robot`` of the arm ``description``
    (default: ``nico-right``), as a calibration run aims with it: the model's limits within
    the servos' whole-tick range, the description's tool (the pad, the hand's parts that
    stay above it, by how much) and, for the ``"posture"`` solver (``ik``, one of
    :data:`IK_METHODS`), a rest posture at the middle of the description's screen."""
    desc = description or robot.description or load_robot()
    lower, upper = MotorConfig.from_description(desc).within_limits(robot.lower, robot.upper)
    lower, upper = desc.reach_range(lower, upper)
    t = desc.tool
    pointing = None if t.axis is None else (t.site, t.axis, t.max_tilt_deg)
    rest = None if desc.screen is None else desc.screen.center_m
    return FingerReach(
        robot, lower, upper, t.min_clearance_m, t.pad_geom, t.clearance_geoms, pointing, ik, rest
    )

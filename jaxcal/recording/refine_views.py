"""Rerun recording of a kinematic refinement: a ``.rrd`` file sink, never a viewer or a network
connection. Entities (simulator frame under ``world/``, screen pixels under ``px/``):

- ``cost`` and ``params/<group>/<name>`` (with ``.../lower`` and ``.../upper``, the 95 % band,
  when standard deviations are given) on the ``iteration`` timeline, shown in degrees and
  millimetres (the unit is in each series' name);
- ``world/screen/plane``, ``world/screen/axes`` and ``px/screen`` (the screen's border), static;
- ``px/<stage>/`` and ``world/<stage>/`` (``stage``: ``before`` / ``after``): the measured touches
  (``measured``), arrows measured -> predicted (``residual``) coloured by the error on the fixed
  scale 0 .. :data:`ERROR_SCALE_MM`, the misses (``misses``: predicted where nothing was
  measured; ``world/<stage>/predicted`` instead when only predicted points are given);
  ``errors/<stage>_mm`` one scalar per touch on the ``touch`` timeline;
- ``world/arm/nominal`` (a grey ghost) and ``world/arm/refined`` (its own colours): the arm's
  meshes (:mod:`jaxcal.recording.arm_visual`) posed by both models at the same joints, with
  their fingertips;
- ``px/error_map``: the predicted error over the screen, coloured by its 95 % point.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from jaxcal.errors import ShapeError, check_choice
from jaxcal.recording.arm_visual import arm_visual, body_poses, log_arm, log_arm_pose
from jaxcal.recording.run_recording import Recording, log_screen, recording_id
from jaxcal.recording.run_recording import error_colors as touch_error_colors
from jaxcal.refine.groups import UNITS, parameter_names
from jaxcal.refine.iterations import IterationLog

TIMELINE = "iteration"
TOUCH_TIMELINE = "touch"
STAGES = ("before", "after")
#: the colour scale of touch errors: 0 mm (blue) .. this (red) and above [mm]
ERROR_SCALE_MM = 10.0
#: display unit and factor per stored unit (rad -> deg, m -> mm); others are shown as stored
DISPLAY = {"rad": ("deg", 180.0 / np.pi), "m": ("mm", 1e3), "rad/(N m)": ("deg/(N m)", 180 / np.pi)}
#: one colour per parameter of a group, repeated past ten (tab10)
PALETTE = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ],
    np.uint8,
)


def error_colors(err_mm, scale_mm: float = ERROR_SCALE_MM) -> np.ndarray:
    """RGB colours (k, 3) uint8 of errors [mm] on the fixed scale 0 .. ``scale_mm`` (the
    refinement's scale; the touches' ramp, :func:`jaxcal.recording.run_recording.error_colors`)."""
    return touch_error_colors(err_mm, scale_mm)


def refine_series(groups, root: str = ""):
    """The refinement's time-series views: the cost and one per parameter group (its unit in
    the name); ``root``: where the entities lie (``/refinement`` in a run's recording)."""
    import rerun.blueprint as rrb

    params = [
        rrb.TimeSeriesView(
            origin=f"{root}/params/{g}", name=f"refinement: {g} [{DISPLAY.get(u, (u,))[0]}]"
        )
        for g, u in groups
    ]
    return [rrb.TimeSeriesView(origin=f"{root}/cost", name="refinement cost"), *params]


def _blueprint(groups):
    import rerun.blueprint as rrb

    cost, *params = refine_series(groups)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="/world", name="simulator frame"),
                rrb.Spatial2DView(origin="/px", name="screen pixels"),
            ),
            rrb.Vertical(
                cost,
                rrb.Tabs(*params, name="parameters"),
                rrb.TimeSeriesView(origin="/errors", name="touch error [mm]"),
                row_shares=[1, 2, 1],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class RefineRecorder:
    """Writes a refinement's recording to ``path`` (``recording_id``: a short name of the run).

    ``names``, ``units``, ``groups``: per scalar parameter its readable name
    (``"joint_offset[r_elbow_y]"``), its unit (``"rad"``, ``"m"``, ``"-"``) and its group.
    """

    def __init__(
        self,
        path,
        recording_id: str,
        names: list[str],
        units: list[str],
        groups,
        recording: Recording | None = None,
    ):
        import rerun as rr

        if not len(names) == len(units) == len(groups):
            raise ShapeError(
                f"names, units and groups differ in length: {len(names)}, {len(units)}, "
                f"{len(groups)} (one of each per scalar parameter)"
            )
        self.rr = rr
        self.path = None if path is None else Path(path)
        self.names, self.units, self.groups = list(names), list(units), list(groups)
        shown = [DISPLAY.get(u, (u, 1.0)) for u in self.units]
        self.shown_units = [s[0] for s in shown]
        self.scale = np.array([s[1] for s in shown], float)
        esc = rr.escape_entity_path_part
        self.recording = recording  # None: a file of its own; else logs as its refinement phase
        self.entities = [
            self._e(f"params/{esc(g)}/{esc(n)}") for g, n in zip(self.groups, self.names)
        ]
        rank = [self.groups[:i].count(g) for i, g in enumerate(self.groups)]
        self.colors = PALETTE[np.array(rank, int) % len(PALETTE)]
        first: dict[str, str] = {}  # each group's unit, groups in order of appearance
        for g, u in zip(self.groups, self.units):
            first.setdefault(g, u)
        if recording is not None:
            self.rec = recording.rec
        else:
            self.rec = rr.RecordingStream("jaxcal-refine", recording_id=recording_id)
            self.rec.save(str(self.path), default_blueprint=_blueprint(first.items()))
            self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.log(
            self._e("cost"), rr.SeriesLines(names="cost", colors=[230, 230, 230]), static=True
        )
        for e, n, u, c in zip(self.entities, self.names, self.shown_units, self.colors):
            self.rec.log(e, rr.SeriesLines(names=f"{n} [{u}]", colors=c, widths=2), static=True)
        self._band = False

    def _e(self, path: str) -> str:
        """The entity ``path`` of the refinement's own file, or of its phase in a run's
        recording (``world/...`` -> ``world/refinement/...``, ``cost`` -> ``refinement/cost``)."""
        if self.recording is None:
            return path
        space, _, rest = path.partition("/")
        if space in ("world", "px", "errors") and rest:
            return f"{space}/refinement/{rest}"
        return f"refinement/{path}"

    # -- static -----------------------------------------------------------------------------------
    def screen(self, origin, u, v, resolution_px) -> None:
        """The screen: its pixel origin ``origin`` [m] and pixel axes ``u``, ``v`` [m / px] in
        the simulator frame; ``resolution_px`` (width, height)."""
        rr, rec = self.rr, self.rec
        log_screen(rr, rec, origin, u, v, resolution_px)
        w, h = resolution_px
        px = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
        rec.log(
            self._e("px/screen"),
            rr.LineStrips2D([np.r_[px, px[:1]]], colors=[200, 200, 200]),
            static=True,
        )

    def touches(
        self,
        stage: str,
        measured_px,
        predicted_px,
        err_mm,
        measured_world=None,
        predicted_world=None,
    ) -> None:
        """One stage's touches: measured and predicted pixels (k, 2) (NaN rows of ``measured_px``
        are misses), their errors [mm] (k,) and, if given, the same points in the simulator
        frame (k, 3) [m] (only ``predicted_world``: the predicted points, coloured by error)."""
        check_choice("stage", stage, STAGES)
        rr, rec = self.rr, self.rec
        err = np.asarray(err_mm, float).reshape(-1)
        pairs = [("px", measured_px, predicted_px, rr.Points2D, rr.Arrows2D, 4.0)]
        if predicted_world is not None:
            meas_w = measured_world
            if meas_w is None:  # no arrows: the predicted points alone
                meas_w = np.full_like(np.asarray(predicted_world, float), np.nan)
            pairs.append(("world", meas_w, predicted_world, rr.Points3D, rr.Arrows3D, 2e-3))
        for root, meas, pred, points, arrows, radius in pairs:
            meas, pred = np.asarray(meas, float), np.asarray(pred, float)
            seen = np.all(np.isfinite(pred), axis=1)
            hit = np.all(np.isfinite(meas), axis=1) & seen
            base = self._e(f"{root}/{stage}")
            if measured_world is None and root == "world":
                col = error_colors(err[seen])
                rec.log(
                    f"{base}/predicted", points(pred[seen], radii=radius, colors=col), static=True
                )
                continue
            rec.log(
                f"{base}/measured",
                points(meas[hit], radii=radius, colors=[255, 255, 255]),
                static=True,
            )
            rec.log(
                f"{base}/residual",
                arrows(
                    origins=meas[hit], vectors=pred[hit] - meas[hit], colors=error_colors(err[hit])
                ),
                static=True,
            )
            if (seen & ~hit).any():
                rec.log(
                    f"{base}/misses",
                    points(pred[seen & ~hit], radii=2 * radius, colors=[255, 0, 255]),
                    static=True,
                )
        ok = np.flatnonzero(np.isfinite(err))
        rec.send_columns(
            self._e(f"errors/{stage}_mm"),
            indexes=[rr.TimeColumn(TOUCH_TIMELINE, sequence=ok)],
            columns=rr.Scalars.columns(scalars=err[ok]),
        )

    def arms(self, robot, refined_mj_model, q, site: str) -> None:
        """The arm posed at the commanded joints ``q`` (n,) [rad] by the nominal model of
        ``robot`` (a :class:`jaxcal.robot.model.RobotModel`; a grey ghost) and by the refined
        ``refined_mj_model`` (in the arm's colours): its meshes and the tool's ``site``."""
        rr, rec = self.rr, self.rec
        visual = arm_visual(robot)
        for kind, model, color in (
            ("nominal", robot.mj_model, [160, 160, 160, 90]),
            ("refined", refined_mj_model, None),
        ):
            root = self._e(f"world/arm/{kind}")
            log_arm(rr, rec, visual, root, color)
            pos, quat, tip = _posed(model, q, robot.joint_names, site)
            log_arm_pose(rr, rec, model, pos[0], quat[0], root)
            if len(tip):
                rec.log(
                    f"{root}/fingertip",
                    rr.Points3D(tip, radii=3e-3, colors=[255, 140, 0] if color is None else color),
                    static=True,
                )

    def error_map(self, grid_px, mean_mm, p95_mm) -> None:
        """The predicted error over the screen at the pixels ``grid_px`` (k, 2): mean and 95 %
        point [mm] (k,), coloured by the 95 % point (NaN cells, unreachable, are left out)."""
        rr = self.rr
        grid = np.asarray(grid_px, float).reshape(-1, 2)
        mean, p95 = (np.asarray(a, float).reshape(-1) for a in (mean_mm, p95_mm))
        ok = np.all(np.isfinite(grid), axis=1) & np.isfinite(p95)
        labels = [f"mean {m:.2f} mm, 95 % {p:.2f} mm" for m, p in zip(mean[ok], p95[ok])]
        self.rec.log(
            self._e("px/error_map"),
            rr.Points2D(
                grid[ok],
                radii=_spacing(grid) / 2,
                colors=error_colors(p95[ok]),
                labels=labels,
                show_labels=False,
                draw_order=-1.0,
            ),
            static=True,
        )

    # -- per iteration ----------------------------------------------------------------------------
    def iteration(self, step: int, cost: float, value, sd=None) -> None:
        """One iteration: its cost and parameter values (p,) (and standard deviations (p,))."""
        self.iterations(
            [step],
            [cost],
            np.reshape(value, (1, -1)),
            None if sd is None else np.reshape(sd, (1, -1)),
        )

    def iterations(self, steps, costs, values, sds=None) -> None:
        """Many iterations at once: steps (k,), costs (k,), values (k, p), standard deviations
        (k, p) in the parameters' own units."""
        rr, rec = self.rr, self.rec
        steps = np.asarray(steps, np.int64).reshape(-1)
        values = np.asarray(values, float).reshape(len(steps), -1)
        if values.shape[1] != len(self.names):
            raise ShapeError(f"values have {values.shape[1]} columns, expected {len(self.names)}")
        values = values * self.scale
        time = [rr.TimeColumn(TIMELINE, sequence=steps)]
        rec.send_columns(self._e("cost"), indexes=time, columns=rr.Scalars.columns(scalars=costs))
        band = None
        if sds is not None:
            band = 1.96 * np.asarray(sds, float).reshape(values.shape) * self.scale
            self._log_band_styles()
        for j, e in enumerate(self.entities):
            rec.send_columns(e, indexes=time, columns=rr.Scalars.columns(scalars=values[:, j]))
            if band is not None:
                for side, sign in (("lower", -1), ("upper", 1)):
                    rec.send_columns(
                        f"{e}/{side}",
                        indexes=time,
                        columns=rr.Scalars.columns(scalars=values[:, j] + sign * band[:, j]),
                    )

    def _log_band_styles(self) -> None:
        if self._band:
            return
        self._band = True
        rr = self.rr
        for e, n, u, c in zip(self.entities, self.names, self.shown_units, self.colors):
            light = ((c.astype(float) + 255) / 2).astype(np.uint8)
            for side in ("lower", "upper"):
                self.rec.log(
                    f"{e}/{side}",
                    rr.SeriesLines(names=f"{n} 95 % {side} [{u}]", colors=light, widths=1),
                    static=True,
                )

    def close(self) -> None:
        """Flush everything to the file and close it (a run's recording stays open)."""
        self.rec.flush()
        if self.recording is None:
            self.rec.disconnect()


def record_fit(log: IterationLog, path, recording: Recording | None, sd=None) -> RefineRecorder:
    """A recorder of the fit ``log`` followed (its own file at ``path``, or ``recording``'s
    refinement phase) with every iteration logged (``sd``: the parameters' posterior sd, drawn
    as a 95 % band); the caller logs more and closes it."""
    m = log.refinement.model
    names = parameter_names(m.groups, m.joint_names, m.bodies)
    groups = [g for g in m.groups for _ in range(int(np.prod(m.shapes[g])))]
    units = [UNITS[g] for g in groups]
    rec = RefineRecorder(path, recording_id("refine"), names, units, groups, recording)
    steps = np.array([h[0] for h in log.rows])
    values = np.stack([h[2] for h in log.rows])
    sds = None if sd is None else np.broadcast_to(sd, values.shape)
    rec.iterations(steps, np.array([h[1] for h in log.rows]), values, sds)
    return rec


def _posed(model, q, joint_names, site: str):
    """The bodies of ``model`` posed at ``q`` (of ``joint_names``; see
    :func:`jaxcal.recording.arm_visual.body_poses`) and the tool's ``site`` [m]."""
    adr = np.array([int(model.joint(n).qposadr[0]) for n in joint_names])
    data = mujoco.MjData(model)
    pos, quat = body_poses(model, data, adr, np.asarray(q, float))
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    tip = data.site_xpos[[i]].copy() if i >= 0 else np.empty((0, 3))
    return pos, quat, tip


def _spacing(grid) -> float:
    """The smallest step between distinct grid coordinates [px] (a guess of 20 px if none)."""
    steps = [np.diff(np.unique(np.round(c[np.isfinite(c)], 6))) for c in grid.T]
    steps = np.concatenate([s[s > 0] for s in steps])
    return float(steps.min()) if len(steps) else 20.0

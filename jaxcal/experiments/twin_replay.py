"""The twin on the real NICO's recorded goals: replay them through the physics, and tune the
servos until the twin's read-backs err like the real ones (stage 2 of the default profile's fit,
``python -m jaxcal.experiments.twin_fit``, which also fits the geometry).

- :func:`replay_goals` / :func:`replay`: drive the twin to joint goals, each from ``home`` via a
  pose 3 cm above, and record its first touch, read-back and touch-down joints;
  :func:`driver_replay`: the same moves through ``make_twin``'s arm, as a calibration drives it;
- :func:`tune_servos`: each servo's margin (error band beyond the gear play, seen by the
  encoder) set until the twin's per-joint median |goal - read-back| over the 245 two-second
  goals matches the real one; a joint that errs more than the real one even without margin gets
  stiffer (never softer than the MJCF's stiffness); gear play and noise stay as set;
- :func:`match_readback_spread`: each encoder's noise lowered until the twin's read-backs at
  nearly the same goals lie no further apart than the real ones (:func:`near_pairs`,
  :func:`readback_spread_deg`): the noise enters every move the driver plans from a read-back;
- :data:`NOISE_BASE`: what the fit does not estimate; :func:`train_mask`: the rows it is fitted
  on (grid and line sessions, 125 rows; the random-quadrant sessions, 120 rows, are held out for
  ``python -m jaxcal.bench twin_fidelity``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from jaxcal.backends.twin import make_twin
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.backends.twin.reality import TwinReality
from jaxcal.data.nico2d import Nico2sRuns, rad_to_nico_deg
from jaxcal.kinematics import ForwardKinematics, IKSolver
from jaxcal.robot import load_nico

#: two 2-s rows are "the same goal" when their joint goals agree within this on every joint [deg]
PAIR_DEG = 0.5

#: What the fit does not estimate (our estimates, see docs/twin_profile.md): read-back noise
#: 0.03 deg (below one encoder tick; shoulder_z: see below), touch noise 1 px, gear play 0.17 deg on
#: the arm joints and 0.06 deg on the wrists, set-point overshoot 0.02 s x speed, a finger that
#: gives way 1 mm per newton along its axis (NICO's printed, tendon-driven finger; without it the
#: arm cannot come as close to its goals as the real read-backs show while the finger presses on
#: the glass). shoulder_z: the real touches follow its *goal* better than its read-back (a
#: kinematic fit with the goal in its place: 3.8 mm held out against 4.4 mm), so most of its
#: 0.21 NICO deg median |goal - read-back| goes on the encoder as noise during the fit (std 0.31
#: deg, whose median magnitude is 0.21; stage 2 leaves a 0.12-deg margin on the link). A
#: stand-in: the real deviation is 0.7-3 deg where the finger presses hard and about 0
#: elsewhere. The last stage (:func:`match_readback_spread`) then lowers it to what the real
#: encoders show at nearly the same goals (0.00242 rad for the default profile).
NOISE_BASE = TwinProfile.nominal().replace(
    joints={"readback_noise_rad": [0.0054] + [0.0005] * 5},
    geometry={"finger_stiffness_n_per_m": 1000.0},
    servo={"deadband_rad": [0.003, 0.003, 0.003, 0.003, 0.001, 0.001], "overshoot_s": [0.02] * 6},
    screen={"touch_noise_px": 1.0},
)


def train_mask(runs: Nico2sRuns) -> np.ndarray:
    """Grid and line sessions: the rows the profile is fitted on."""
    return np.array([not s.startswith("random") for s in runs.session])


def approach_poses(q_goal: np.ndarray, lift_m: float = 0.03) -> np.ndarray:
    """Joint goals ``lift_m`` above each goal's fingertip (nominal model), near the goal in joint
    space: the finger comes down from above, as the calibration procedure moves it."""
    robot = load_nico()
    fk = ForwardKinematics(robot)
    above = np.asarray(fk.position(q_goal), dtype=float) + np.array([0.0, 0.0, lift_m])
    res = IKSolver(fk).solve(above, q_init=q_goal)
    return np.asarray(res.q, dtype=float)


class Replay(NamedTuple):
    """What :func:`replay_goals` gives, per goal row."""

    touch_px: np.ndarray  # (n, 2) first touch of the descent, NaN for a miss
    q_read: np.ndarray  # (n, 6) [rad] encoder read-back after the move
    q_contact: np.ndarray  # (n, 6) [rad] commanded-space joints at that touch, NaN for a miss


def replay_goals(
    profile: TwinProfile, q_goal: np.ndarray, duration: float = 2.0, seed: int = 0
) -> Replay:
    """Drive the twin to each joint goal [rad] (n, 6): from ``home`` to a pose 3 cm above the goal,
    then down to the goal in ``duration`` seconds."""
    reality = TwinReality(profile, seed=seed)
    home = reality.model.key_qpos[0][reality.qadr]
    above = approach_poses(q_goal)
    touches = np.full((len(q_goal), 2), np.nan)
    q_contact = np.full((len(q_goal), 6), np.nan)
    q_read = np.empty((len(q_goal), 6))
    for i, q in enumerate(q_goal):
        for target in (home, above[i]):
            reality.move(target, np.abs(target - reality.setpoint) / duration, duration)
        reality.touches.clear()
        report = reality.move(q, np.abs(q - reality.setpoint) / duration, duration)
        q_read[i] = reality.read_encoder()
        if report.touches:
            touches[i] = (report.touches[0].px, report.touches[0].py)
            q_contact[i] = report.touch_q[0]
    return Replay(touches, q_read, q_contact)


def driver_replay(
    profile: TwinProfile, q_goal: np.ndarray, seed: int, duration: float = 2.0
) -> np.ndarray:
    """The touches [px] (n, 2; NaN: none) of the joint goals [rad] (n, 6) driven as a calibration
    drives the twin: through ``make_twin``'s arm, whose speeds come from its read-back as a
    Dynamixel driver computes them (:func:`replay_goals` gives the speeds from the set-points),
    each goal from ``home`` via a pose 3 cm above; ``seed``: the twin's noise seed."""
    arm, screen = make_twin(profile, seed=seed)
    try:
        home = arm.read_joints()
        above = approach_poses(q_goal)
        touches = np.full((len(q_goal), 2), np.nan)
        for i, q in enumerate(q_goal):
            arm.move_to(home, duration)
            arm.move_to(above[i], duration)
            screen.flush()
            arm.move_to(q, duration)
            touch = screen.wait_touch(0.5)
            if touch is not None:
                touches[i] = (touch.px, touch.py)
        return touches
    finally:
        arm.close()


def replay(profile: TwinProfile, runs: Nico2sRuns, duration: float = 2.0, seed: int = 0) -> Replay:
    """:func:`replay_goals` on the recorded goals of ``runs``."""
    return replay_goals(profile, runs.q_goal, duration, seed)


def tune_servos(profile: TwinProfile, runs: Nico2sRuns, rounds: int = 4) -> TwinProfile:
    """Stage 2: each servo's margin (the error band it leaves, seen by the encoder) set so the
    twin's median |goal - read-back| per joint matches the real one; a joint that errs more
    than the real one even without margin gets stiffer (never softer than the MJCF's nominal
    stiffness, so that gravity sag stays physical)."""

    def medians(q_read):
        return np.median(np.abs(rad_to_nico_deg(runs.q_goal) - rad_to_nico_deg(q_read)), axis=0)

    real = medians(runs.q_read)
    deg_per_rad = rad_to_nico_deg(np.ones((1, 6)))[0]  # NICO degrees per radian, per joint
    for _ in range(rounds):
        twin = medians(replay(profile, runs).q_read)
        margin = profile.get("servo", "margin_rad") + (real - twin) / deg_per_rad
        kp = profile.get("servo", "kp")
        # a joint that errs more than the real one with no margin left is too soft: stiffer
        # (never softer than nominal: a soft servo sags where the real one does not)
        stiffer = (margin < 0) & (twin > real)
        ratio = np.clip(np.maximum(twin, 0.02) / np.maximum(real, 0.02), 1.0, 4.0)
        kp = np.where(stiffer, np.clip(kp * ratio, 1.0, 2000.0), kp)
        profile = profile.replace(
            servo={
                "margin_rad": [float(x) for x in np.clip(margin, 0, 0.05)],
                "kp": [float(x) for x in kp],
            }
        )
    return profile


def near_pairs(q_goal: np.ndarray, within_deg: float = PAIR_DEG) -> list[tuple[int, int]]:
    """Pairs of rows whose joint goals [rad] (n, k) agree within ``within_deg`` on every joint."""
    return sorted(cKDTree(np.degrees(q_goal)).query_pairs(within_deg, p=np.inf))


def readback_spread_deg(q_goal, q_read, pairs) -> np.ndarray:
    """|read-back difference - goal difference| [deg] per pair (rows of ``pairs``) and joint:
    how differently the encoders read at (nearly) the same goals."""
    i, j = np.array(pairs).T
    return np.degrees(np.abs((q_read[i] - q_read[j]) - (q_goal[i] - q_goal[j])))


def match_readback_spread(
    profile: TwinProfile, runs: Nico2sRuns, rounds: int = 8
) -> tuple[TwinProfile, dict]:
    """Last stage: each joint's read-back noise lowered (never raised) until the twin's median
    read-back spread over the real data's near pairs (:func:`near_pairs`) is at most the real
    one. A Dynamixel driver plans every move's speeds from the read-back, so an encoder noisier
    than the real one makes the twin land where the real arm would not: what the real encoders
    show at the same goals bounds the noise. Bisection per joint on the noise in
    ``[0, profile's]``: the replay's speeds come from its set-points and its noise draws are
    fixed per time step, so the spread grows with the noise and nothing else moves.

    Returns:
        (profile, report): report has the real and the twin's spreads [deg] before and after
        and the noise [rad] per joint."""
    pairs = near_pairs(runs.q_goal)
    real = np.median(readback_spread_deg(runs.q_goal, runs.q_read, pairs), 0)

    def spread(noise):
        p = profile.replace(joints={"readback_noise_rad": [float(x) for x in noise]})
        return np.median(readback_spread_deg(runs.q_goal, replay(p, runs).q_read, pairs), 0)

    hi = np.asarray(profile.get("joints", "readback_noise_rad"), float)
    before = spread(hi)
    lower = before > real  # only these joints' noise comes down
    lo = np.zeros_like(hi)
    for _ in range(rounds if lower.any() else 0):
        mid = np.where(lower, 0.5 * (lo + hi), hi)
        over = spread(mid) > real
        hi = np.where(lower & over, mid, hi)
        lo = np.where(lower & ~over, mid, lo)
    noise = np.where(lower, lo, hi)  # the largest noise tried whose spread stays at the real's
    out = profile.replace(
        joints={"readback_noise_rad": [float(np.floor(x * 1e5) / 1e5) for x in noise]}
    )
    report = {
        "pairs": len(pairs),
        "real_spread_deg": real.round(3).tolist(),
        "twin_spread_before_deg": before.round(3).tolist(),
        "twin_spread_after_deg": spread(out.get("joints", "readback_noise_rad")).round(3).tolist(),
        "readback_noise_rad": out.get("joints", "readback_noise_rad").tolist(),
    }
    return out, report

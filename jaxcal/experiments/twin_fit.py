"""Fit the twin's default profile to the real NICO measurements (nico-2d-calibration, 2-s runs).

Four stages, reproducible with ``python -m jaxcal.experiments.twin_fit -o PROFILE.toml``:

1. **Geometry** (:func:`fit_geometry`): the kinematic identification of :mod:`jaxcal.refine`
   (:class:`~jaxcal.refine.TouchModel`, Levenberg-Marquardt through the chain FK in float64).
   The real touch pixel of each training row is predicted from the fingertip
   ``FK(gain * q_read + offset)`` of the *read-back* joints, through the screen's pose and a
   pixel pitch per axis; the fitted groups are :data:`FIT_GROUPS` (joint offsets and gains, the
   origins of the four links :data:`FIT_BODIES`, fingertip, screen position and rotation, pixel
   pitch). Residuals: the touch error on the glass, the pad's distance from resting on the glass
   (weight :data:`PLANE_WEIGHT`), a one-sided term that makes the pad of every *goal* reach
   :data:`GOAL_PRESS_MM` into the surface (every recorded goal produced a touch), and Gaussian
   priors (:data:`PRIOR_SD`: joint offsets 0.05 rad, gains 0.03, fingertip 5 mm, link origins
   3 mm, screen position 5 cm, rotation 0.1 rad, pixel pitch 0.2 %) weighted so that one prior
   standard deviation weighs as much as :data:`PRIOR_ROW_MM` = 0.3 mm of error on every row:
   the residual settings' touch noise is ``0.3 mm * sqrt(rows)`` (3.35 mm for the 125 training
   rows), the priors keep their physical standard deviations.
2. **Servos** (:func:`jaxcal.experiments.twin_replay.tune_servos`): each servo's margin set until
   the twin's per-joint median |goal - read-back| over the 245 two-second goals matches the real
   one (stiffer where the twin errs more even without margin).
3. **Contacts** (:func:`refine_on_contacts`): the geometry fitted again on the joints at which
   the twin's finger meets the glass during the replayed descents, alternated with stage 2
   (after stage 2's four rounds: 3 contact rounds, then 3 servo and 2 contact rounds, then 2
   and 1): the real touch is the first contact, not the pushed-on read-back.
4. **Read-back noise** (:func:`jaxcal.experiments.twin_replay.match_readback_spread`): each
   encoder's noise lowered until the twin's read-backs at nearly the same goals (24 pairs of
   2-s rows within 0.5 deg) lie no further apart than the real ones. Stages 2 and 3 run with
   :data:`~jaxcal.experiments.twin_replay.NOISE_BASE`'s stand-in noise on shoulder_z, which
   keeps its |goal - read-back| off the link; the driver plans every move from the read-back,
   so the twin keeps only the noise the real encoders show. ``--stage noise --base P`` runs
   this stage alone on the profile ``P``.

Only the grid and line sessions (125 rows) are fitted; the random-quadrant sessions (120 rows) are
held out for ``python -m jaxcal.bench twin_fidelity``. In every stage the screen prior is centred
on the job's base profile's screen (:func:`screen_guess`; the contact rounds keep it there rather
than following the previous round), every other prior on the nominal robot.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from jaxcal._cache import use_compilation_cache
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.data.nico2d import Nico2sRuns, load_2s_runs
from jaxcal.errors import InvalidValueError, run_command
from jaxcal.experiments.twin_replay import (
    NOISE_BASE,
    match_readback_spread,
    replay_goals,
    train_mask,
    tune_servos,
)
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.refine import (
    GROUPS,
    Prior,
    Refinement,
    ResidualSettings,
    TouchData,
    TouchModel,
    priors_of,
)
from jaxcal.robot import load_robot

#: The nominal pixel frame in the robot frame: x along -y, y along -x, z down (scene.xml).
R_PX_NOMINAL = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: the links whose origins the fit moves (the profile's ``geometry.body_offset_m`` keys): the
#: prior bodies of the arm the real recordings are of (``nico-right``'s ``[priors] bodies``)
FIT_BODIES = ("right_upper_arm", "right_lower_arm", "right_wrist", "right_palm")
#: the refinement's parameter groups the profile can hold
FIT_GROUPS = GROUPS[: GROUPS.index("pixel_pitch") + 1]
#: weight of the pad's distance from resting on the glass against the touch error: the final
#: pose of a touch rests on the glass (gear play and a soft finger allow a few mm)
PLANE_WEIGHT = 0.2
#: every recorded goal touched: its pad must reach at least this far into the surface [mm] (the
#: servos stop within their margin, short of the goal, so a goal just at the surface can miss)
GOAL_PRESS_MM = 4.0
#: one prior standard deviation weighs as much as this error on every row [mm]
PRIOR_ROW_MM = 0.3
#: the priors' standard deviations (physical units; the plausible range is 5 of them)
PRIOR_SD = {
    "joint_offset": 0.05,
    "joint_gain_error": 0.03,
    "body_offset": 0.003,
    "fingertip": 0.005,
    "screen_position": 0.05,
    "screen_rotation": 0.1,
    "pixel_pitch": 0.002,
}


def twin_priors(n_joints: int = 6, n_bodies: int = len(FIT_BODIES)) -> dict[str, Prior]:
    """:data:`PRIOR_SD` on the fitted groups, zero mean; the groups the profile cannot hold keep
    ``nico-right``'s (:func:`jaxcal.refine.priors_of`; they are not fitted and stay at their
    zero mean)."""
    priors = priors_of(load_robot(), n_joints, n_bodies)
    for group, sd in PRIOR_SD.items():
        priors[group] = Prior.normal(priors[group].mean.shape, sd, 5 * sd)
    return priors


def screen_guess(profile: TwinProfile) -> ScreenFrame:
    """The profile's screen as a pixel frame: centre, rotation (``R_PX_NOMINAL`` turned by its
    roll, pitch, yaw), pixel pitch per axis and resolution."""
    w, h = (int(x) for x in profile.get("screen", "resolution_px"))
    pitch = np.asarray(profile.get("screen", "pixel_pitch_mm"), float) * 1e-3
    angles = [profile.get("screen", k) for k in ("roll_rad", "pitch_rad", "yaw_rad")]
    R_px = Rotation.from_euler("xyz", angles).as_matrix() @ R_PX_NOMINAL
    u, v = R_px[:, 0] * pitch[0], R_px[:, 1] * pitch[1]
    origin = np.asarray(profile.get("screen", "center_m"), float) - u * (w / 2) - v * (h / 2)
    return ScreenFrame(origin, u, v, (w, h))


def _floats(a) -> list[float]:
    return [float(x) for x in np.ravel(np.asarray(a, float))]


class TwinGeometry:
    """The twin profile's kinematic keys as a :class:`jaxcal.refine.TouchModel` whose screen
    guess is ``base``'s screen; ``theta`` is a dict of every refinement group (host or JAX
    arrays). ``plane_weight`` and ``goal_press_mm`` (0: off) as in
    :class:`~jaxcal.refine.ResidualSettings`. Switches JAX to float64."""

    def __init__(
        self,
        base: TwinProfile,
        plane_weight: float = PLANE_WEIGHT,
        goal_press_mm: float = GOAL_PRESS_MM,
    ):
        jax.config.update("jax_enable_x64", True)
        self.robot = base.robot.model()
        self._guess = screen_guess(base)
        self.settings = ResidualSettings(plane_weight=plane_weight, goal_press_mm=goal_press_mm)
        self.model = self._model(self.settings)
        self.priors = twin_priors(self.robot.n_joints, len(FIT_BODIES))
        self._refinements: dict[int, Refinement] = {}

    def _model(self, settings: ResidualSettings) -> TouchModel:
        return TouchModel(
            self.robot,
            self._guess,
            groups=FIT_GROUPS,
            bodies=FIT_BODIES,
            settings=settings,
        )

    @property
    def resolution_px(self) -> tuple[int, int]:
        return tuple(self.model.resolution_px)

    def refinement(self, n_rows: int) -> Refinement:
        """The refinement for ``n_rows`` fitted rows: touch noise ``PRIOR_ROW_MM * sqrt(n_rows)``,
        so one prior sd weighs like ``PRIOR_ROW_MM`` on every row (as many as are fitted)."""
        if n_rows not in self._refinements:
            noise = PRIOR_ROW_MM * float(np.sqrt(n_rows))
            model = self._model(dataclasses.replace(self.settings, noise_mm=noise))
            self._refinements[n_rows] = Refinement(model, self.priors)
        return self._refinements[n_rows]

    # -- fit ------------------------------------------------------------------------------------
    def fit(self, q, px, q_goal=None) -> tuple[dict, dict]:
        """Fit to read-backs ``q`` (n, 6) [rad], touch pixels ``px`` (n, 2) and the goals
        ``q_goal`` (n, 6) (default: the read-backs), from the prior means. Returns theta and the
        solver's figures; a fit that does not converge is refused."""
        data = TouchData.from_arrays(q, px, q_goal=q_goal)
        out = self.refinement(data.n_rows).fit(data)
        info = {"converged": bool(out.converged), "steps": int(out.steps)}
        if not info["converged"]:
            raise InvalidValueError(
                f"the geometry fit did not converge in {info['steps']} Levenberg-Marquardt steps"
            )
        return {g: np.asarray(v, float) for g, v in out.theta.items()}, info

    def predict(self, theta: dict, q) -> np.ndarray:
        """Touch pixels (n, 2) of the fingertip at read-backs ``q`` (n, 6) under ``theta``."""
        return np.asarray(self.model.predict(theta, jnp.asarray(q, jnp.float64))[0])

    def errors_mm(self, theta: dict, q, px) -> np.ndarray:
        """Distance [mm] on the glass (the fitted pitch) between predicted and measured touches."""
        pitch = np.asarray(self.model.screen(theta)[2])
        return np.linalg.norm((self.predict(theta, q) - px) * pitch, axis=1) * 1e3

    # -- profile <-> parameters -----------------------------------------------------------------
    def theta_of(self, profile: TwinProfile) -> dict:
        """The parameters of ``profile`` (the inverse of :meth:`to_profile` for the fitted keys);
        its screen resolution must be the model's and other bodies' offsets zero."""
        if tuple(int(x) for x in profile.get("screen", "resolution_px")) != self.resolution_px:
            raise InvalidValueError(
                f"profile's screen.resolution_px {list(profile.get('screen', 'resolution_px'))} "
                f"differs from this model's {list(self.resolution_px)}: build the model from it"
            )
        bodies = profile.get("geometry", "body_offset_m")
        others = [b for b, v in bodies.items() if b not in FIT_BODIES and np.any(v)]
        if others:
            raise InvalidValueError(
                f"geometry.body_offset_m of {others} are not parameters of the geometry fit "
                f"(it fits {list(FIT_BODIES)})"
            )
        m = self.model
        frame = screen_guess(profile)
        R_px = np.stack([frame.u / np.linalg.norm(frame.u), frame.v / np.linalg.norm(frame.v)], 1)
        R_px = np.c_[R_px, np.cross(R_px[:, 0], R_px[:, 1])]
        theta = {g: np.asarray(p.mean, float) for g, p in self.priors.items()}
        theta.update(
            joint_offset=np.asarray(profile.get("joints", "offset_rad"), float),
            joint_gain_error=np.asarray(profile.get("joints", "gain"), float) - 1.0,
            body_offset=np.stack([bodies.get(b, np.zeros(3)) for b in FIT_BODIES]),
            fingertip=np.asarray(profile.get("geometry", "fingertip_offset_m"), float),
            screen_position=frame.origin - m.origin0,
            screen_rotation=Rotation.from_matrix(m.R0.T @ R_px).as_rotvec(),
            pixel_pitch=frame.pitch_mm * 1e-3 / m.pitch0 - 1.0,
        )
        return theta

    def to_profile(self, theta: dict, base: TwinProfile) -> TwinProfile:
        """``base`` with the kinematic keys of ``theta``: joint offsets and gains, the four links'
        origins, the fingertip, the screen's centre, roll, pitch, yaw and pixel pitch."""
        unfit = [g for g in GROUPS if g not in FIT_GROUPS and np.any(np.asarray(theta[g]))]
        if unfit:
            raise InvalidValueError(f"a twin profile cannot hold the refinement groups {unfit}")
        frame = self.model.screen_frame(theta)
        pitch = frame.pitch_mm * 1e-3
        R_px = np.stack([frame.u / pitch[0], frame.v / pitch[1]], axis=1)
        R_px = np.c_[R_px, np.cross(R_px[:, 0], R_px[:, 1])]
        # the pixel site sits in the screen body with R_PX_NOMINAL
        roll, pitch_rad, yaw = Rotation.from_matrix(R_px @ R_PX_NOMINAL.T).as_euler("xyz")
        w, h = self.resolution_px
        centre = frame.origin + frame.u * (w / 2) + frame.v * (h / 2)
        bodies = {b: _floats(v) for b, v in base.get("geometry", "body_offset_m").items()}
        bodies.update({b: _floats(v) for b, v in zip(FIT_BODIES, np.asarray(theta["body_offset"]))})
        return base.replace(
            joints={
                "offset_rad": _floats(theta["joint_offset"]),
                "gain": _floats(1.0 + np.asarray(theta["joint_gain_error"], float)),
            },
            geometry={"body_offset_m": bodies, "fingertip_offset_m": _floats(theta["fingertip"])},
            screen={
                "center_m": _floats(centre),
                "roll_rad": float(roll),
                "pitch_rad": float(pitch_rad),
                "yaw_rad": float(yaw),
                "pixel_pitch_mm": _floats(pitch * 1e3),
            },
        )


def fit_geometry(
    runs: Nico2sRuns,
    base: TwinProfile,
    q: np.ndarray | None = None,
    prior: TwinProfile | None = None,
) -> tuple[TwinProfile, dict]:
    """Stage 1 (and 3): the geometry from the training rows' joint angles ``q`` at the touch
    (default: the recorded read-backs). Servo, noise and screen-size settings stay as in ``base``;
    the screen prior is centred on ``prior``'s screen (default: ``base``'s). Returns the profile
    and the fit's own figures (kinematic, not the twin's)."""
    geometry = TwinGeometry(base if prior is None else prior)
    train = train_mask(runs)
    q = runs.q_read if q is None else q
    theta, info = geometry.fit(q[train], runs.touch_px[train], runs.q_goal[train])
    report = {
        "kinematic_train_mean_mm": float(
            geometry.errors_mm(theta, q[train], runs.touch_px[train]).mean()
        ),
        "kinematic_test_mean_mm": float(
            geometry.errors_mm(theta, runs.q_read[~train], runs.touch_px[~train]).mean()
        ),
        **info,
    }
    return geometry.to_profile(theta, base), report


def refine_on_contacts(
    profile: TwinProfile, runs: Nico2sRuns, prior: TwinProfile | None = None
) -> tuple[TwinProfile, dict]:
    """Stage 3: refit the geometry on the joint angles at which *the twin* touches the screen.

    The real touch happens at first contact, the read-back after the servos have pushed on: a
    geometry fitted to read-backs puts the surface where the pushed finger ends, a few mm past
    where the twin's finger meets the glass. Replaying the goals and fitting again on the twin's
    own touch-down joints (read-backs for rows it misses) is a fixed point: two or three rounds
    settle it (the figures of each round are in the report)."""
    train = train_mask(runs)
    result = replay_goals(profile, runs.q_goal[train])
    q = runs.q_read.copy()
    hit = ~np.isnan(result.q_contact[:, 0])
    q[np.flatnonzero(train)[hit]] = result.q_contact[hit]
    pitch = profile.get("screen", "pixel_pitch_mm") * 1e-3
    err = np.linalg.norm((result.touch_px - runs.touch_px[train]) * pitch, axis=1) * 1e3
    refined, report = fit_geometry(runs, profile, q, prior)
    del report["kinematic_test_mean_mm"]  # read-backs of the test rows: not what was fitted
    report["twin_train_mean_mm_before"] = float(np.nanmean(err))
    return refined, report


def profile_kinematics_mm(profile: TwinProfile, runs: Nico2sRuns, q: np.ndarray) -> np.ndarray:
    """Per row of ``runs``: distance [mm] between the real touch and the profile's kinematic
    prediction (FK and pixel frame of the profile, no physics) at joints ``q`` (n, 6)."""
    geometry = TwinGeometry(profile)
    return geometry.errors_mm(geometry.theta_of(profile), q, runs.touch_px)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m jaxcal.experiments.twin_fit",
        description="Fit the twin's profile to the real NICO 2-s runs (geometry, servos).",
    )
    ap.add_argument("-o", "--output", required=True, help="profile TOML to write")
    ap.add_argument("--base", help="profile to start from (default: nominal)")
    ap.add_argument(
        "--stage",
        choices=("all", "noise"),
        default="all",
        help="all: stages 1-4 (default); noise: stage 4 alone on --base",
    )
    args = ap.parse_args(argv)
    if args.stage == "noise" and not args.base:
        ap.error("--stage noise needs --base PROFILE (the fitted profile whose noise to set)")
    runs = load_2s_runs()
    if args.stage == "noise":
        profile = TwinProfile.load(args.base)
    else:
        profile = _stages_1_to_3(runs, args.base)
    profile, report = match_readback_spread(profile, runs)
    print("read-back noise from the real repeats:", report, flush=True)
    profile.save(args.output)
    print(f"wrote {Path(args.output)}")
    return 0


def _stages_1_to_3(runs: Nico2sRuns, base_path: str | None) -> TwinProfile:
    """Geometry, servos and the contact rounds (the module docstring) from the profile at
    ``base_path`` (None: :data:`NOISE_BASE`)."""
    base = TwinProfile.load(base_path) if base_path else NOISE_BASE
    base = base.replace(
        profile={
            "name": "nico-default",
            "seed": 0,
            "description": (
                "Fitted to nico-2d-calibration 2-s grid+line sessions by "
                "jaxcal.experiments.twin_fit"
            ),
        }
    )
    profile, report = fit_geometry(runs, base)
    print("geometry fit on read-backs:", report, flush=True)
    profile = tune_servos(profile, runs)
    # the contact refinement moves the surface, which changes the servos' loads: alternate
    for servo_rounds, contact_rounds in ((0, 3), (3, 2), (2, 1)):
        if servo_rounds:
            profile = tune_servos(profile, runs, rounds=servo_rounds)
        for _ in range(contact_rounds):
            profile, report = refine_on_contacts(profile, runs, prior=base)
            print("geometry fit on twin contacts:", report, flush=True)
    return profile


if __name__ == "__main__":
    use_compilation_cache()  # the compiled programs of the last run, where they are
    raise SystemExit(run_command("python -m jaxcal.experiments.twin_fit", main))

"""Aiming with a refined model: the simulator target that lands the real finger on a pixel.

The paper's pipeline gives a simulator target ``C_S`` to the simulator's (nominal) IK and sends
the joints it returns. With a refined model, the wanted touch ``px`` is a point ``P`` on the
refined screen (the pad's centre one pad radius above the glass, pressed ``press_m`` in, as the
procedure's targets are); the target is the ``C_S`` whose nominal finger-down IK solution ``q``
puts the refined model's fingertip at ``P``: ``FK_refined(IK_nominal(C_S)) = P``, solved by the
fixed-point iteration ``C_S <- C_S + P - FK_refined(IK_nominal(C_S))`` from ``C_S = P`` (the
refined and nominal arms differ by millimetres, so a few rounds reach micrometres).

:class:`RefinedTargets` is such a map (pixels -> ``C_S``), a target map for
:func:`jaxcal.runs.collect.evaluate`; :func:`save_refined` / :func:`load_refined` store it. Where
the refined model can be written as an MJCF, aiming with IK on that MJCF itself
(:class:`GlassTargets`, ``evaluate(..., aim_robot_xml=...)``) needs no fixed point. With the
posture IK (the procedure's default, whose posture follows the target continuously) the fixed
point settles everywhere: on the default twin's 250 evaluation targets within 0.005 mm. With the
earlier ``starts`` IK, whose posture can jump between nearby targets, it may not: 49 of the same
250 stayed more than 0.1 mm off (up to 15 mm). Aiming through these targets keeps the nominal
IK's postures, those of the touches a refinement is fitted on; on the default twin that lands
closer than the refined MJCF's own IK (2.2 against 3.1 mm, ``python -m
jaxcal.experiments.refine --aim targets|mjcf``).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxcal.errors import InvalidValueError
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.kinematics.reach import IK_METHODS, PRESS_M, FingerReach, reach_for
from jaxcal.refine.touch_model import ResidualSettings, TouchModel, gravity_torques
from jaxcal.robot.description import load_recorded, robot_ref

FORMAT = "jaxcal-refined-targets"
VERSION = 1


class RefinedTargets:
    """Pixels (..., 2) -> simulator targets (..., 3) [m] for ``model`` at ``theta``.

    ``reach``: the finger-down IK the targets go to (default: the one the procedure uses on a
    NICO arm: the robot's limits within the servos' whole-tick range, palm 4 mm above the
    pad); ``press_m``: how far past the surface a target reaches (servos stop short of a
    goal); ``iterations`` / ``tol_m``: the fixed point's budget. After a call,
    ``last_error_m`` holds each target's remaining ``|P - FK_refined(q)|``."""

    def __init__(
        self,
        model: TouchModel,
        theta: dict,
        reach: FingerReach | None = None,
        press_m: float = PRESS_M,
        iterations: int = 8,
        tol_m: float = 1e-5,
    ):
        self.model, self.theta = model, {g: jnp.asarray(v) for g, v in theta.items()}
        robot = model.robot
        self.reach = reach_for(robot) if reach is None else reach
        self.press_m, self.iterations, self.tol_m = float(press_m), int(iterations), float(tol_m)
        self.frame = model.screen_frame(self.theta)
        self.glass = GlassTargets(self.frame, model.pad_radius_m, press_m)
        self.last_error_m = np.zeros(0)

    def points(self, px) -> np.ndarray:
        """Where the refined model's fingertip must be for touches at ``px`` (n, 2) [m]."""
        return self.glass(px)

    def fingertip(self, q) -> np.ndarray:
        """The refined model's fingertip at goals ``q`` (n, n_joints), the read-back taken equal to
        the goal (plus the fitted gravity deflection, if any)."""
        q = np.asarray(q, float)
        if "gravity_compliance" in self.model.groups:
            q = q + np.asarray(self.theta["gravity_compliance"]) * gravity_torques(
                self.model.robot, q
            )
        return np.asarray(self.model.fingertip(self.theta, jnp.asarray(q)), float)

    def __call__(self, px) -> np.ndarray:
        px = np.asarray(px, float)
        flat = px.reshape(-1, 2)
        P = self.points(flat)
        C = P.copy()
        err = np.full(len(P), np.inf)
        for _ in range(self.iterations):
            # each solve as the procedure will do it, so that the target it gets lands; where
            # the IK's posture jumps between nearby targets the iteration may not settle, and
            # ``last_error_m`` says so
            q, _ = self.reach.solve_glass(C)
            miss = P - self.fingertip(q)
            err = np.linalg.norm(miss, axis=1)
            if np.all(err < self.tol_m):
                break
            C = C + miss
        self.last_error_m = err
        return C.reshape(px.shape[:-1] + (3,))


class GlassTargets:
    """Pixels (..., 2) -> where the fingertip site of the *refined* robot must go [m] (the
    refined screen's point, pad centre one pad radius above it, pressed ``press_m`` in): the
    target map for aiming with IK on the refined model itself (its ``refined.xml``)."""

    def __init__(self, frame: ScreenFrame, pad_radius_m: float, press_m: float = PRESS_M):
        self.frame, self.pad_radius_m, self.press_m = frame, float(pad_radius_m), float(press_m)

    def __call__(self, px) -> np.ndarray:
        px = np.asarray(px, float)
        return self.frame.to_sim(px) + (self.pad_radius_m - self.press_m) * self.frame.normal


def save_refined(path, model: TouchModel, theta: dict, guess: ScreenFrame, extra=None) -> Path:
    """Write what :func:`load_refined` needs: the robot, the groups, the screen guess, the
    settings and ``theta`` (JSON)."""
    desc = model.robot.description
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "robot_ref": None if desc is None else robot_ref(desc),
        "groups": list(model.groups),
        "screen_guess": guess.to_dict(),
        "settings": {k: getattr(model.settings, k) for k in ("noise_mm", "plane_weight", "robust")},
        "theta": {g: np.asarray(v, float).tolist() for g, v in theta.items()},
        **(extra or {}),
    }
    out = Path(path)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    return out


def load_refined(
    path, press_m: float = PRESS_M, ik: str = IK_METHODS[0]
) -> tuple[RefinedTargets, dict]:
    """(the target map, the file's contents) of a file :func:`save_refined` wrote; refused with
    the reason if it is not one. ``ik``: the procedure's IK the targets go to (one of
    :data:`~jaxcal.kinematics.reach.IK_METHODS`)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InvalidValueError(f"cannot read a refined model from {path}: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InvalidValueError(f"{path} is not a refined model (format {FORMAT!r})")
    if doc.get("version", 0) > VERSION:
        raise InvalidValueError(
            f"{path} has format version {doc['version']}; this jaxcal reads up to {VERSION}"
        )
    robot = load_recorded(doc).model()
    model = TouchModel(
        robot,
        ScreenFrame.from_dict(doc["screen_guess"]),
        groups=doc["groups"],
        settings=ResidualSettings(**doc["settings"]),
    )
    theta = {g: jnp.asarray(v, jnp.float64) for g, v in doc["theta"].items()}
    return RefinedTargets(model, theta, reach_for(robot, ik=ik), press_m=press_m), doc


def load_glass_targets(path, press_m: float = PRESS_M) -> tuple[GlassTargets, dict]:
    """(the :class:`GlassTargets` of the refined screen, the file's contents) of a file
    :func:`save_refined` wrote: the target map to aim with IK on its ``refined.xml``."""
    targets, doc = load_refined(path, press_m=press_m)
    return targets.glass, doc

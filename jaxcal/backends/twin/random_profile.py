"""Random plausible profiles (:func:`random_profile`): an arm's deviations from its nominal
model drawn with spreads of a hand-assembled robot, scaled by a severity."""

from __future__ import annotations

import numpy as np

from jaxcal.backends.twin.moves import draw_move
from jaxcal.backends.twin.profile import MOVES, TwinProfile
from jaxcal.errors import InvalidValueError


def random_profile(
    seed: int,
    severity: float = 1.0,
    base: TwinProfile | None = None,
    move_session: int | None = None,
) -> TwinProfile:
    """A random plausible arm: deviations drawn around ``base`` (default: the nominal
    ``nico-right``; its robot is the profile's) with spreads scaled by ``severity`` (0 = base
    itself, 1 = typical, 2 = bad; at most 3).

    Spreads at severity 1 (our estimates of a hand-assembled NICO): joint offsets 1.5 deg, gains
    the description's ``[twin] gain_sd`` (NICO: 2 %, wrists 5 %), link origins 2 mm, fingertip
    2 mm, servo stiffness and margin 20 %, gear play up to 0.3 deg, overshoot 0-0.04 s, screen
    1 cm / 3 deg / 1 deg tilt, pixel pitch 2 %.

    ``move_session``: also draw a screen move that sessions from this one on see
    (:func:`jaxcal.backends.twin.moves.draw_move`: at severity 1 a shift of 4 cm per axis, about
    the real data's 200 px between sessions, and 2 deg of yaw), added to ``base``'s moves; the
    other values are the same as without it. Default: no move."""
    if not 0 <= severity <= 3:
        raise InvalidValueError(f"severity must be in [0, 3], got {severity}")
    base = base or TwinProfile.nominal()
    rng = np.random.default_rng(seed)
    s = float(severity)
    g = base.get
    gain_sd = np.array(base.robot.twin.gain_sd) * s
    n = base.robot.n_joints
    screen = {
        "center_m": list(g("screen", "center_m") + rng.normal(0, [0.01, 0.01, 0.003]) * s),
        "yaw_rad": float(np.clip(g("screen", "yaw_rad") + rng.normal(0, 0.05) * s, -0.5, 0.5)),
        "roll_rad": float(np.clip(g("screen", "roll_rad") + rng.normal(0, 0.015) * s, -0.35, 0.35)),
        "pitch_rad": float(
            np.clip(g("screen", "pitch_rad") + rng.normal(0, 0.015) * s, -0.35, 0.35)
        ),
        "pixel_pitch_mm": list(g("screen", "pixel_pitch_mm") * (1 + rng.normal(0, 0.02, 2) * s)),
        "touch_noise_px": float(min(20.0, g("screen", "touch_noise_px") + 1.0 * s)),
    }
    description = f"random_profile(seed={seed}, severity={severity})"
    moves = {}
    if move_session is not None:
        description = description[:-1] + f", move_session={move_session})"
        moves = {MOVES: base.values.get(MOVES, []) + [draw_move(seed, s, move_session)]}
    return base.replace(
        **moves,
        profile={
            "name": f"random-{seed}-s{severity:g}",
            "seed": int(seed),
            "description": description,
        },
        joints={
            "offset_rad": _clip(g("joints", "offset_rad") + rng.normal(0, 0.026, n) * s, 0.2),
            "gain": list(np.clip(g("joints", "gain") + rng.normal(0, 1, n) * gain_sd, 0.8, 1.2)),
            "readback_noise_rad": list(
                np.minimum(g("joints", "readback_noise_rad") + 0.0005 * s, 0.02)
            ),
        },
        servo={
            "kp": list(np.clip(g("servo", "kp") * np.exp(rng.normal(0, 0.2, n) * s), 1, 2000)),
            "deadband_rad": list(
                np.clip(g("servo", "deadband_rad") + rng.uniform(0, 0.005, n) * s, 0, 0.05)
            ),
            "overshoot_s": list(
                np.clip(g("servo", "overshoot_s") + rng.uniform(0, 0.04, n) * s, 0, 0.5)
            ),
            "margin_rad": list(
                np.clip(g("servo", "margin_rad") * np.exp(rng.normal(0, 0.2, n) * s), 0, 0.05)
            ),
        },
        geometry={
            "body_offset_m": {
                b: _clip(v + rng.normal(0, 0.002, 3) * s, 0.02)
                for b, v in g("geometry", "body_offset_m").items()
            },
            "fingertip_offset_m": _clip(
                g("geometry", "fingertip_offset_m") + rng.normal(0, 0.002, 3) * s, 0.02
            ),
        },
        screen=screen,
    )


def _clip(v, bound):
    return [float(x) for x in np.clip(v, -bound, bound)]

"""The twin's screen moves between sessions (and, to simulate a bump, during one): a profile's
``[[screen_move]]`` entries.

The real NICO's screen did not stand at the same place in every session: the same targets were
touched about 200 px apart between the 1-s and the 2-s grids (nico-2d-calibration README, "Things
to know"). A profile reproduces that with moves of the panel, each in its own plane::

    [[screen_move]]
    session = 2               # the session that sees the move (sessions count from 1) ...
    after_touches = 0         # ... after this many touches of the panel in it (0: from its start)
    shift_m = [0.02, -0.01]   # [m] along the panel's own pixel x and y axes
    yaw_rad = 0.03            # [rad] about the panel's upward normal through its centre
    dz_m = 0.0                # [m] along that normal (up)

What a move does to the touches (a flat panel, a finger that meets it at the same point of the
robot frame): a shift of ``d`` [m] along pixel x moves every touch by ``-d / pitch_x`` px in x
(the panel slides under the finger), and ``yaw_rad`` = a turns every touch about the panel's
centre pixel by +a in pixel axes (x right, y down), i.e. ``c + R(a) (p - c)`` in millimetres with
``R(a) = [[cos a, -sin a], [sin a, cos a]]``: counter-clockwise seen from above is clockwise on
the panel, whose pixel y points down.

Sessions. A twin is opened as session ``s`` (``make_twin(session=s)``, the backend spec's
``session``, ``jaxcal calibrate --session``; default 1): it starts with every move of the
sessions before ``s`` and those of ``s`` with ``after_touches = 0`` applied, in the order
(session, after_touches, listing), each in the panel's pose left by the one before (moves
accumulate: a screen moved in session 2 stays moved in session 3). A move of session ``s`` with
``after_touches = N > 0`` happens during the session, once the panel has reported N touches and
the finger has been off the glass for the debounce time (someone bumps the screen). A run folder
is one session: its number is recorded in ``run.json``, so a resumed run is the same session.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from jaxcal.errors import InvalidValueError

#: key -> (kind, lo, hi, default, help); ``session`` has no default: every move names its session
_KEYS: dict[str, tuple] = {
    "session": ("int", 1, 10_000, None, "the session that sees the move (sessions count from 1)"),
    "after_touches": (
        "int",
        0,
        10**7,
        0,
        "the move happens after this many panel touches of that session (0: before it starts)",
    ),
    "shift_m": ("v2", -0.25, 0.25, [0.0, 0.0], "shift along the panel's pixel x, y axes [m]"),
    "yaw_rad": ("f", -0.5, 0.5, 0.0, "turn about the panel's upward normal at its centre [rad]"),
    "dz_m": ("f", -0.05, 0.05, 0.0, "shift along the panel's upward normal [m]"),
}

#: Spreads of a random move at severity 1 (``draw_move``): shift per axis [m], yaw [rad].
#: The shift: mean |shift| = 1.25 * 0.04 m = 50 mm = 202 px at the twin's 0.248 mm pixel pitch
#: (``NOMINAL_PIXEL_PITCH_MM``), the ~200 px between the real 1-s and 2-s grids (dataset README).
#: The yaw: 2 deg, the size of the yaws that placing each real 2-s session's screen on its own
#: found (within 1.1 deg, one session 2.1 deg; docs/twin_profile.md).
MOVE_SHIFT_SD_M = 0.04
MOVE_YAW_SD_RAD = 0.035
#: a random move keeps its shift within this per axis [m] (the testing area is about 20 x 34 cm)
MOVE_SHIFT_CLIP_M = 0.12


@dataclasses.dataclass(frozen=True)
class ScreenMove:
    """One move of the panel (see the module docstring). Lengths [m], angle [rad]."""

    session: int
    after_touches: int = 0
    shift_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0
    dz_m: float = 0.0


def validate_moves(value, source: str) -> list[dict]:
    """The ``screen_move`` entries of a profile as plain values (defaults filled in); errors name
    the entry, the key and the valid range."""
    if not isinstance(value, list | tuple) or not all(isinstance(e, dict) for e in value):
        raise InvalidValueError(
            f"{source}: screen_move must be a list of tables ([[screen_move]] entries), "
            f"got {value!r}"
        )
    out = []
    for i, entry in enumerate(value):
        name = f"{source}: screen_move[{i}]"
        unknown = sorted(set(entry) - set(_KEYS))
        if unknown:
            raise InvalidValueError(f"{name}: unknown keys {unknown}; valid keys: {list(_KEYS)}")
        if "session" not in entry:
            raise InvalidValueError(f"{name} needs session = N (the session that sees the move)")
        clean = {}
        for key, (kind, lo, hi, default, help_) in _KEYS.items():
            v = entry.get(key, default)
            what = f"{name}.{key} ({help_})"
            if kind == "v2":
                ok = isinstance(v, list | tuple) and len(v) == 2
                if not ok or not all(_is_number(x) for x in v):
                    raise InvalidValueError(f"{what} must be a list of 2 numbers, got {v!r}")
                v = [float(x) for x in v]
            elif kind == "int":
                if not isinstance(v, int) or isinstance(v, bool):
                    raise InvalidValueError(f"{what} must be an integer, got {v!r}")
            elif not _is_number(v):
                raise InvalidValueError(f"{what} must be a number, got {v!r}")
            for x in v if kind == "v2" else [v]:
                if not np.isfinite(x) or x < lo or x > hi:
                    raise InvalidValueError(f"{what} = {x} is outside the valid range [{lo}, {hi}]")
            clean[key] = float(v) if kind == "f" else v
        out.append(clean)
    return out


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def as_moves(entries) -> tuple[ScreenMove, ...]:
    """Validated entries -> ScreenMove objects, in the order they apply."""
    moves = [
        ScreenMove(
            int(e["session"]),
            int(e["after_touches"]),
            (float(e["shift_m"][0]), float(e["shift_m"][1])),
            float(e["yaw_rad"]),
            float(e["dz_m"]),
        )
        for e in entries
    ]
    return tuple(sorted(moves, key=lambda m: (m.session, m.after_touches)))  # stable


def check_session(session) -> int:
    """``session`` as an int >= 1, or an error naming the rule."""
    if not isinstance(session, int | np.integer) or isinstance(session, bool) or session < 1:
        raise InvalidValueError(
            f"session must be an integer >= 1 (sessions count from 1), got {session!r}"
        )
    return int(session)


def split_moves(moves, session: int) -> tuple[list[ScreenMove], list[ScreenMove]]:
    """(moves in place when session ``session`` starts, moves during it), in order."""
    start = [
        m for m in moves if m.session < session or (m.session == session and not m.after_touches)
    ]
    during = [m for m in moves if m.session == session and m.after_touches]
    return start, during


def draw_move(seed: int, severity: float, session: int) -> dict:
    """A random move from ``session`` on: shift per axis N(0, MOVE_SHIFT_SD_M * severity) clipped
    to +-MOVE_SHIFT_CLIP_M, yaw N(0, MOVE_YAW_SD_RAD * severity) clipped to +-0.5 rad, no change
    of height (the screen stays on its table). Drawn from its own stream (seed, 1), so a profile
    with a move is the same profile as without it in every other value."""
    rng = np.random.default_rng([int(seed), 1])
    s = float(severity)
    shift = np.clip(rng.normal(0.0, MOVE_SHIFT_SD_M * s, 2), -MOVE_SHIFT_CLIP_M, MOVE_SHIFT_CLIP_M)
    yaw = float(np.clip(rng.normal(0.0, MOVE_YAW_SD_RAD * s), -0.5, 0.5))
    return {
        "session": check_session(session),
        "after_touches": 0,
        "shift_m": [float(v) for v in shift],
        "yaw_rad": yaw,
        "dz_m": 0.0,
    }


def moved_pose(R_body, p_body, R_site_body, move: ScreenMove, surface_z: float):
    """The screen body's pose after ``move``: ``R_body`` (3, 3) and ``p_body`` (3,) its pose in
    the robot frame, ``R_site_body`` the pixel frame's orientation in the body, ``surface_z`` the
    touch surface's height above the body origin [m]. Returns (R_body', p_body')."""
    R_body, p_body = np.asarray(R_body, float), np.asarray(p_body, float)
    normal = R_body[:, 2]  # the surface's upward normal
    centre = p_body + surface_z * normal
    R_px = R_body @ np.asarray(R_site_body, float)  # columns: pixel x, pixel y, into the panel
    centre = centre + move.shift_m[0] * R_px[:, 0] + move.shift_m[1] * R_px[:, 1]
    centre = centre + move.dz_m * normal
    R_new = Rotation.from_rotvec(move.yaw_rad * normal).as_matrix() @ R_body
    return R_new, centre - surface_z * normal


def moves_markdown() -> str:
    """The ``[[screen_move]]`` keys as a Markdown table (in ``docs/twin_profile.md``)."""
    lines = ["| key | type | valid range | default | meaning |", "|---|---|---|---|---|"]
    types = {"int": "integer", "f": "number", "v2": "list of 2"}
    for key, (kind, lo, hi, default, help_) in _KEYS.items():
        shown = "required" if default is None else f"`{default}`"
        lines.append(f"| `screen_move.{key}` | {types[kind]} | [{lo}, {hi}] | {shown} | {help_} |")
    return "\n".join(lines) + "\n"

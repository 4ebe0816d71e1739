"""The twin's hidden truth: a profile of how this NICO deviates from our nominal MJCF.

A profile is a TOML file (schema: ``docs/twin_profile.md``); every key is optional and defaults
to the nominal robot (no deviation). Unknown keys and out-of-range values are errors that name the
key and the valid range. Only the twin reads a profile: the calibration code gets an ``Arm`` and a
``Touchscreen`` and nothing else.

Besides the tables of the schema, a profile may list ``[[screen_move]]`` entries: the screen moves
between sessions (:mod:`jaxcal.backends.twin.moves`). A profile without any is written without
the key, so its ``id`` is the one it had before moves existed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from jaxcal.backends.twin.moves import ScreenMove, as_moves, draw_move, validate_moves
from jaxcal.errors import InvalidValueError
from jaxcal.robot.constants import JOINT_NAMES, N_JOINTS

#: Bodies whose origin may be offset (link lengths), in chain order.
BODIES = (
    "right_shoulder",
    "right_collarbone",
    "right_upper_arm",
    "right_lower_arm",
    "right_wrist",
    "right_palm",
    "right_index",
)

# (section, key) -> (kind, shape, lo, hi, default, unit/help)
#   kind: "vec" = per-joint list of N_JOINTS, "f" = float, "v3"/"v2" = list of 3/2, "bodies"
_SCHEMA: dict[tuple[str, str], tuple] = {
    ("profile", "name"): ("str", None, None, None, "nominal", "free text"),
    ("profile", "description"): ("str", None, None, None, "", "free text"),
    ("profile", "seed"): ("int", None, 0, 2**31 - 1, 0, "seed of the twin's noise"),
    ("joints", "offset_rad"): ("vec", N_JOINTS, -0.2, 0.2, 0.0, "joint zero offsets [rad]"),
    ("joints", "gain"): ("vec", N_JOINTS, 0.8, 1.2, 1.0, "joint gains (gear-ratio factors)"),
    ("joints", "readback_noise_rad"): (
        "vec",
        N_JOINTS,
        0.0,
        0.02,
        0.0,
        "std of joint read-back noise [rad]",
    ),
    ("servo", "kp"): ("vec", N_JOINTS, 1.0, 2000.0, None, "servo stiffness [N m/rad]"),
    ("servo", "damping_ratio"): ("vec", N_JOINTS, 0.05, 5.0, 1.0, "servo damping ratio"),
    ("servo", "deadband_rad"): (
        "vec",
        N_JOINTS,
        0.0,
        0.05,
        0.0,
        "gear play [rad]: no servo torque within it, and the encoder does not see it",
    ),
    ("servo", "margin_rad"): (
        "vec",
        N_JOINTS,
        0.0,
        0.05,
        0.0,
        "servo margin [rad] beyond the play: no torque either, and the encoder sees it",
    ),
    ("servo", "overshoot_s"): (
        "vec",
        N_JOINTS,
        0.0,
        0.5,
        0.0,
        "set-point overshoot per unit speed [s]: extra angle = v * this",
    ),
    ("servo", "settle_s"): ("f", None, 0.05, 5.0, 0.5, "time after the set-point ends [s]"),
    ("geometry", "body_offset_m"): (
        "bodies",
        3,
        -0.02,
        0.02,
        0.0,
        "body origin offsets in the parent frame [m]",
    ),
    ("geometry", "fingertip_offset_m"): (
        "v3",
        3,
        -0.02,
        0.02,
        0.0,
        "fingertip offset in the finger frame [m]",
    ),
    ("geometry", "finger_stiffness_n_per_m"): (
        "f",
        None,
        0.0,
        1e5,
        0.0,
        "finger compliance along its axis [N/m] when pressed on the glass (0: rigid finger)",
    ),
    ("screen", "center_m"): ("v3", 3, -1.0, 1.0, None, "touch-surface centre, robot frame [m]"),
    ("screen", "yaw_rad"): ("f", None, -0.5, 0.5, 0.0, "rotation about z [rad]"),
    ("screen", "roll_rad"): ("f", None, -0.35, 0.35, 0.0, "tilt about the robot x axis [rad]"),
    ("screen", "pitch_rad"): ("f", None, -0.35, 0.35, 0.0, "tilt about the robot y axis [rad]"),
    ("screen", "pixel_pitch_mm"): ("v2", 2, 0.1, 1.0, None, "pixel pitch x, y [mm]"),
    ("screen", "resolution_px"): ("v2", 2, 16, 16384, None, "width, height [px]"),
    ("screen", "touch_noise_px"): ("f", None, 0.0, 20.0, 0.0, "std of touch position noise [px]"),
}

#: The profile's list of screen moves (``[[screen_move]]``, :mod:`jaxcal.backends.twin.moves`).
MOVES = "screen_move"

#: Nominal values that come from the MJCF and the scene (not zero / one).
NOMINAL_KP = (100.0, 100.0, 100.0, 100.0, 30.0, 30.0)
NOMINAL_SCREEN_CENTER = (0.40, -0.02, 0.065)
NOMINAL_PIXEL_PITCH_MM = (0.248, 0.248)
NOMINAL_RESOLUTION = (1920, 1080)


def _default(section: str, key: str):
    kind, n, _, _, default, _ = _SCHEMA[(section, key)]
    if (section, key) == ("servo", "kp"):
        return list(NOMINAL_KP)
    if (section, key) == ("screen", "center_m"):
        return list(NOMINAL_SCREEN_CENTER)
    if (section, key) == ("screen", "pixel_pitch_mm"):
        return list(NOMINAL_PIXEL_PITCH_MM)
    if (section, key) == ("screen", "resolution_px"):
        return list(NOMINAL_RESOLUTION)
    if kind in ("vec", "v3", "v2"):
        return [default] * n
    if kind == "bodies":
        return {b: [0.0, 0.0, 0.0] for b in BODIES}
    return default


@dataclasses.dataclass(frozen=True)
class TwinProfile:
    """A validated profile: ``values[section][key]`` holds plain Python values (lists, floats)."""

    values: dict

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def nominal(cls) -> TwinProfile:
        return cls.from_dict({})

    @classmethod
    def from_dict(cls, data: dict, source: str = "profile") -> TwinProfile:
        values = {s: {} for s, _ in _SCHEMA}
        for section, key in _SCHEMA:
            values[section][key] = _default(section, key)
        sections = {s for s, _ in _SCHEMA} | {MOVES}
        for section, table in data.items():
            if section == MOVES:
                moves = validate_moves(table, source)
                if moves:  # none: no key, so the id of a profile without moves stays as it was
                    values[MOVES] = moves
                continue
            if section not in sections:
                raise InvalidValueError(
                    f"{source}: unknown section [{section}]; valid sections: {sorted(sections)}"
                )
            if not isinstance(table, dict):
                raise InvalidValueError(f"{source}: [{section}] must be a table")
            valid = sorted(k for s, k in _SCHEMA if s == section)
            for key, value in table.items():
                if (section, key) not in _SCHEMA:
                    raise InvalidValueError(
                        f"{source}: unknown key {section}.{key}; valid keys in [{section}]: {valid}"
                    )
                values[section][key] = _validate(section, key, value, source)
        return cls(values)

    @classmethod
    def load(cls, path: str | Path) -> TwinProfile:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError as exc:
            raise InvalidValueError(f"profile file not found: {path}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise InvalidValueError(f"{path}: not valid TOML: {exc}") from exc
        return cls.from_dict(data, source=str(path))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self.to_toml())
        return path

    def to_toml(self) -> str:
        return tomli_w.dumps(self.values)

    def replace(self, **sections) -> TwinProfile:
        """A copy with some keys changed: ``replace(joints={"offset_rad": [...]})``."""
        data = json.loads(json.dumps(self.values))
        for section, table in sections.items():
            if section == MOVES:  # a list: replaced as a whole
                data[MOVES] = list(table)
                continue
            data.setdefault(section, {}).update(table)
        return TwinProfile.from_dict(data)

    @property
    def id(self) -> str:
        """Short hash of the values (recorded in datasets; reveals nothing of the values)."""
        return hashlib.sha256(self.to_toml().encode()).hexdigest()[:12]

    # -- typed access ---------------------------------------------------------------------------
    def screen_moves(self) -> tuple[ScreenMove, ...]:
        """The ``[[screen_move]]`` entries, in the order they apply (none: an empty tuple)."""
        return as_moves(self.values.get(MOVES, []))

    def get(self, section: str, key: str):
        value = self.values[section][key]
        kind = _SCHEMA[(section, key)][0]
        if kind in ("vec", "v3", "v2"):
            return np.asarray(value, dtype=float)
        if kind == "bodies":
            return {b: np.asarray(v, dtype=float) for b, v in value.items()}
        return value


def _validate(section: str, key: str, value, source: str):
    kind, n, lo, hi, _, help_ = _SCHEMA[(section, key)]
    name = f"{source}: {section}.{key} ({help_})"
    if kind == "str":
        if not isinstance(value, str):
            raise InvalidValueError(f"{name} must be a string, got {value!r}")
        return value
    if kind in ("int", "f"):
        if kind == "int" and not isinstance(value, int):
            raise InvalidValueError(f"{name} must be an integer, got {value!r}")
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise InvalidValueError(f"{name} must be a number, got {value!r}")
        _check_range(name, [value], lo, hi)
        return value
    if kind == "bodies":
        if not isinstance(value, dict):
            raise InvalidValueError(f"{name} must be a table of body = [x, y, z]")
        out = {b: [0.0, 0.0, 0.0] for b in BODIES}
        for body, vec in value.items():
            if body not in BODIES:
                raise InvalidValueError(
                    f"{name}: unknown body {body!r}; valid bodies: {list(BODIES)}"
                )
            out[body] = _vector(f"{name}[{body}]", vec, 3, lo, hi)
        return out
    return _vector(name, value, n, lo, hi)


def _vector(name, value, n, lo, hi):
    if not isinstance(value, list | tuple) or len(value) != n:
        hint = f" in the order {list(JOINT_NAMES)}" if n == N_JOINTS else ""
        raise InvalidValueError(f"{name} must be a list of {n} numbers{hint}, got {value!r}")
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        raise InvalidValueError(f"{name} must hold numbers, got {value!r}")
    _check_range(name, value, lo, hi)
    return [float(v) for v in value]


def _check_range(name, values, lo, hi):
    for v in values:
        if not np.isfinite(v) or v < lo or v > hi:
            raise InvalidValueError(f"{name} = {v} is outside the valid range [{lo}, {hi}]")


def random_profile(
    seed: int,
    severity: float = 1.0,
    base: TwinProfile | None = None,
    move_session: int | None = None,
) -> TwinProfile:
    """A random plausible NICO: deviations drawn around ``base`` (default: the nominal robot)
    with spreads scaled by ``severity`` (0 = base itself, 1 = typical, 2 = bad; at most 3).

    Spreads at severity 1 (our estimates of a hand-assembled NICO): joint offsets 1.5 deg, gains
    2 % (wrists 5 %), link origins 2 mm, fingertip 2 mm, servo stiffness and margin 20 %, gear
    play up to 0.3 deg, overshoot 0-0.04 s, screen 1 cm / 3 deg / 1 deg tilt, pixel pitch 2 %.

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
    gain_sd = np.array([0.02, 0.02, 0.02, 0.02, 0.05, 0.05]) * s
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
            "offset_rad": _clip(g("joints", "offset_rad") + rng.normal(0, 0.026, 6) * s, 0.2),
            "gain": list(np.clip(g("joints", "gain") + rng.normal(0, 1, 6) * gain_sd, 0.8, 1.2)),
            "readback_noise_rad": list(
                np.minimum(g("joints", "readback_noise_rad") + 0.0005 * s, 0.02)
            ),
        },
        servo={
            "kp": list(np.clip(g("servo", "kp") * np.exp(rng.normal(0, 0.2, 6) * s), 1, 2000)),
            "deadband_rad": list(
                np.clip(g("servo", "deadband_rad") + rng.uniform(0, 0.005, 6) * s, 0, 0.05)
            ),
            "overshoot_s": list(
                np.clip(g("servo", "overshoot_s") + rng.uniform(0, 0.04, 6) * s, 0, 0.5)
            ),
            "margin_rad": list(
                np.clip(g("servo", "margin_rad") * np.exp(rng.normal(0, 0.2, 6) * s), 0, 0.05)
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


def schema_markdown() -> str:
    """The profile schema as a Markdown table (``docs/twin_profile.md`` is generated from it)."""
    lines = [
        "| key | type | valid range | default | meaning |",
        "|---|---|---|---|---|",
    ]
    types = {
        "vec": f"list of {N_JOINTS} (joint order)",
        "f": "number",
        "int": "integer",
        "str": "string",
        "v3": "list of 3",
        "v2": "list of 2",
        "bodies": "table body = [x, y, z]",
    }
    for (section, key), (kind, _, lo, hi, _, help_) in _SCHEMA.items():
        default = _default(section, key)
        if kind == "bodies":
            default = "all zero"
        rng = "" if lo is None else f"[{lo}, {hi}]"
        lines.append(f"| `{section}.{key}` | {types[kind]} | {rng} | `{default}` | {help_} |")
    return "\n".join(lines) + "\n"


#: the profile fitted to the real NICO data, shipped with the package
DEFAULT_PROFILE_PATH = Path(__file__).with_name("profiles") / "nico_default.toml"


def default_profile() -> TwinProfile:
    """The profile fitted to the real NICO data (``profiles/nico_default.toml``)."""
    return TwinProfile.load(DEFAULT_PROFILE_PATH)

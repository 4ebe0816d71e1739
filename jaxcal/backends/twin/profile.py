"""The twin's hidden truth: a profile of how one arm deviates from its robot description's
nominal model (default: NICO's right arm).

A profile is a TOML file (schema: ``docs/twin_profile.md``); every key is optional and defaults
to the nominal robot (no deviation). Unknown keys and out-of-range values are errors that name the
key and the valid range. A profile belongs to one robot (:class:`TwinProfile`'s ``robot``): its
per-joint lists follow the robot's joints, its bodies are the description's ``[twin] bodies``, and
its nominal servo stiffness, screen place, pitch and resolution come from the robot's model and
``[screen]``. Only the twin reads a profile: the calibration code gets an ``Arm`` and a
``Touchscreen`` and nothing else.

Besides the tables of the schema, a profile may list ``[[screen_move]]`` entries: the screen moves
between sessions (:mod:`jaxcal.backends.twin.moves`). A profile without any is written without
the key, so its ``id`` is the one it had before moves existed.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from jaxcal.backends.twin.moves import ScreenMove, as_moves, validate_moves
from jaxcal.errors import InvalidValueError
from jaxcal.robot.description import RobotDescription, load_robot

# (section, key) -> (kind, shape, lo, hi, default, unit/help)
#   kind: "vec" = per-joint list (the robot's joints), "f" = float, "v3"/"v2" = list of 3/2,
#   "bodies" = a table body = [x, y, z] (the robot's [twin] bodies)
_SCHEMA: dict[tuple[str, str], tuple] = {
    ("profile", "name"): ("str", None, None, None, "nominal", "free text"),
    ("profile", "description"): ("str", None, None, None, "", "free text"),
    ("profile", "seed"): ("int", None, 0, 2**31 - 1, 0, "seed of the twin's noise"),
    ("joints", "offset_rad"): ("vec", None, -0.2, 0.2, 0.0, "joint zero offsets [rad]"),
    ("joints", "gain"): ("vec", None, 0.8, 1.2, 1.0, "joint gains (gear-ratio factors)"),
    ("joints", "readback_noise_rad"): (
        "vec",
        None,
        0.0,
        0.02,
        0.0,
        "std of joint read-back noise [rad]",
    ),
    ("servo", "kp"): ("vec", None, 1.0, 2000.0, None, "servo stiffness [N m/rad]"),
    ("servo", "damping_ratio"): ("vec", None, 0.05, 5.0, 1.0, "servo damping ratio"),
    ("servo", "deadband_rad"): (
        "vec",
        None,
        0.0,
        0.05,
        0.0,
        "gear play [rad]: no servo torque within it, and the encoder does not see it",
    ),
    ("servo", "margin_rad"): (
        "vec",
        None,
        0.0,
        0.05,
        0.0,
        "servo margin [rad] beyond the play: no torque either, and the encoder sees it",
    ),
    ("servo", "overshoot_s"): (
        "vec",
        None,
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


@functools.lru_cache(maxsize=16)
def nominal_kp(robot: RobotDescription) -> tuple[float, ...]:
    """The stiffness [N m/rad] of the position actuator of each of the robot's joints, as its
    model has it (NICO: 100 for the MX-64s, 30 for the wrists)."""
    robot_model = robot.model()
    m = robot_model.mj_model
    kp = []
    for name, j in zip(robot.joint_names, robot_model.joint_ids):
        acts = [a for a in range(m.nu) if m.actuator_trnid[a, 0] == j]
        if not acts:
            raise InvalidValueError(f"robot {robot.name!r}: joint {name!r} has no actuator")
        kp.append(float(m.actuator_gainprm[acts[0], 0]))
    return tuple(kp)


def _default(section: str, key: str, robot: RobotDescription):
    kind, n, _, _, default, _ = _SCHEMA[(section, key)]
    if section == "screen" and key in ("center_m", "pixel_pitch_mm", "resolution_px"):
        if robot.screen is None:
            raise InvalidValueError(f"robot {robot.name!r} describes no screen: no twin")
        values = {
            "center_m": robot.screen.center_m,
            "pixel_pitch_mm": robot.screen.pixel_pitch_mm,
            "resolution_px": robot.screen.resolution_px,
        }
        return list(values[key])
    if (section, key) == ("servo", "kp"):
        return list(nominal_kp(robot))
    if kind == "vec":
        return [default] * robot.n_joints
    if kind in ("v3", "v2"):
        return [default] * n
    if kind == "bodies":
        return {b: [0.0, 0.0, 0.0] for b in robot.twin.bodies}
    return default


@dataclasses.dataclass(frozen=True)
class TwinProfile:
    """A validated profile of the arm ``robot``: ``values[section][key]`` holds plain Python
    values (lists, floats). Its ``id`` hashes the values only; run folders record the robot
    beside it."""

    values: dict
    robot: RobotDescription = dataclasses.field(default_factory=load_robot, compare=False)

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def nominal(cls, robot: RobotDescription | str | None = None) -> TwinProfile:
        """The robot's nominal model itself (no deviation)."""
        return cls.from_dict({}, robot=robot)

    @classmethod
    def from_dict(
        cls, data: dict, source: str = "profile", robot: RobotDescription | str | None = None
    ) -> TwinProfile:
        robot = _robot(robot)
        values = {s: {} for s, _ in _SCHEMA}
        for section, key in _SCHEMA:
            values[section][key] = _default(section, key, robot)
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
                values[section][key] = _validate(section, key, value, source, robot)
        if robot.twin.finger_body is None and values["geometry"]["finger_stiffness_n_per_m"]:
            raise InvalidValueError(
                f"{source}: geometry.finger_stiffness_n_per_m needs a finger that gives way; "
                f"robot {robot.name!r} names no [twin] finger_body (its tool is rigid): use 0"
            )
        return cls(values, robot)

    @classmethod
    def load(cls, path: str | Path, robot: RobotDescription | str | None = None) -> TwinProfile:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError as exc:
            raise InvalidValueError(f"profile file not found: {path}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise InvalidValueError(f"{path}: not valid TOML: {exc}") from exc
        return cls.from_dict(data, source=str(path), robot=robot)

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
        return TwinProfile.from_dict(data, robot=self.robot)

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


def _robot(robot: RobotDescription | str | None) -> RobotDescription:
    if isinstance(robot, RobotDescription):
        return robot
    return load_robot(robot)


def _validate(section: str, key: str, value, source: str, robot: RobotDescription):
    kind, n, lo, hi, _, help_ = _SCHEMA[(section, key)]
    if kind == "vec":
        n = robot.n_joints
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
        bodies = robot.twin.bodies
        out = {b: [0.0, 0.0, 0.0] for b in bodies}
        for body, vec in value.items():
            if body not in bodies:
                raise InvalidValueError(
                    f"{name}: unknown body {body!r}; valid bodies of robot {robot.name!r}: "
                    f"{list(bodies)}"
                )
            out[body] = _vector(f"{name}[{body}]", vec, 3, lo, hi)
        return out
    hint = f" in the order {list(robot.joint_names)}" if kind == "vec" else ""
    return _vector(name, value, n, lo, hi, hint)


def _vector(name, value, n, lo, hi, hint=""):
    if not isinstance(value, list | tuple) or len(value) != n:
        raise InvalidValueError(f"{name} must be a list of {n} numbers{hint}, got {value!r}")
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        raise InvalidValueError(f"{name} must hold numbers, got {value!r}")
    _check_range(name, value, lo, hi)
    return [float(v) for v in value]


def _check_range(name, values, lo, hi):
    for v in values:
        if not np.isfinite(v) or v < lo or v > hi:
            raise InvalidValueError(f"{name} = {v} is outside the valid range [{lo}, {hi}]")


def schema_markdown() -> str:
    """The profile schema as a Markdown table (``docs/twin_profile.md`` is generated from it;
    the defaults shown are ``nico-right``'s)."""
    lines = [
        "| key | type | valid range | default | meaning |",
        "|---|---|---|---|---|",
    ]
    types = {
        "vec": "list, one per joint (the robot's joint order)",
        "f": "number",
        "int": "integer",
        "str": "string",
        "v3": "list of 3",
        "v2": "list of 2",
        "bodies": "table body = [x, y, z]",
    }
    robot = load_robot()
    for (section, key), (kind, _, lo, hi, _, help_) in _SCHEMA.items():
        default = _default(section, key, robot)
        if kind == "bodies":
            default = "all zero"
        rng = "" if lo is None else f"[{lo}, {hi}]"
        lines.append(f"| `{section}.{key}` | {types[kind]} | {rng} | `{default}` | {help_} |")
    return "\n".join(lines) + "\n"


def default_profile(robot: RobotDescription | str | None = None) -> TwinProfile:
    """The robot's default profile: its description's ``[twin] default_profile`` (NICO's right
    arm: fitted to the real NICO data), or its nominal model where it names none."""
    robot = _robot(robot)
    if robot.twin.default_profile is None:
        return TwinProfile.nominal(robot)
    return TwinProfile.load(robot.twin.default_profile, robot)

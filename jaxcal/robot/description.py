"""A robot as data: the description of an arm that jaxcal calibrates (:func:`load_robot`).

A description is a TOML file beside the arm's model (MJCF or URDF) that says what the model does
not: which joints jaxcal commands and how fast, the tool that touches (a site, the pad that meets
the glass, the parts of the hand that must stay above it), the servo table (ids, models, drive
directions, zero offsets and limits in the servos' own units, shadow servos), where the scene
puts the touchscreen, the height grid's shape and the refinement's priors in physical units.
Every per-joint table is keyed by the model's joint name; every unit is in its key's name.

Shipped descriptions are found by name (:func:`robot_names`); any other by its path. A wrong key,
joint, site or geom is refused with its path in the file and the valid choices.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import hashlib
import tomllib
from pathlib import Path

from jaxcal.errors import InvalidValueError, ModelError
from jaxcal.paths import shared_path
from jaxcal.robot.constants import MJCF_DIR
from jaxcal.robot.model import RobotModel, name_to_id
from jaxcal.robot.motor import Motor

SCHEMA = 1
#: the descriptions that come with jaxcal, by name
SHIPPED = {"nico-right": MJCF_DIR / "nico" / "nico-right.toml"}
#: the refinement's prior groups a description gives, with their keys
PRIOR_KEYS = {
    "joint_offset_deg": ("sd", "bound"),
    "joint_gain_error": ("sd", "bound"),
    "body_offset_mm": ("sd", "bound"),
    "fingertip_mm": ("sd", "bound"),
    "screen_position_mm": ("sd", "bound"),
    "screen_rotation_rad": ("sd", "bound"),
    "pixel_pitch": ("sd", "bound"),
    "skew_deg": ("sd", "bound"),
    "servo_blend": ("sd", "lower", "upper"),
    "gravity_compliance_rad_per_nm": ("sd", "lower", "upper"),
}


@dataclasses.dataclass(frozen=True)
class Tool:
    """The touching point: ``site`` (the pad's centre), the ``pad_geom`` that meets the glass,
    and the ``clearance_geoms`` that must stay ``min_clearance_m`` above the pad."""

    site: str
    pad_geom: str
    clearance_geoms: tuple[str, ...]
    min_clearance_m: float


@dataclasses.dataclass(frozen=True)
class Screen:
    """Where the scene puts the touchscreen: the site at its pixel origin, the geom of its active
    area, its resolution."""

    origin_site: str
    active_geom: str
    resolution_px: tuple[int, int]


@dataclasses.dataclass(frozen=True)
class RobotDescription:
    """A loaded, checked description (see the module docstring). ``sha256``: of the TOML file
    and the model files, the robot's identity in run folders and model files."""

    name: str
    summary: str
    path: Path
    model_path: Path
    scene_path: Path | None
    joint_names: tuple[str, ...]
    max_speed_rad_s: tuple[float, ...]
    tool: Tool
    protocol: float
    ticks_per_rev: int
    servo_unit: str
    servos: tuple[Motor, ...]
    screen: Screen | None
    height_grid: tuple[int, int]
    prior_bodies: tuple[str, ...]
    priors: dict
    sha256: str

    def model(self, scene: bool = False) -> RobotModel:
        """The arm's model (``scene``: inside its scene with the touchscreen)."""
        if scene and self.scene_path is None:
            raise InvalidValueError(f"robot {self.name!r} ({self.path}) names no scene")
        return RobotModel.from_xml(self.scene_path if scene else self.model_path, self.joint_names)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)


def load_nico(scene: bool = False) -> RobotModel:
    """NICO's right arm (the ``nico-right`` description's model), optionally inside the
    touchscreen scene."""
    return load_robot("nico-right").model(scene)


def robot_names() -> list[str]:
    """The names of the descriptions that come with jaxcal."""
    return sorted(SHIPPED)


def load_robot(robot: str | Path = "nico-right") -> RobotDescription:
    """The description of a shipped robot (its name, :func:`robot_names`) or in a TOML file."""
    path = SHIPPED.get(str(robot)) if isinstance(robot, str) else None
    if path is None:
        path = Path(robot)
        if path.suffix != ".toml" or not path.is_file():
            raise InvalidValueError(
                f"no robot {str(robot)!r}: give one of {', '.join(robot_names())} or the path of "
                "a description (.toml)"
            )
    stat = path.stat()
    return _load(path.resolve(), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=32)
def _load(path: Path, mtime_ns: int, size: int) -> RobotDescription:
    """One version of a description file, read and checked once (its model compiled twice)."""
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InvalidValueError(f"cannot read the robot description {path}: {exc}") from exc
    return _parse(doc, path)


class _Table:
    """One TOML table, its keys taken one by one; :meth:`done` refuses those left over."""

    def __init__(self, doc, where: str, path: Path):
        if not isinstance(doc, dict):
            raise InvalidValueError(f"{path}: {where or 'the file'} must be a table")
        self.doc, self.where, self.path, self.seen = doc, where, path, set()

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def get(self, key: str, kind, default=dataclasses.MISSING):
        self.seen.add(key)
        if key not in self.doc:
            if default is dataclasses.MISSING:
                near = difflib.get_close_matches(key, [k for k in self.doc if k not in self.seen])
                hint = f"; did you mean {near[0]}?" if near else ""
                raise InvalidValueError(f"{self.path}: {self._name(key)} is missing{hint}")
            return default
        value = self.doc[key]
        ok = isinstance(value, kind) and not (kind in (int, float) and isinstance(value, bool))
        if not ok:
            raise InvalidValueError(
                f"{self.path}: {self._name(key)} must be {_kind_name(kind)}, got {value!r}"
            )
        return value

    def table(self, key: str, required: bool = True) -> _Table | None:
        if key not in self.doc and not required:
            self.seen.add(key)
            return None
        return _Table(self.get(key, dict), self._name(key), self.path)

    def done(self) -> None:
        extra = sorted(set(self.doc) - self.seen)
        if extra:
            unknown = ", ".join(self._name(k) for k in extra)
            raise InvalidValueError(
                f"{self.path}: unknown key{'s' * (len(extra) > 1)} {unknown}; valid here: "
                f"{', '.join(sorted(self.seen))}"
            )


def _kind_name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {str: "a string", int: "an integer", float: "a number", list: "a list", dict: "a table"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def _numbers(t: _Table, key: str, n: int | None = None, default=dataclasses.MISSING):
    values = t.get(key, list, default)
    if values is default and default is not dataclasses.MISSING:
        return default
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise InvalidValueError(f"{t.path}: {t._name(key)} must be numbers, got {values!r}")
    if n is not None and len(values) != n:
        raise InvalidValueError(
            f"{t.path}: {t._name(key)} needs {n} values (one per joint), got {len(values)}"
        )
    return tuple(float(v) for v in values)


def _per_joint(t: _Table, names: tuple[str, ...]) -> tuple[float, ...]:
    """A table keyed by joint name with a number for each of ``names``."""
    values = tuple(float(t.get(n, (int, float))) for n in names)
    extra = sorted(set(t.doc) - set(names))
    if extra:
        raise InvalidValueError(
            f"{t.path}: {t.where} has {', '.join(extra)}, which joints.names does not list "
            f"({', '.join(names)})"
        )
    return values


def _file(path: Path, name: str) -> Path:
    """A model file named in the description: ``shared:REL`` in ``../shared``, else beside it."""
    if name.startswith("shared:"):
        return shared_path(*name.removeprefix("shared:").split("/"))
    return (path.parent / name).resolve()


def _parse(doc: dict, path: Path) -> RobotDescription:
    top = _Table(doc, "", path)
    schema = top.get("schema", int)
    if schema != SCHEMA:
        raise InvalidValueError(
            f"{path}: schema {schema} is not supported; this jaxcal reads {SCHEMA}"
        )
    name = top.get("name", str)
    summary = top.get("summary", str, "")
    model_path = _file(path, top.get("model", str))
    scene = top.get("scene", str, None)
    scene_path = None if scene is None else _file(path, scene)
    for p in (model_path, scene_path):
        if p is not None and not p.is_file():
            raise ModelError(f"{path}: the model file {p} does not exist")

    joints = top.table("joints")
    names = tuple(joints.get("names", list))
    if not names or not all(isinstance(n, str) for n in names) or len(set(names)) != len(names):
        raise InvalidValueError(f"{path}: joints.names must be distinct joint names, got {names}")
    RobotModel.from_xml(model_path, names)  # a joint the model lacks: its joints listed
    speeds = _per_joint(joints.table("max_speed_rad_s"), names)
    if not all(s > 0 for s in speeds):
        raise InvalidValueError(f"{path}: joints.max_speed_rad_s must be > 0, got {speeds}")
    joints.done()

    t = top.table("tool")
    tool = Tool(
        t.get("site", str),
        t.get("pad_geom", str),
        tuple(t.get("clearance_geoms", list, [])),
        float(t.get("min_clearance_m", (int, float))),
    )
    t.done()

    s = top.table("servos")
    protocol = float(s.get("protocol", (int, float)))
    if protocol not in (1.0, 2.0):
        raise InvalidValueError(f"{path}: servos.protocol must be 1.0 or 2.0, got {protocol}")
    ticks = s.get("ticks_per_rev", int)
    unit = s.get("unit", str)
    if unit not in ("motor_deg",):
        raise InvalidValueError(f"{path}: servos.unit {unit!r}: valid choices: motor_deg")
    table = s.table("joints")
    servos = tuple(_servo(table, j) for j in names)
    extra = sorted(set(table.doc) - set(names))
    if extra:
        raise InvalidValueError(
            f"{path}: servos.joints has {', '.join(extra)}, which joints.names does not list "
            f"({', '.join(names)})"
        )
    s.done()
    ids = [sv.id for sv in servos] + [i for sv in servos for i, _ in sv.shadows]
    if len(set(ids)) != len(ids):
        raise InvalidValueError(f"{path}: servo ids repeat: {sorted(ids)}")

    sc = top.table("screen", required=False)
    screen = None
    if sc is not None:
        res = tuple(int(v) for v in _numbers(sc, "resolution_px", 2))
        screen = Screen(sc.get("origin_site", str), sc.get("active_geom", str), res)
        sc.done()
    proc = top.table("procedure")
    grid = tuple(int(v) for v in _numbers(proc, "height_grid", 2))
    proc.done()
    pr = top.table("priors")
    bodies = tuple(pr.get("bodies", list, []))
    priors = {}
    for key, fields in PRIOR_KEYS.items():
        g = pr.table(key)
        priors[key] = {f: float(g.get(f, (int, float))) for f in fields}
        g.done()
    pr.done()
    top.done()

    desc = RobotDescription(
        name,
        summary,
        path,
        model_path,
        scene_path,
        names,
        speeds,
        tool,
        protocol,
        ticks,
        unit,
        servos,
        screen,
        grid,
        bodies,
        priors,
        _sha256(path, model_path, scene_path),
    )
    _check_names(desc)
    return desc


def _servo(table: _Table, joint: str) -> Motor:
    t = table.table(joint)
    direction = t.get("direction", int)
    if direction not in (1, -1):
        raise InvalidValueError(f"{t.path}: {t.where}.direction must be 1 or -1, got {direction}")
    shadows = []
    for k, sh in enumerate(t.get("shadows", list, [])):
        st = _Table(sh, f"{t.where}.shadows[{k}]", t.path)
        shadows.append((st.get("id", int), st.get("direction", int)))
        st.done()
    try:
        servo = Motor(
            joint,
            t.get("id", int),
            t.get("model", str),
            float(t.get("offset_deg", (int, float))),
            "direct" if direction == 1 else "indirect",
            _numbers(t, "limit_deg", 2),
            float(t.get("deg_scale", (int, float), 1.0)),
            tuple(shadows),
        )
    except InvalidValueError as exc:
        if str(exc).startswith(str(t.path)):
            raise
        raise InvalidValueError(f"{t.path}: {t.where}: {exc}") from exc
    t.done()
    return servo


def _check_names(desc: RobotDescription) -> None:
    """Every joint, site and geom the description names is in its model (the errors list the
    model's names)."""
    robot = desc.model()  # the joints: RobotModel refuses unknown ones, listing the valid
    m = robot.mj_model
    name_to_id(m, "site", desc.tool.site)
    for g in (desc.tool.pad_geom, *desc.tool.clearance_geoms):
        name_to_id(m, "geom", g)
    for b in desc.prior_bodies:
        name_to_id(m, "body", b)
    if desc.screen is not None:
        if desc.scene_path is None:
            raise InvalidValueError(f"{desc.path}: [screen] needs the scene that holds it")
        s = desc.model(scene=True).mj_model
        name_to_id(s, "site", desc.screen.origin_site)
        name_to_id(s, "geom", desc.screen.active_geom)


def _sha256(*paths: Path | None) -> str:
    h = hashlib.sha256()
    for p in paths:
        if p is not None:
            h.update(p.read_bytes())
    return h.hexdigest()

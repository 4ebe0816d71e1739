"""A robot as data: the description of an arm that jaxcal calibrates (:func:`load_robot`).

A description is a TOML file beside the arm's model (MJCF or URDF) that says what the model does
not: which joints jaxcal commands and how fast, the tool that touches (a site, the pad that meets
the glass, the parts of the hand that must stay above it), the servo table (ids, models, drive
directions, zero offsets and limits in the servos' own units, shadow servos), where the scene
puts the touchscreen, the height grid's shape, the refinement's priors in physical units and the
meshes recordings draw the arm with (``[visual]``).
Every per-joint table is keyed by the model's joint name; every unit is in its key's name.

A model of the arm's geometry alone gets what the twin needs from the description: position
servos (``[joints.servo_kp_nm_per_rad]``) and the ``home`` keyframe (``[joints.home_rad]``);
a servo table's placeholders are marked ``todo`` (``jaxcal robot init`` writes such a
description; the Dynamixel backend refuses them).

Shipped descriptions are found by name (:func:`robot_names`); any other by its path. A wrong key,
joint, site or geom is refused with its path in the file and the valid choices.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import tomllib
from pathlib import Path

import mujoco
import numpy as np

from jaxcal.errors import InvalidValueError, ModelError
from jaxcal.paths import MJCF_DIR
from jaxcal.robot.assembly import (
    add_home,
    add_screen,
    add_servos,
    add_tool,
    compile_spec,
    load_spec,
)
from jaxcal.robot.description_parts import (
    Screen,
    Tool,
    Twin,
    Visual,
    read_reach_limits,
    read_screen,
    read_servo,
    read_tool,
    read_twin,
    read_visual,
    resolve_file,
)
from jaxcal.robot.model import RobotModel, name_to_id
from jaxcal.robot.motor import TICKS_PER_REV, Motor
from jaxcal.robot.toml_table import Table, numbers, per_joint

SCHEMA = 1
#: the descriptions that come with jaxcal, by name
SHIPPED = {
    "nico-right": MJCF_DIR / "nico" / "nico-right.toml",
    "nico-left": MJCF_DIR / "nico" / "nico-left.toml",
    "wx250s": MJCF_DIR / "wx250s" / "wx250s.toml",
}
#: the arm of every command, experiment and benchmark run without ``--robot``, and of the
#: records and model files from before robots were data
DEFAULT_ROBOT = "nico-right"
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


@dataclasses.dataclass(frozen=True, eq=False)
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
    twin: Twin
    sha256: str
    home_rad: tuple[float, ...] | None = None
    servo_kp: tuple[float, ...] | None = None
    search_block_m: float = 0.005
    #: the URDF the model was made from (``urdf``: ``shared:REL`` or beside the description),
    #: for tools that read URDF (the PyBullet baseline of ``bench kinematics``), and its link at
    #: the tool's site (``urdf_tip_link``); None: none
    urdf: str | None = None
    urdf_tip_link: str | None = None
    #: ``[procedure.reach_limits_rad]``: per joint, the range (lo, hi) [rad] the procedure's IK
    #: keeps to within the arm's limits (-inf, inf where a joint has none): where a wide joint
    #: (a waist that turns all the way round) would let it reach the screen over the arm's back
    reach_limits_rad: tuple[tuple[float, float], ...] | None = None
    #: ``[visual]``: the meshes recordings draw the arm with
    visual: Visual = Visual()

    def reach_range(self, lower, upper) -> tuple[np.ndarray, np.ndarray]:
        """The arm's limits ``lower``, ``upper`` (n,) [rad] narrowed to the procedure's reach
        limits (the limits themselves where the description gives none)."""
        lo, hi = np.array(lower, float), np.array(upper, float)
        if self.reach_limits_rad is not None:
            r = np.asarray(self.reach_limits_rad, float)
            lo, hi = np.maximum(lo, r[:, 0]), np.minimum(hi, r[:, 1])
        return lo, hi

    def urdf_path(self) -> Path | None:
        """The URDF's path (``SharedDataMissing`` where it lies in a missing ``../shared``)."""
        return None if self.urdf is None else resolve_file(self.path, self.urdf)

    def spec(self, scene: bool = False, warn: bool = False) -> mujoco.MjSpec:
        """The arm's model as a MuJoCo spec (``scene``: with the touchscreen), assembled as
        :mod:`jaxcal.robot.assembly` says; ``warn``: warn of missing meshes."""
        if scene and self.scene_path is None and self.screen is None:
            raise InvalidValueError(
                f"robot {self.name!r} ({self.path}) has no scene: it names no scene file and "
                "no [screen]"
            )
        path = self.scene_path if scene and self.scene_path is not None else self.model_path
        spec = load_spec(path, warn=warn)
        if self.servo_kp is not None:
            add_servos(spec, self.joint_names, self.servo_kp)
        if self.home_rad is not None:
            add_home(spec, self.joint_names, self.home_rad)
        if self.tool.body is not None:
            add_tool(spec, self.tool)
        if scene and self.scene_path is None:
            add_screen(spec, self.screen)
        return spec

    def model(self, scene: bool = False) -> RobotModel:
        """The arm's model (``scene``: inside its scene with the touchscreen)."""
        path = self.scene_path if scene and self.scene_path is not None else self.model_path
        m = compile_spec(self.spec(scene), path)
        return RobotModel.from_mj_model(m, self.joint_names, source=path, description=self)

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


def load_robot(robot: str | Path | None = None) -> RobotDescription:
    """The description of a shipped robot (its name, :func:`robot_names`) or in a TOML file;
    None: :data:`DEFAULT_ROBOT`, the arm every command and experiment uses without ``--robot``."""
    robot = DEFAULT_ROBOT if robot is None else robot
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


def robot_ref(robot: RobotDescription) -> str:
    """How files refer to ``robot``: a shipped robot's name, any other's description path."""
    shipped = SHIPPED.get(robot.name)
    ours = shipped is not None and shipped.resolve() == robot.path
    return robot.name if ours else str(robot.path)


def load_recorded(record: dict) -> RobotDescription:
    """The robot a run's metadata or a model file's header records (``robot_ref``, else a
    shipped ``robot_name``); a record from before robots were data (the real NICO dataset,
    older files): ``nico-right``."""
    ref = record.get("robot_ref") or record.get("robot_name") or DEFAULT_ROBOT
    return load_robot(ref)


def expect_robot(requested: RobotDescription | str | None, record: dict, what: str):
    """The robot that ``what`` (data, a model file) records in ``record`` (see
    :func:`load_recorded`); with ``requested`` (``--robot``: a description, a name or a path),
    another robot than that is refused, with a message naming both. ``None``: what it records."""
    have = load_recorded(record)
    if requested is None:
        return have
    want = requested if isinstance(requested, RobotDescription) else load_robot(requested)
    if want.name != have.name or want.path != have.path:
        raise InvalidValueError(
            f"{what} is of robot {have.name!r} ({robot_ref(have)}), not of "
            f"{want.name!r} ({robot_ref(want)}): give --robot {robot_ref(have)}, or leave "
            "--robot out to use the robot it records"
        )
    return want


@functools.lru_cache(maxsize=32)
def _load(path: Path, mtime_ns: int, size: int) -> RobotDescription:
    """One version of a description file, read and checked once (its model compiled twice)."""
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InvalidValueError(f"cannot read the robot description {path}: {exc}") from exc
    return _parse(doc, path)


def _parse(doc: dict, path: Path) -> RobotDescription:
    top = Table(doc, "", path)
    schema = top.get("schema", int)
    if schema != SCHEMA:
        raise InvalidValueError(
            f"{path}: schema {schema} is not supported; this jaxcal reads {SCHEMA}"
        )
    name = top.get("name", str)
    summary = top.get("summary", str, "")
    model_path = resolve_file(path, top.get("model", str))
    scene = top.get("scene", str, None)
    urdf = top.get("urdf", str, None)
    urdf_tip = top.get("urdf_tip_link", str, None)
    if (urdf is None) != (urdf_tip is None):
        raise InvalidValueError(f"{path}: urdf and urdf_tip_link come together (one is missing)")
    scene_path = None if scene is None else resolve_file(path, scene)
    for p in (model_path, scene_path):
        if p is not None and not p.is_file():
            raise ModelError(f"{path}: the model file {p} does not exist")

    joints = top.table("joints")
    names = tuple(joints.get("names", list))
    if not names or not all(isinstance(n, str) for n in names) or len(set(names)) != len(names):
        raise InvalidValueError(f"{path}: joints.names must be distinct joint names, got {names}")
    RobotModel.from_mj_model(  # a joint the model lacks: its joints listed
        compile_spec(load_spec(model_path, warn=True), model_path), names, model_path
    )
    speeds = per_joint(joints.table("max_speed_rad_s"), names)
    if not all(s > 0 for s in speeds):
        raise InvalidValueError(f"{path}: joints.max_speed_rad_s must be > 0, got {speeds}")
    home, kp = (joints.table(k, required=False) for k in ("home_rad", "servo_kp_nm_per_rad"))
    home, kp = (None if t is None else per_joint(t, names) for t in (home, kp))
    if kp is not None and not all(k > 0 for k in kp):
        raise InvalidValueError(f"{path}: joints.servo_kp_nm_per_rad must be > 0, got {kp}")
    joints.done()

    tool = read_tool(top.table("tool"))
    s = top.table("servos")
    protocol = float(s.get("protocol", (int, float)))
    if protocol not in (1.0, 2.0):
        raise InvalidValueError(f"{path}: servos.protocol must be 1.0 or 2.0, got {protocol}")
    ticks = s.get("ticks_per_rev", int)
    if ticks != TICKS_PER_REV:
        raise InvalidValueError(
            f"{path}: servos.ticks_per_rev {ticks}: jaxcal drives Dynamixel MX and X series "
            f"servos, which have {TICKS_PER_REV}"
        )
    unit = s.get("unit", str)
    if unit not in ("motor_deg",):
        raise InvalidValueError(f"{path}: servos.unit {unit!r}: valid choices: motor_deg")
    table = s.table("joints")
    servos = tuple(read_servo(table, j) for j in names)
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

    screen = read_screen(top.table("screen", required=False))
    proc = top.table("procedure")
    grid = tuple(int(v) for v in numbers(proc, "height_grid", 2))
    block = float(proc.get("search_block_m", (int, float), 0.005))
    if not block > 0:
        raise InvalidValueError(f"{path}: procedure.search_block_m must be > 0, got {block}")
    reach = read_reach_limits(proc.table("reach_limits_rad", required=False), names)
    proc.done()
    pr = top.table("priors")
    bodies = tuple(pr.get("bodies", list, []))
    priors = {}
    for key, fields in PRIOR_KEYS.items():
        g = pr.table(key)
        priors[key] = {f: float(g.get(f, (int, float))) for f in fields}
        g.done()
    pr.done()
    twin = read_twin(top.table("twin", required=False), names, bodies)
    visual = read_visual(top.table("visual", required=False), urdf)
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
        twin,
        _sha256(path, model_path, scene_path, twin.default_profile),
        home,
        kp,
        block,
        urdf,
        urdf_tip,
        reach,
        visual,
    )
    _check_names(desc)
    return desc


def _check_names(desc: RobotDescription) -> None:
    """Every joint, site, body and geom the description names is in its model (the errors list
    the model's names)."""
    robot = desc.model()  # the joints: RobotModel refuses unknown ones, listing the valid
    m = robot.mj_model
    name_to_id(m, "site", desc.tool.site)
    for g in (desc.tool.pad_geom, *desc.tool.clearance_geoms, *desc.tool.side_geoms):
        name_to_id(m, "geom", g)
    for b in (*desc.prior_bodies, *desc.twin.bodies, *desc.twin.unreachable_from_table):
        name_to_id(m, "body", b)
    if desc.twin.finger_body is not None:
        name_to_id(m, "body", desc.twin.finger_body)
    for _, body in desc.visual.links:
        name_to_id(m, "body", body)
    if desc.screen is not None:
        s = desc.model(scene=True).mj_model
        name_to_id(s, "site", desc.screen.origin_site)
        name_to_id(s, "geom", desc.screen.active_geom)


def _sha256(*paths: Path | None) -> str:
    h = hashlib.sha256()
    for p in paths:
        if p is not None:
            h.update(p.read_bytes())
    return h.hexdigest()

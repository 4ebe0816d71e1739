"""A robot's MuJoCo model assembled from its description: the model file (mesh geoms whose files
are missing replaced by simple shapes, with a warning naming the files), the description's tool
added to its body when the model has no such site, and, for a description without a scene file,
the nominal touchscreen scene built from the description's ``[screen]`` numbers.

Public models often come without their meshes (a URDF or MJCF published without the STL files):
their kinematics are complete without them, and for calibration only the parts that can meet the
table or the screen matter. A missing mesh's visual geoms are dropped; its collision geoms become
a capsule from the body's origin to its children's (a sphere where the body has no child), which
collides with the world only, as NICO's geoms do.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from jaxcal.errors import ModelError

#: contact bits of the arm's stand-in shapes and tool (collide with the world: table, screen) and
#: of the generated scene's table and screen (collide with the arm), as NICO's MJCF has them
ARM_CONTACT = (2, 1)
WORLD_CONTACT = (1, 2)
#: radius of a stand-in capsule [m]: a fraction of its length, within these bounds
STAND_IN_RADIUS_M = (0.01, 0.025)
#: the generated scene: the screen device's thickness and bezel [m], and the table's margin
SCREEN_THICKNESS_M = 0.02
BEZEL_M = 0.03
TABLE_MARGIN_M = 0.1


class MissingMeshWarning(UserWarning):
    """A model's mesh or texture files are missing; simple shapes stand in for the meshes."""


def load_spec(path: Path, warn: bool = True) -> mujoco.MjSpec:
    """The model file ``path`` parsed, its missing meshes and textures replaced or dropped
    (``warn``: with a :class:`MissingMeshWarning` naming them)."""
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise ModelError(f"MuJoCo cannot read {path}: {exc}") from exc
    missing = _replace_missing_meshes(spec, path) + _drop_missing_textures(spec, path)
    if missing and warn:
        warnings.warn(
            f"{path.name}: {len(missing)} mesh or texture files are missing "
            f"({', '.join(sorted(missing))}); simple shapes stand in for the meshes (kinematics "
            "are unchanged; contacts of the arm's links are approximate)",
            MissingMeshWarning,
            stacklevel=3,
        )
    return spec


def compile_spec(spec: mujoco.MjSpec, source: Path) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        raise ModelError(f"MuJoCo cannot compile {source}: {exc}") from exc


def _asset_path(path: Path, folder: str, file: str) -> Path:
    p = Path(file)
    return p if p.is_absolute() else path.parent / folder / p


def missing_meshes(path: Path) -> list[str]:
    """The mesh files that the model file ``path`` names and that are missing."""
    spec = mujoco.MjSpec.from_file(str(path))
    return [m.file for m in _missing_meshes(spec, path).values()]


def _missing_meshes(spec: mujoco.MjSpec, path: Path) -> dict:
    """The meshes of ``spec`` (read from ``path``) whose files are missing, by name."""
    return {
        mesh.name or Path(mesh.file).stem: mesh
        for mesh in spec.meshes
        if mesh.file and not _asset_path(path, spec.meshdir, mesh.file).is_file()
    }


def _replace_missing_meshes(spec: mujoco.MjSpec, path: Path) -> list[str]:
    gone = _missing_meshes(spec, path)
    for geom in list(spec.geoms):
        if geom.type != mujoco.mjtGeom.mjGEOM_MESH or geom.meshname not in gone:
            continue
        body = geom.parent
        if geom.contype == 0 and geom.conaffinity == 0:  # visual only
            spec.delete(geom)
            continue
        _stand_in(body, geom, f"{body.name}/{geom.meshname}")
        spec.delete(geom)
    for mesh in gone.values():
        spec.delete(mesh)
    return [m.file for m in gone.values()]


def _stand_in(body, geom, name: str) -> None:
    """A capsule from ``body``'s origin to the mean of its children's origins, or a sphere."""
    ends = [np.asarray(c.pos, float) for c in body.bodies]
    end = np.mean(ends, axis=0) if ends else np.zeros(3)
    length = float(np.linalg.norm(end))
    radius = float(np.clip(0.15 * length, *STAND_IN_RADIUS_M))
    shape = body.add_geom(
        name=geom.name or name,
        contype=ARM_CONTACT[0],
        conaffinity=ARM_CONTACT[1],
        density=geom.density,
        group=geom.group,
        rgba=[0.6, 0.6, 0.65, 1.0],
    )
    if length > 2 * radius:
        shape.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        shape.fromto = [0.0, 0.0, 0.0, *end]
        shape.size = [radius, 0.0, 0.0]
    else:
        shape.type = mujoco.mjtGeom.mjGEOM_SPHERE
        shape.size = [radius, 0.0, 0.0]
        shape.pos = end / 2


def _drop_missing_textures(spec: mujoco.MjSpec, path: Path) -> list[str]:
    gone = []
    for tex in list(spec.textures):
        if tex.file and not _asset_path(path, spec.texturedir, tex.file).is_file():
            gone.append(tex.file)
            name = tex.name or Path(tex.file).stem
            for mat in spec.materials:
                mat.textures = ["" if t == name else t for t in mat.textures]
            spec.delete(tex)
    return gone


def tool_parts(tool) -> list[tuple[str, dict]]:
    """The elements a description's tool adds to its body, as (kind, attributes): the site,
    the sphere pad and, where ``stylus_from_m`` is given, the stylus that holds it (one
    definition for the model jaxcal assembles and the calibrated MJCF it exports)."""
    tip = np.asarray(tool.pos_m, float)
    r = tool.pad_radius_m
    kw = dict(contype=ARM_CONTACT[0], conaffinity=ARM_CONTACT[1], mass=0.002)
    parts = [
        ("site", dict(name=tool.site, pos=tip, size=[0.003, 0, 0], rgba=[1, 0.2, 0.2, 1])),
        (
            "geom",
            dict(
                name=tool.pad_geom,
                type="sphere",
                size=[r, 0, 0],
                pos=tip,
                friction=[0.8, 0.01, 0.001],
                **kw,
            ),
        ),
    ]
    if tool.stylus_from_m is not None:
        start = np.asarray(tool.stylus_from_m, float)
        axis = (tip - start) / np.linalg.norm(tip - start)
        end = tip - axis * 3 * r  # the stylus body stops short of the pad
        parts.append(
            (
                "geom",
                dict(
                    name=f"{tool.site}_stylus",
                    type="capsule",
                    size=[r, 0, 0],
                    fromto=[*start, *end],
                    **kw,
                ),
            )
        )
    return parts


_GEOM_TYPES = {"sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE}


def add_tool(spec: mujoco.MjSpec, tool) -> None:
    """Add a description's tool (a site, its pad and the stylus that holds it) to its body."""
    body = spec.body(tool.body)
    if body is None:
        names = [b.name for b in spec.bodies if b.name]
        raise ModelError(f"tool.body {tool.body!r} is not a body of the model; bodies: {names}")
    for kind, attrs in tool_parts(tool):
        if kind == "site":
            body.add_site(**attrs)
        else:
            body.add_geom(**{**attrs, "type": _GEOM_TYPES[attrs["type"]]})


def add_screen(spec: mujoco.MjSpec, screen) -> None:
    """The nominal scene of a description without a scene file: a table and, lying on it, the
    touchscreen at ``screen.center_m`` turned by ``screen.yaw_rad``, named as jaxcal's scenes
    name their parts (body ``touchscreen``, geoms ``screen`` and ``screen_active``, sites
    ``screen_center`` and ``screen_px_origin``: pixel x along the body's -y, pixel y along -x)."""
    w, h = screen.resolution_px
    px, py = (p * 1e-3 for p in screen.pixel_pitch_mm)
    half = np.array([h * py / 2, w * px / 2])  # body x = -px_y, body y = -px_x
    centre = np.asarray(screen.center_m, float)
    t = SCREEN_THICKNESS_M / 2
    world = spec.worldbody
    world.add_light(name="top", pos=[centre[0], centre[1], centre[2] + 1.2], dir=[0, 0, -1])
    R = Rotation.from_euler("z", screen.yaw_rad)
    reach = np.abs(R.as_matrix()[:2, :2]) @ (half + BEZEL_M) + TABLE_MARGIN_M
    table_top = centre[2] - SCREEN_THICKNESS_M
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[reach[0], reach[1], 0.02],
        pos=[centre[0], centre[1], table_top - 0.02],
        rgba=[0.55, 0.42, 0.3, 1],
        contype=WORLD_CONTACT[0],
        conaffinity=WORLD_CONTACT[1],
    )
    body = world.add_body(
        name="touchscreen", pos=centre - [0, 0, t], quat=R.as_quat(scalar_first=True)
    )
    body.add_geom(
        name="screen",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half[0] + BEZEL_M, half[1] + BEZEL_M, t],
        rgba=[0.08, 0.08, 0.08, 1],
        contype=WORLD_CONTACT[0],
        conaffinity=WORLD_CONTACT[1],
        friction=[0.3, 0.005, 0.0001],
    )
    body.add_geom(
        name="screen_active",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half[0], half[1], 0.0002],
        pos=[0, 0, t - 0.0001],
        rgba=[0.15, 0.25, 0.45, 1],
        contype=0,
        conaffinity=0,
    )
    body.add_site(name="screen_center", pos=[0, 0, t], size=[0.003, 0, 0])
    body.add_site(
        name="screen_px_origin",
        pos=[half[0], half[1], t],
        quat=[0, np.sqrt(0.5), -np.sqrt(0.5), 0],
        size=[0.003, 0, 0],
    )


#: the reflected rotor inertia [kg m^2] a joint with an added servo gets where the model gives
#: none: an X-series servo's geared rotor, as MuJoCo Menagerie's WidowX 250 has it
SERVO_ARMATURE = 0.1


def add_servos(spec: mujoco.MjSpec, joints: tuple[str, ...], kp: tuple[float, ...]) -> None:
    """Position servos of stiffness ``kp`` [N m/rad] for the ``joints`` no actuator drives (a
    model of the arm's geometry alone): what the twin's servos act through; such a joint without
    armature gets :data:`SERVO_ARMATURE` (a bare link's inertia alone makes a stiff servo
    oscillate faster than the twin's time step resolves)."""
    driven = {a.target for a in spec.actuators}
    for joint, k in zip(joints, kp):
        if joint in driven:
            continue
        act = spec.add_actuator(name=f"{joint}_servo", target=joint)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=float(k))
        j = spec.joint(joint)
        if not j.armature:
            j.armature = SERVO_ARMATURE


def add_home(spec: mujoco.MjSpec, joints: tuple[str, ...], q: tuple[float, ...]) -> None:
    """The keyframe ``home`` with the arm's ``joints`` at ``q`` [rad] (the model's other joints
    where its first keyframe, else its reference pose, has them); it replaces a ``home`` the
    model has."""
    m = spec.compile()
    qpos = np.array(m.key_qpos[0] if m.nkey else m.qpos0, dtype=float)
    for joint, v in zip(joints, q):
        qpos[m.joint(joint).qposadr[0]] = v
    for key in list(spec.keys):
        if key.name == "home":
            spec.delete(key)
    key = spec.add_key(name="home")
    key.qpos = qpos.tolist()
    if m.nu:
        ctrl = np.zeros(m.nu)
        for a in range(m.nu):  # position servos hold where home has their joints
            if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
                ctrl[a] = qpos[m.jnt_qposadr[m.actuator_trnid[a, 0]]]
        key.ctrl = ctrl.tolist()

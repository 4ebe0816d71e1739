"""The arm as recordings draw it: the robot's own meshes, each carried by a body of the arm's
MJCF and posed by that model's kinematics at the read-back joints (:func:`arm_visual`,
:func:`body_poses`).

Where the geometry comes from, body by body:

1. The visual meshes and shapes of the URDF the robot's description names (``[visual]``, see
   :class:`jaxcal.robot.description_parts.Visual`). Each URDF link is drawn on the model's body
   of its name. A link without a body of its own (MuJoCo fuses links joined by fixed joints; a
   part the model does not move, a humanoid's head) rides on its nearest ancestor that has one,
   at the URDF's joint origins between them. The URDF's link frames must be the model's body
   frames, as they are in a model made from that URDF. The tool's tip link (``urdf_tip_link``)
   is not drawn: its marker would hide the touches.
2. Where there is no URDF, or a body's URDF meshes are missing or unreadable: the model's own
   visible geoms (MuJoCo's groups 0-2): its meshes (a model that comes with them) and its
   shapes (capsules, boxes, cylinders, spheres, ellipsoids), tessellated.

:attr:`ArmVisual.source` says what was drawn from what; the recording shows it as a label above
the arm and as the recording property ``arm``.

Entities: ``ROOT/BODY/mesh`` (static, in the body's frame) and ``ROOT/BODY`` (the body's pose, a
``Transform3D`` per touch or static), ``ROOT/source`` (the label); ``ROOT``: ``world/arm``.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from jaxcal.errors import ModelError
from jaxcal.modelio.urdf_tree import load_urdf, resolve_mesh
from jaxcal.paths import SharedDataMissing
from jaxcal.robot.assembly import missing_meshes
from jaxcal.robot.description_parts import resolve_file

#: the colour of a URDF visual without a material (RGBA 0..255)
DEFAULT_RGBA = (190, 190, 190, 255)
#: the MuJoCo geom groups a viewer shows by default (the higher ones hold collision shapes)
VISIBLE_GROUPS = 3
_PRIMITIVES = {
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
}


@dataclasses.dataclass(frozen=True)
class BodyMesh:
    """What one body (``body``, index ``body_id`` of the model) carries, as one mesh in the
    body's frame: ``vertices`` (n, 3) [m] and
    ``normals`` (n, 3) float32, ``triangles`` (m, 3) uint32, ``colors`` (n, 4) RGBA uint8."""

    body: str
    body_id: int
    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    colors: np.ndarray


@dataclasses.dataclass(frozen=True)
class ArmVisual:
    """The arm's geometry per body (:func:`arm_visual`). ``from_urdf``: the bodies drawn from
    the URDF's meshes; ``missing``: the mesh files that were not found or not readable;
    ``source``: one line saying so; ``label_at``: where the recording writes it [m]."""

    meshes: tuple[BodyMesh, ...]
    from_urdf: tuple[str, ...]
    missing: tuple[str, ...]
    source: str
    label_at: np.ndarray


def body_entity(model: mujoco.MjModel, body: int) -> str:
    """The entity name of ``model``'s body ``body`` (its name, or ``body<i>`` if unnamed)."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
    return name or f"body{body}"


def moving_bodies(model: mujoco.MjModel) -> np.ndarray:
    """The bodies a recording poses: every body but the world."""
    return np.arange(1, model.nbody)


def body_poses(model, data, qpos_adr, q, bodies=None):
    """The poses of ``bodies`` (default :func:`moving_bodies`) of ``model`` at joints ``q``
    (k, n) (the other joints at ``qpos0``; ``data`` is overwritten): positions (k, b, 3) [m]
    and quaternions xyzw (k, b, 4) in the model's world frame."""
    bodies = moving_bodies(model) if bodies is None else np.asarray(bodies, int)
    q = np.atleast_2d(np.asarray(q, float))
    pos = np.empty((len(q), len(bodies), 3))
    quat = np.empty((len(q), len(bodies), 4))
    for i, qi in enumerate(q):
        data.qpos[:] = model.qpos0
        data.qpos[qpos_adr] = qi
        mujoco.mj_kinematics(model, data)
        pos[i] = data.xpos[bodies]
        quat[i] = data.xquat[bodies][:, [1, 2, 3, 0]]
    return pos, quat


def arm_visual(robot) -> ArmVisual:
    """The geometry a recording draws ``robot`` (a :class:`jaxcal.robot.model.RobotModel`)
    with: its description's URDF meshes where they are found, its model's geoms elsewhere
    (see the module docstring)."""
    model = robot.mj_model
    names = {body_entity(model, b): b for b in range(model.nbody)}
    visual = None if robot.description is None else robot.description.visual
    urdf_name, urdf_parts, missing = None, {}, []
    if visual is not None and visual.urdf is not None:
        tip = robot.description.urdf_tip_link if visual.urdf == robot.description.urdf else None
        try:
            path = resolve_file(robot.description.path, visual.urdf)
            urdf_parts, missing = _urdf_parts(path, set(names), dict(visual.links), {tip})
        except (SharedDataMissing, ModelError):  # no URDF, or an unreadable one: the shapes
            missing.append(visual.urdf)
        else:
            urdf_name = path.name
    if robot.description is not None:  # the model's own mesh files, replaced by shapes
        missing += missing_meshes(robot.description.model_path)
    meshes, from_urdf, shapes = [], [], []
    for name, b in names.items():
        parts = urdf_parts.get(name)
        if parts is not None:
            from_urdf.append(name)
        else:
            parts = _geom_parts(model, b)
            shapes += [name] * bool(parts)
        if parts:
            meshes.append(_merge(name, b, parts))
    return ArmVisual(
        tuple(meshes),
        tuple(from_urdf),
        tuple(missing),
        _source(urdf_name, from_urdf, shapes, missing, visual),
        _label_at(model, meshes, robot.description),
    )


def _source(urdf_name, from_urdf, shapes, missing, visual) -> str:
    """One line: what the arm is drawn from."""
    names = sorted(missing)
    more = f", ... ({len(names)} files)" if len(names) > 3 else ""
    gone = f" (not found: {', '.join(names[:3])}{more})" if names else ""
    if from_urdf and not shapes:
        return f"arm: the meshes of {urdf_name}"
    if from_urdf:
        return f"arm: the meshes of {urdf_name}; the model's shapes for {', '.join(shapes)}{gone}"
    if missing:
        return f"arm: the model's shapes standing in for its meshes{gone}"
    if visual is None or visual.urdf is None:
        return "arm: the model's own geoms"
    return f"arm: the model's own geoms ({urdf_name} has no meshes of its bodies)"


def _label_at(model, meshes, description) -> np.ndarray:
    """Where the label goes: 3 cm above the arm at its ``qpos0`` pose, over the middle between
    its base and the screen its description expects (over its middle without one) [m]."""
    if not meshes:
        return np.zeros(3)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    pts = np.concatenate(
        [m.vertices @ data.xmat[m.body_id].reshape(3, 3).T + data.xpos[m.body_id] for m in meshes]
    )
    screen = None if description is None else description.screen
    if screen is None:
        middle = pts[:, :2].mean(0)
    else:
        middle = (data.xpos[1, :2] + np.asarray(screen.center_m[:2])) / 2
    return np.r_[middle, pts[:, 2].max() + 0.03]


# -- the URDF's visuals ----------------------------------------------------------------------------
def _urdf_parts(path: Path, bodies: set[str], links: dict[str, str], skip: set):
    """The URDF's visuals per body that carries them ({body: [(mesh, rgba)]}), and the mesh
    files missing; a body with one of its files missing is left out (its geoms stand in).
    ``skip``: links not drawn (the tool's tip link, whose marker would hide the touches)."""
    robot = load_urdf(path).robot
    materials = {m.name: m for m in robot.materials}
    parent = {j.child: j for j in robot.joints}
    parts: dict[str, list] = {}
    broken: set[str] = set()
    missing: list[str] = []
    for link in robot.links:
        if not link.visuals or link.name in skip:
            continue
        carrier = _carrier(link.name, bodies, links, parent)
        if carrier is None:
            continue
        body, T_link = carrier
        for v in link.visuals:
            T = T_link @ (np.eye(4) if v.origin is None else np.asarray(v.origin, float))
            mesh, why = _urdf_geometry(path, v.geometry)
            if mesh is None:
                if why is not None:
                    missing.append(why)
                    broken.add(body)
                continue
            parts.setdefault(body, []).append((mesh.copy().apply_transform(T), _rgba(v, materials)))
    return {b: p for b, p in parts.items() if b not in broken}, sorted(set(missing))


def _carrier(link: str, bodies: set[str], links: dict[str, str], parent: dict):
    """The body that carries URDF link ``link`` and the link's pose in its frame (4x4), or
    None where no ancestor of the link is a body of the model."""
    T, name = np.eye(4), link
    while links.get(name, name) not in bodies:
        joint = parent.get(name)
        if joint is None:
            return None
        T = (np.eye(4) if joint.origin is None else np.asarray(joint.origin, float)) @ T
        name = joint.parent
    return links.get(name, name), T


def _urdf_geometry(urdf: Path, g):
    """A URDF visual's geometry as a mesh in the visual's frame, or (None, what was missing);
    (None, None) for a geometry nothing can draw."""
    if g.mesh is not None:
        file = resolve_mesh(g.mesh.filename, urdf.parent)
        mesh = None if file is None else _load_mesh(str(file))
        if mesh is None:
            return None, Path(g.mesh.filename).name
        scale = 1.0 if g.mesh.scale is None else np.broadcast_to(g.mesh.scale, 3)
        return mesh.copy().apply_scale(scale), None
    if g.box is not None:
        return trimesh.creation.box(extents=g.box.size), None
    if g.cylinder is not None:
        return trimesh.creation.cylinder(radius=g.cylinder.radius, height=g.cylinder.length), None
    if g.sphere is not None:
        return trimesh.creation.icosphere(subdivisions=2, radius=g.sphere.radius), None
    return None, None


@functools.lru_cache(maxsize=64)
def _load_mesh(path: str):
    """The mesh in file ``path`` (None where it is missing or unreadable); read once."""
    if not Path(path).is_file():
        return None
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception:  # noqa: BLE001  (any reader's failure: the shapes stand in, and say so)
        return None
    return mesh if isinstance(mesh, trimesh.Trimesh) and len(mesh.faces) else None


def _rgba(visual, materials: dict) -> tuple[int, ...]:
    mat = visual.material
    color = None if mat is None else mat.color
    if color is None and mat is not None and mat.name in materials:
        color = materials[mat.name].color
    if color is None:
        return DEFAULT_RGBA
    return tuple(int(round(255 * c)) for c in np.clip(color.rgba, 0, 1))


# -- the model's geoms -----------------------------------------------------------------------------
def _geom_parts(model: mujoco.MjModel, body: int) -> list:
    """The visible geoms of ``body`` (those of a viewer's groups; the others where it has none
    there, as when the stand-ins of missing meshes are its collision shapes) as meshes in its
    frame, with their colours."""
    parts = []
    geoms = np.flatnonzero(model.geom_bodyid == body)
    shown = geoms[model.geom_group[geoms] < VISIBLE_GROUPS]
    for g in shown if len(shown) else geoms:
        kind = _PRIMITIVES.get(int(model.geom_type[g]))
        rgba = model.geom_rgba[g]
        if model.geom_matid[g] >= 0:
            rgba = model.mat_rgba[model.geom_matid[g]]
        if kind is None or rgba[3] == 0:
            continue
        mesh = _geom_mesh(model, g, kind)
        T = np.eye(4)
        T[:3, :3] = _quat_matrix(model.geom_quat[g])
        T[:3, 3] = model.geom_pos[g]
        color = tuple(int(round(255 * c)) for c in np.clip(rgba, 0, 1))
        parts.append((mesh.apply_transform(T), color))
    return parts


def _geom_mesh(model, g: int, kind: str) -> trimesh.Trimesh:
    size = model.geom_size[g]
    if kind == "capsule":
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[16, 8])
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    if kind == "box":
        return trimesh.creation.box(extents=2 * size)
    if kind in ("sphere", "ellipsoid"):
        scale = size[:1].repeat(3) if kind == "sphere" else size
        return trimesh.creation.icosphere(subdivisions=2).apply_scale(scale)
    m = model.geom_dataid[g]
    v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
    f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
    return trimesh.Trimesh(model.mesh_vert[v0 : v0 + nv], model.mesh_face[f0 : f0 + nf])


def _quat_matrix(wxyz) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(wxyz, float))
    return R.reshape(3, 3)


def _merge(body: str, body_id: int, parts) -> BodyMesh:
    """Parts ``[(mesh, rgba)]`` as one mesh with per-vertex colours."""
    verts, tris, normals, colors, n = [], [], [], [], 0
    for mesh, rgba in parts:
        verts.append(mesh.vertices)
        tris.append(mesh.faces + n)
        normals.append(mesh.vertex_normals)
        colors.append(np.tile(np.asarray(rgba, np.uint8), (len(mesh.vertices), 1)))
        n += len(mesh.vertices)
    return BodyMesh(
        body,
        int(body_id),
        np.concatenate(verts).astype(np.float32),
        np.concatenate(tris).astype(np.uint32),
        np.concatenate(normals).astype(np.float32),
        np.concatenate(colors),
    )


# -- logging ---------------------------------------------------------------------------------------
def log_arm(rr, rec, visual: ArmVisual, root: str = "world/arm", color=None) -> None:
    """Log the arm's meshes (static, each in its body's frame) under ``root`` and the label
    saying what they are (``color``: one RGBA for all, else their own)."""
    esc = rr.escape_entity_path_part
    for m in visual.meshes:
        rec.log(
            f"{root}/{esc(m.body)}/mesh",
            rr.Mesh3D(
                vertex_positions=m.vertices,
                triangle_indices=m.triangles,
                vertex_normals=m.normals,
                vertex_colors=m.colors if color is None else None,
                albedo_factor=color,
            ),
            static=True,
        )
    rec.log(
        f"{root}/source",
        rr.Points3D(
            [visual.label_at], radii=0.0005, labels=[visual.source], colors=[200, 200, 200]
        ),
        static=True,
    )


def send_arm_poses(rr, rec, model, indexes, pos, quat, root: str = "world/arm") -> None:
    """Send the bodies' poses ``pos`` (k, b, 3), ``quat`` (k, b, 4) (of :func:`body_poses`) as
    columns at ``indexes`` (one row each)."""
    esc = rr.escape_entity_path_part
    for j, b in enumerate(moving_bodies(model)):
        rec.send_columns(
            f"{root}/{esc(body_entity(model, b))}",
            indexes=indexes,
            columns=rr.Transform3D.columns(translation=pos[:, j], quaternion=quat[:, j]),
        )


def log_arm_pose(rr, rec, model, pos, quat, root: str = "world/arm") -> None:
    """Log one pose of the bodies (``pos`` (b, 3), ``quat`` (b, 4)) as static transforms."""
    esc = rr.escape_entity_path_part
    for j, b in enumerate(moving_bodies(model)):
        rec.log(
            f"{root}/{esc(body_entity(model, b))}",
            rr.Transform3D(translation=pos[j], quaternion=quat[j]),
            static=True,
        )

"""Checks of a robot model file (URDF or MJCF) for what breaks MuJoCo or calibration silently.

Each check returns ``Finding``s with a stable ``code``:

- ``duplicate-name``: a link/joint (URDF) or body/joint/site/geom (MJCF) name used twice.
- ``fused-frame`` (URDF): a fixed-joint leaf link that MuJoCo's URDF import (``fusestatic``, on by
  default) fuses into its parent, so the frame cannot be looked up by name.
- ``missing-ee-frame`` (MJCF): no site on any leaf body and none named like an end effector.
- ``tiny-mass`` / ``tiny-inertia``: mass [kg] or principal moment [kg m^2] of a moving link/body
  below the floors; an error where MuJoCo refuses it (below mjMINVAL for the rigid group).
- ``unresolved-mesh``: a mesh file that does not exist; ``mesh-format``: one MuJoCo cannot read.
- ``angle-units`` (MJCF): hinge ranges that look like radians while the compiler reads degrees
  (MuJoCo's default), or like degrees under ``angle="radian"``.
- ``no-limits``: a revolute/prismatic/hinge/slide joint without range (URDF continuous: info).
- ``invalid-model`` / ``compile-error``: the tree cannot be built / MuJoCo refuses the MJCF.

Raw-XML checks (duplicates, angles, meshes of an MJCF) do not follow ``<include>``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

import mujoco
import numpy as np

from jaxcal.errors import InvalidValueError, ModelError
from jaxcal.modelio.urdf_tree import (
    DEFAULT_MIN_INERTIA,
    DEFAULT_MIN_MASS,
    MESH_FORMATS,
    MJ_MINVAL,
    KinematicTree,
    duplicates,
    inertia_in_frame,
    load_urdf,
    resolve_mesh,
)

SUFFIXES = (".urdf", ".xml")
#: Site names that mark an end effector (matched case-insensitively anywhere in the name).
_EE_NAME = re.compile(r"end_?effector|tool|tcp|tip|finger|grip|hand|ee($|_)", re.IGNORECASE)


@dataclasses.dataclass(frozen=True)
class Finding:
    """One problem found in a model file.

    Attributes:
        severity: 'error' (MuJoCo refuses it or it is certainly wrong), 'warning' or 'info'.
        code: a short stable id, e.g. 'fused-frame' (see the module docstring).
        message: what is wrong with which element and what to do.
        element: the name of the element concerned ('' for the whole model).
    """

    severity: str
    code: str
    message: str
    element: str


def lint_model(
    path: str | Path,
    *,
    min_mass: float = DEFAULT_MIN_MASS,
    min_inertia: float = DEFAULT_MIN_INERTIA,
) -> list[Finding]:
    """Check a ``.urdf`` or MJCF ``.xml`` file; returns the findings (empty when all is well).

    ``min_mass`` [kg] and ``min_inertia`` [kg m^2] are the floors below which a moving link's mass
    or principal moment is reported.

    Raises:
        InvalidValueError: the file extension is neither '.urdf' nor '.xml'.
        ModelError: the file does not exist or is not XML.
    """
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise InvalidValueError(f"cannot lint {path.name!r}: valid extensions are {SUFFIXES}")
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"{path} is not well-formed XML: {exc}") from exc
    if path.suffix.lower() == ".urdf":
        return _lint_urdf(path, root, min_mass, min_inertia)
    return _lint_mjcf(path, root, min_mass, min_inertia)


def _duplicates(kinds: Iterable[tuple[str, list[str]]]) -> list[Finding]:
    return [
        Finding(
            "error",
            "duplicate-name",
            f"{kind} name {name!r} is used more than once; give each {kind} its own name",
            name,
        )
        for kind, names in kinds
        for name in duplicates(names)
    ]


def _named(root: ET.Element, tag: str) -> list[str]:
    return [e.get("name") for e in root.iter(tag) if e.get("name")]


# ----------------------------------------------------------------------------------------- URDF


def _lint_urdf(path: Path, root: ET.Element, min_mass, min_inertia) -> list[Finding]:
    # yourdfpy's link and joint maps keep one of each name: count names in the raw XML.
    findings = _duplicates([("link", _named(root, "link")), ("joint", _named(root, "joint"))])
    try:
        urdf = load_urdf(path)
        tree = KinematicTree.from_urdf(urdf)
    except ModelError as exc:
        if not findings:
            findings.append(Finding("error", "invalid-model", str(exc), ""))
        return findings
    fusestatic = next((c.get("fusestatic") for c in root.iter("compiler")), "true")
    if fusestatic.lower() != "false":
        findings += _fused_frames(tree)
    findings += _urdf_masses(tree, min_mass, min_inertia)
    findings += _urdf_meshes(urdf, path.parent)
    for j in urdf.robot.joints:
        lim = j.limit
        if j.type == "continuous":
            findings.append(
                Finding(
                    "info",
                    "no-limits",
                    f"joint {j.name!r} is continuous "
                    "(no limits); MuJoCo writes it as an unlimited hinge",
                    j.name,
                )
            )
        elif j.type in ("revolute", "prismatic") and (
            lim is None or None in (lim.lower, lim.upper)
        ):
            findings.append(
                Finding(
                    "warning",
                    "no-limits",
                    f"{j.type} joint {j.name!r} has no "
                    "<limit lower= upper=>; add the joint's range",
                    j.name,
                )
            )
    return findings


def _fused_frames(tree: KinematicTree) -> list[Finding]:
    return [
        Finding(
            "warning",
            "fused-frame",
            f"link {name!r} hangs from fixed joint {tree.parent_joint[name].name!r} without "
            "children: MuJoCo's URDF import (compiler fusestatic, on by default) fuses it "
            f"into {tree.parent_joint[name].parent!r} and the frame is lost. Convert with "
            "jaxcal.modelio.convert_urdf (`jaxcal convert`), which keeps it as a site, or add "
            "a site at that frame",
            name,
        )
        for name in tree.links
        if tree.is_fixed_leaf(name)
    ]


def _rigid_group(tree: KinematicTree, head: str) -> dict[str, np.ndarray]:
    """Links welded to ``head`` by fixed joints -> their pose in the head frame (4x4)."""
    poses, stack = {head: np.eye(4)}, [head]
    while stack:
        name = stack.pop()
        for j in tree.child_joints[name]:
            if j.type == "fixed":
                poses[j.child] = poses[name] @ (np.eye(4) if j.origin is None else j.origin)
                stack.append(j.child)
    return poses


def _composite(parts: list[tuple[float, np.ndarray, np.ndarray]]) -> tuple[float, float]:
    """Total mass and smallest principal moment about the joint centre of mass of rigid parts
    given as (mass [kg], centre of mass [m], inertia about it [kg m^2]) in one frame."""
    mass = sum(m for m, _, _ in parts)
    if mass <= 0:
        return 0.0, 0.0
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = sum(
        i + m * (np.dot(c - com, c - com) * np.eye(3) - np.outer(c - com, c - com))
        for m, c, i in parts
    )
    return mass, float(np.linalg.eigvalsh(inertia)[0])


def _urdf_masses(tree: KinematicTree, min_mass, min_inertia) -> list[Finding]:
    findings = []
    for head, joint in tree.parent_joint.items():
        if joint.type == "fixed":
            continue
        group = _rigid_group(tree, head)  # what MuJoCo moves as one body on this joint
        parts = []
        for name, T in group.items():
            inertial = tree.links[name].inertial
            if inertial is not None and inertial.mass:
                com, inertia = inertia_in_frame(inertial)
                parts.append(
                    (inertial.mass, T[:3, :3] @ com + T[:3, 3], T[:3, :3] @ inertia @ T[:3, :3].T)
                )
        mass, moment = _composite(parts)
        refused = mass < MJ_MINVAL or moment < MJ_MINVAL
        why = (
            f"MuJoCo refuses it (the mass or inertia moved by joint {joint.name!r} is below "
            "mjMINVAL)"
            if refused
            else "MuJoCo accepts it but it is unphysical"
        )
        for name in group:
            inertial = tree.links[name].inertial
            link_mass = 0.0 if inertial is None or not inertial.mass else inertial.mass
            link_moment = (
                float(np.linalg.eigvalsh(inertia_in_frame(inertial)[1])[0]) if link_mass else 0.0
            )
            severity = "error" if refused else "warning"
            if link_mass < min_mass and (refused or link_mass > 0):
                findings.append(
                    Finding(
                        severity,
                        "tiny-mass",
                        f"link {name!r} has mass "
                        f"{link_mass:.3g} kg < {min_mass:g} kg; {why}. Give it a "
                        "realistic mass (convert_urdf bounds it)",
                        name,
                    )
                )
            if link_mass and link_moment < min_inertia:
                findings.append(
                    Finding(
                        severity,
                        "tiny-inertia",
                        f"link {name!r} has principal "
                        f"moment {link_moment:.3g} kg m^2 < {min_inertia:g}; "
                        f"{why}. Give it a realistic inertia (convert_urdf "
                        "bounds it)",
                        name,
                    )
                )
    return findings


def _urdf_meshes(urdf, base_dir: Path) -> list[Finding]:
    findings, seen = [], set()
    for link in urdf.robot.links:
        for g in [v.geometry for v in link.visuals] + [c.geometry for c in link.collisions]:
            if g is None or g.mesh is None or g.mesh.filename in seen:
                continue
            seen.add(fname := g.mesh.filename)
            resolved = resolve_mesh(fname, base_dir)
            if resolved is None:
                findings.append(
                    Finding(
                        "warning",
                        "unresolved-mesh",
                        f"link {link.name!r}: mesh "
                        f"{fname!r} not found relative to {base_dir}; fix the "
                        "path or pass mesh_dir to convert_urdf",
                        link.name,
                    )
                )
            elif resolved.suffix.lower() not in MESH_FORMATS:
                findings.append(
                    Finding(
                        "warning",
                        "mesh-format",
                        f"link {link.name!r}: mesh "
                        f"{fname!r} is not one of {list(MESH_FORMATS)}, which "
                        "MuJoCo reads; convert it",
                        link.name,
                    )
                )
    return findings


# ----------------------------------------------------------------------------------------- MJCF


def _lint_mjcf(path: Path, root: ET.Element, min_mass, min_inertia) -> list[Finding]:
    world = [w for w in root.iter("worldbody")]
    kinds = [(tag, [n for w in world for n in _named(w, tag)]) for tag in ("body", "site", "geom")]
    kinds.append(
        ("joint", [n for w in world for t in ("joint", "freejoint") for n in _named(w, t)])
    )
    findings = _duplicates(kinds) + _angle_units(root) + _mjcf_meshes(root, path.parent)
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        msg = str(exc).strip()
        element = re.search(r"Element name '([^']*)'", msg)
        code = "tiny-mass" if "mjMINVAL" in msg else "compile-error"
        findings.append(
            Finding(
                "error",
                code,
                f"MuJoCo cannot compile {path.name}: {msg}",
                element.group(1) if element else "",
            )
        )
        return findings
    return findings + _mjcf_masses(model, min_mass, min_inertia) + _mjcf_frames_and_limits(model)


def _angle_units(root: ET.Element) -> list[Finding]:
    """Hinge ranges read with the wrong angle unit. MuJoCo's default unit is degrees."""
    angle = None
    for compiler in root.iter("compiler"):
        angle = compiler.get("angle", angle)
    values = [
        abs(float(v))
        for j in root.iter("joint")
        if j.get("type", "hinge") == "hinge" and j.get("range")
        for v in j.get("range").split()
    ]
    if not values:
        return []
    looks_rad = all(v <= 2 * math.pi + 1e-6 for v in values) and any(v != round(v) for v in values)
    looks_deg = any(v > 2 * math.pi + 1e-6 for v in values)
    if angle is None and looks_rad:
        return [
            _angle(
                "error",
                "hinge ranges look like radians but there is no <compiler "
                'angle="radian"/>: MuJoCo\'s default unit is degrees, so they are read '
                'as degrees; add <compiler angle="radian"/>',
            )
        ]
    if angle == "degree" and looks_rad:
        return [
            _angle(
                "warning",
                'compiler angle="degree" but the hinge ranges look like '
                'radians; use angle="radian" or convert the ranges to degrees',
            )
        ]
    if angle == "radian" and looks_deg:
        return [
            _angle(
                "warning",
                'compiler angle="radian" but a hinge range exceeds 2*pi, '
                "as degrees would; check the ranges' unit",
            )
        ]
    return []


def _angle(severity: str, message: str) -> Finding:
    return Finding(severity, "angle-units", message, "compiler")


def _mjcf_meshes(root: ET.Element, model_dir: Path) -> list[Finding]:
    meshdir = None
    for compiler in root.iter("compiler"):
        meshdir = compiler.get("meshdir", compiler.get("assetdir", meshdir))
    base = model_dir / meshdir if meshdir else model_dir
    findings = []
    for mesh in root.iter("mesh"):
        file = mesh.get("file")
        if file and not (base / file).is_file():  # an absolute file ignores base
            name = mesh.get("name") or Path(file).stem
            findings.append(
                Finding(
                    "error",
                    "unresolved-mesh",
                    f"mesh {name!r}: file {file!r} "
                    f"not found in {base}; fix the path or compiler meshdir",
                    name,
                )
            )
    return findings


def _mjcf_masses(model: mujoco.MjModel, min_mass, min_inertia) -> list[Finding]:
    """Mass and inertia of each jointed body together with the bodies welded to it."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    findings = []
    for b in range(1, model.nbody):
        if model.body_jntnum[b] == 0:
            continue
        parts = []
        for k in np.flatnonzero(model.body_weldid == b):
            R = data.ximat[k].reshape(3, 3)
            parts.append(
                (model.body_mass[k], data.xipos[k].copy(), R @ np.diag(model.body_inertia[k]) @ R.T)
            )
        mass, moment = _composite(parts)
        name = model.body(b).name
        if mass < min_mass:
            findings.append(
                Finding(
                    "warning",
                    "tiny-mass",
                    f"body {name!r} moves with mass "
                    f"{mass:.3g} kg < {min_mass:g} kg; give it a realistic "
                    "<inertial>",
                    name,
                )
            )
        if moment < min_inertia:
            findings.append(
                Finding(
                    "warning",
                    "tiny-inertia",
                    f"body {name!r} moves with "
                    f"principal moment {moment:.3g} kg m^2 < {min_inertia:g}; "
                    "give it a realistic <inertial>",
                    name,
                )
            )
    return findings


def _mjcf_frames_and_limits(model: mujoco.MjModel) -> list[Finding]:
    findings = []
    parents = set(model.body_parentid[1:].tolist())
    leaves = [b for b in range(1, model.nbody) if b not in parents]
    site_names = [model.site(s).name for s in range(model.nsite)]
    on_leaf = any(int(model.site_bodyid[s]) in leaves for s in range(model.nsite))
    if leaves and not on_leaf and not any(_EE_NAME.search(n) for n in site_names):
        names = [model.body(b).name for b in leaves]
        findings.append(
            Finding(
                "warning",
                "missing-ee-frame",
                f"no site on the leaf bodies "
                f"{names} and none named like an end effector: add "
                "<site name=...> at the tool frame for kinematics to target",
                names[0],
            )
        )
    movable = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    for j in range(model.njnt):
        if int(model.jnt_type[j]) in movable and not model.jnt_limited[j]:
            name = model.joint(j).name
            findings.append(
                Finding(
                    "warning",
                    "no-limits",
                    f"joint {name!r} has no range; add "
                    'range="lo hi" (and compiler autolimits or limited=true)',
                    name,
                )
            )
    return findings

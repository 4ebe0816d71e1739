"""URDF checks of the model linter (:func:`jaxcal.modelio.lint_model`): duplicate names, fused
frames, tiny masses and inertias of the rigid groups MuJoCo merges, meshes, joint limits."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from jaxcal.errors import ModelError
from jaxcal.modelio.findings import Finding, composite, duplicate_findings, named
from jaxcal.modelio.urdf_tree import (
    MESH_FORMATS,
    MJ_MINVAL,
    KinematicTree,
    inertia_in_frame,
    load_urdf,
    resolve_mesh,
)


def lint_urdf(path: Path, root: ET.Element, min_mass, min_inertia) -> list[Finding]:
    # yourdfpy's link and joint maps keep one of each name: count names in the raw XML.
    findings = duplicate_findings([("link", named(root, "link")), ("joint", named(root, "joint"))])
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
        mass, moment = composite(parts)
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

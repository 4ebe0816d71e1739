"""MJCF checks of the model linter (:func:`jaxcal.modelio.lint_model`): duplicate names, angle
units, meshes, compile errors, tiny masses and inertias, end-effector frames, joint limits."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from jaxcal.modelio.findings import Finding, composite, duplicate_findings, named

#: Site names that mark an end effector (matched case-insensitively anywhere in the name).
_EE_NAME = re.compile(r"end_?effector|tool|tcp|tip|finger|grip|hand|ee($|_)", re.IGNORECASE)


def lint_mjcf(path: Path, root: ET.Element, min_mass, min_inertia) -> list[Finding]:
    world = [w for w in root.iter("worldbody")]
    kinds = [(tag, [n for w in world for n in named(w, tag)]) for tag in ("body", "site", "geom")]
    kinds.append(("joint", [n for w in world for t in ("joint", "freejoint") for n in named(w, t)]))
    findings = duplicate_findings(kinds) + _angle_units(root) + _mjcf_meshes(root, path.parent)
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
        mass, moment = composite(parts)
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

"""URDF -> MJCF conversion that keeps the URDF's fixed frames (host side, numpy + MuJoCo).

Frames and units: every URDF link becomes an MJCF body (or site, below) of the same name whose
frame *is* the link frame (``pos``/``quat`` = the joint origin in the parent link frame [m],
quaternion w x y z); joint axes stay in the child link frame; angles are radians
(``<compiler angle="radian"/>``).

Frames kept as sites (``keep_frames=True``), since MuJoCo's own URDF import fuses static bodies
away (``fusestatic``) and with them frames like NICO's fingertip ``endeffector``:

- a *frame link* (no visual, no collision, no mass) that is a leaf hanging from a fixed joint is
  written as ``<site name=LINK>`` only, placed at the joint origin in the parent body;
- every other link that is a leaf reached through a fixed joint, or has no geometry and no mass,
  stays a body and gets ``<site name=LINK>`` at its body origin (its frame, never its centre of
  mass).

A root link named ``world`` is MuJoCo's worldbody; any other root is a body welded to the world.
Fixed joints weld the child body to its parent (no MJCF joint). Inertials are written in the body
frame as principal moments (``pos``, ``quat``, ``mass`` [kg], ``diaginertia`` [kg m^2]); on links
moved by a joint, masses and principal moments below the floors are raised to the floors and
reported. A joint's child link without mass gets a floor-sized inertial, since MuJoCo refuses
moving bodies without mass. Geoms never add mass (``inertiafromgeom="false"``). The URDF
``velocity`` limit has no MJCF joint equivalent and is dropped; ``effort`` becomes
``actuatorfrcrange``; mimic joints become joint equality constraints.
"""

from __future__ import annotations

import dataclasses
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from jaxcal.errors import ModelError, UnsupportedModelError
from jaxcal.modelio.urdf_tree import (
    DEFAULT_MIN_INERTIA,
    DEFAULT_MIN_MASS,
    MESH_FORMATS,
    KinematicTree,
    inertia_in_frame,
    is_frame_link,
    load_urdf,
    principal,
    resolve_mesh,
)

#: URDF joint type -> MJCF joint type (fixed: no joint; floating/planar: unsupported).
_MJCF_JOINT = {"revolute": "hinge", "continuous": "hinge", "prismatic": "slide"}


@dataclasses.dataclass
class ConversionReport:
    """What ``convert_urdf`` wrote and what it had to change.

    Attributes:
        mjcf_text: the MJCF document.
        out_path: the file it was written to, or None.
        sites: names of the URDF link frames kept as sites.
        bounded: (link, 'mass' | 'inertia', old, new) for every value raised to a floor; for
            'inertia', old is the smallest principal moment [kg m^2].
        unresolved_meshes: mesh filenames (as in the URDF) that were not found and were skipped.
        warnings: everything else worth knowing (unsupported mesh formats, missing limits, ...).
    """

    mjcf_text: str
    out_path: Path | None
    sites: list[str]
    bounded: list[tuple[str, str, float, float]]
    unresolved_meshes: list[str]
    warnings: list[str]


def _fmt(values) -> str:
    """Numbers as MJCF text (12 significant digits, no negative zeros)."""
    return " ".join(f"{float(v) + 0.0:.12g}" for v in np.atleast_1d(values))


def _pose(T: np.ndarray | None) -> dict[str, str]:
    """MJCF ``pos``/``quat`` attributes of a homogeneous transform (omitted where identity)."""
    if T is None:
        return {}
    attrs = {}
    if np.any(T[:3, 3] != 0):
        attrs["pos"] = _fmt(T[:3, 3])
    if not np.allclose(T[:3, :3], np.eye(3), atol=1e-15):
        attrs["quat"] = _fmt(Rotation.from_matrix(T[:3, :3]).as_quat(scalar_first=True))
    return attrs


class _Writer:
    """Builds the MJCF tree for one URDF; collects what the report lists."""

    def __init__(self, urdf, tree, base_dir, mesh_dir, out_dir, min_mass, min_inertia, keep_frames):
        self.urdf, self.tree, self.base_dir, self.mesh_dir = urdf, tree, base_dir, mesh_dir
        self.out_dir, self.min_mass, self.min_inertia = out_dir, min_mass, min_inertia
        self.keep_frames = keep_frames
        self.sites: list[str] = []
        self.bounded: list[tuple[str, str, float, float]] = []
        self.unresolved: list[str] = []
        self.warnings: list[str] = []
        self.meshes: dict[tuple, str] = {}
        self.balance = False

    def build(self, source_name: str) -> ET.Element:
        root = ET.Element("mujoco", model=self.urdf.robot.name)
        root.append(ET.Comment(f" Converted from {source_name} by jaxcal.modelio.convert_urdf "))
        compiler = ET.SubElement(
            root, "compiler", angle="radian", autolimits="true", inertiafromgeom="false"
        )
        self.asset = ET.SubElement(root, "asset")
        worldbody = ET.SubElement(root, "worldbody")
        equality = ET.Element("equality")
        for name in self.tree.roots:
            if name == "world":  # MuJoCo's worldbody is the URDF's world link
                self._geoms(worldbody, self.tree.links[name])
                for j in self.tree.child_joints[name]:
                    self._link(worldbody, j.child, j)
            else:
                self._link(worldbody, name, None)
        for j in self.urdf.robot.joints:
            if j.mimic is not None and j.type != "fixed":
                offset, gain = j.mimic.offset, j.mimic.multiplier
                poly = _fmt([offset or 0.0, 1.0 if gain is None else gain, 0, 0, 0])
                ET.SubElement(equality, "joint", joint1=j.name, joint2=j.mimic.joint, polycoef=poly)
                self.warnings.append(
                    f"mimic joint {j.name!r} follows {j.mimic.joint!r} "
                    "through an equality constraint"
                )
        if len(equality):
            root.append(equality)
        if not len(self.asset):
            root.remove(self.asset)
        if self.balance:
            compiler.set("balanceinertia", "true")
        return root

    def _link(self, parent_el: ET.Element, name: str, joint) -> None:
        """Write link ``name``, carried by ``joint`` (None for a root), and its subtree."""
        link, tree = self.tree.links[name], self.tree
        origin = None if joint is None else joint.origin
        if self.keep_frames and tree.is_fixed_leaf(name) and is_frame_link(link):
            ET.SubElement(parent_el, "site", name=name, **_pose(origin))
            self.sites.append(name)
            return
        body = ET.SubElement(parent_el, "body", name=name, **_pose(origin))
        jointed = joint is not None and joint.type != "fixed"
        if jointed:
            self._joint(body, joint)
        self._inertial(body, link, jointed, tree.is_moved(name))
        self._geoms(body, link)
        if self.keep_frames and (tree.is_fixed_leaf(name) or is_frame_link(link)):
            ET.SubElement(body, "site", name=name)
            self.sites.append(name)
        for child in tree.child_joints[name]:
            self._link(body, child.child, child)

    def _joint(self, body: ET.Element, joint) -> None:
        if joint.type not in _MJCF_JOINT:
            raise UnsupportedModelError(
                f"joint {joint.name!r} has type {joint.type!r}; convert_urdf supports "
                f"{sorted(_MJCF_JOINT) + ['fixed']}"
            )
        axis = np.asarray(joint.axis, dtype=float)
        norm = np.linalg.norm(axis)
        if norm < 1e-12:
            raise ModelError(f"joint {joint.name!r} has a zero axis")
        if abs(norm - 1) > 1e-6:
            self.warnings.append(f"joint {joint.name!r}: axis {_fmt(axis)} normalised")
        attrs = {"name": joint.name, "type": _MJCF_JOINT[joint.type], "axis": _fmt(axis / norm)}
        lim = joint.limit
        if joint.type != "continuous":
            if lim is None or lim.lower is None or lim.upper is None:
                self.warnings.append(
                    f"joint {joint.name!r} ({joint.type}) has no limits; written without a range"
                )
            elif lim.lower > lim.upper:
                raise ModelError(
                    f"joint {joint.name!r}: lower limit {lim.lower} > upper limit {lim.upper}"
                )
            else:
                attrs["range"] = _fmt([lim.lower, lim.upper])
        if lim is not None and lim.effort:
            attrs["actuatorfrcrange"] = _fmt([-abs(lim.effort), abs(lim.effort)])
        if joint.dynamics is not None:
            if joint.dynamics.damping:
                attrs["damping"] = _fmt(joint.dynamics.damping)
            if joint.dynamics.friction:
                attrs["frictionloss"] = _fmt(joint.dynamics.friction)
        ET.SubElement(body, "joint", **attrs)

    def _inertial(self, body: ET.Element, link, jointed: bool, moved: bool) -> None:
        """Write the link's inertial in its body frame, bounded on links moved by a joint."""
        inertial = link.inertial
        if inertial is None or not inertial.mass:
            if jointed:  # MuJoCo refuses a moving body without mass
                self.bounded += [
                    (link.name, "mass", 0.0, self.min_mass),
                    (link.name, "inertia", 0.0, self.min_inertia),
                ]
                ET.SubElement(
                    body,
                    "inertial",
                    pos="0 0 0",
                    mass=_fmt(self.min_mass),
                    diaginertia=_fmt([self.min_inertia] * 3),
                )
            return
        com, inertia = inertia_in_frame(inertial)
        moments, axes = principal(inertia)
        mass = float(inertial.mass)
        if moved and mass < self.min_mass:
            self.bounded.append((link.name, "mass", mass, self.min_mass))
            mass = self.min_mass
        if moved and moments[0] < self.min_inertia:
            self.bounded.append((link.name, "inertia", float(moments[0]), self.min_inertia))
            moments = np.maximum(moments, self.min_inertia)
        elif moments[0] < 0:
            self.warnings.append(
                f"link {link.name!r}: inertia not positive semi-definite "
                f"(principal moment {moments[0]:.3g}); clipped to 0"
            )
            moments = np.maximum(moments, 0.0)
        if moments[0] + moments[1] < moments[2] * (1 - 1e-9):
            self.balance = True
            self.warnings.append(
                f"link {link.name!r}: principal moments {_fmt(moments)} break "
                "A + B >= C; MuJoCo balances them (balanceinertia)"
            )
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = axes, com
        attrs = {"pos": "0 0 0", **_pose(T), "mass": _fmt(mass), "diaginertia": _fmt(moments)}
        ET.SubElement(body, "inertial", **attrs)

    def _geoms(self, body: ET.Element, link) -> None:
        """Visual geoms (group 2, no contacts) then collision geoms (group 3)."""
        for visual in link.visuals:
            rgba = self._rgba(visual.material)
            extra = {"contype": "0", "conaffinity": "0", "group": "2"}
            if rgba is not None:
                extra["rgba"] = _fmt(rgba)
            self._geom(body, link.name, visual.geometry, visual.origin, extra)
        for collision in link.collisions:
            self._geom(body, link.name, collision.geometry, collision.origin, {"group": "3"})

    def _geom(self, body, link_name, geometry, origin, extra) -> None:
        if geometry is None:
            self.warnings.append(f"link {link_name!r}: a geometry-less visual/collision skipped")
            return
        attrs = _pose(origin)
        if geometry.box is not None:
            attrs.update(type="box", size=_fmt(np.asarray(geometry.box.size) / 2))
        elif geometry.cylinder is not None:
            attrs.update(
                type="cylinder", size=_fmt([geometry.cylinder.radius, geometry.cylinder.length / 2])
            )
        elif geometry.sphere is not None:
            attrs.update(type="sphere", size=_fmt(geometry.sphere.radius))
        elif geometry.mesh is not None:
            mesh = self._mesh(link_name, geometry.mesh)
            if mesh is None:
                return
            attrs.update(type="mesh", mesh=mesh)
        ET.SubElement(body, "geom", **attrs, **extra)

    def _mesh(self, link_name: str, mesh) -> str | None:
        """Name of the mesh asset for a URDF mesh, added on first use; None if skipped."""
        path = resolve_mesh(mesh.filename, self.base_dir, self.mesh_dir)
        if path is None:
            if mesh.filename not in self.unresolved:
                self.unresolved.append(mesh.filename)
            return None
        if path.suffix.lower() not in MESH_FORMATS:
            self.warnings.append(
                f"link {link_name!r}: mesh {mesh.filename!r} skipped, MuJoCo "
                f"reads only {list(MESH_FORMATS)}"
            )
            return None
        scale = np.broadcast_to(1.0 if mesh.scale is None else mesh.scale, (3,))
        key = (path, tuple(scale))
        if key not in self.meshes:
            name, used = path.stem, set(self.meshes.values())
            k = 1
            while name in used:
                name, k = f"{path.stem}_{k}", k + 1
            file = str(path) if self.out_dir is None else os.path.relpath(path, self.out_dir)
            attrs = {"name": name, "file": file}
            if np.any(scale != 1):
                attrs["scale"] = _fmt(scale)
            ET.SubElement(self.asset, "mesh", **attrs)
            self.meshes[key] = name
        return self.meshes[key]

    def _rgba(self, material) -> np.ndarray | None:
        if material is None:
            return None
        if material.color is None and material.name is not None:
            material = self.urdf._material_map.get(material.name, material)
        return None if material.color is None else np.asarray(material.color.rgba)


def convert_urdf(
    urdf_path: str | Path,
    out_path: str | Path | None = None,
    *,
    mesh_dir: str | Path | None = None,
    min_mass: float = DEFAULT_MIN_MASS,
    min_inertia: float = DEFAULT_MIN_INERTIA,
    keep_frames: bool = True,
) -> ConversionReport:
    """Convert a URDF file to MJCF that MuJoCo compiles, keeping fixed frames as sites.

    Args:
        urdf_path: the URDF file.
        out_path: where to write the MJCF; mesh paths are then relative to its folder. Without
            it, mesh paths are absolute and ``report.mjcf_text`` compiles from a string.
        mesh_dir: an extra folder to look for meshes in (besides the URDF's folder).
        min_mass: floor for the mass of links moved by a joint [kg].
        min_inertia: floor for their principal moments of inertia [kg m^2].
        keep_frames: keep fixed leaf links and frame links as sites (see the module docstring).

    Returns:
        A ConversionReport. The MJCF has been compiled by MuJoCo once as a check.

    Raises:
        ModelError: unreadable URDF, duplicate names, bad tree, or MJCF MuJoCo refuses.
        UnsupportedModelError: a floating or planar joint.
    """
    urdf_path = Path(urdf_path)
    out = None if out_path is None else Path(out_path)
    urdf = load_urdf(urdf_path)
    writer = _Writer(
        urdf,
        KinematicTree.from_urdf(urdf),
        urdf_path.resolve().parent,
        None if mesh_dir is None else Path(mesh_dir).resolve(),
        None if out is None else out.resolve().parent,
        min_mass,
        min_inertia,
        keep_frames,
    )
    root = writer.build(urdf_path.name)
    ET.indent(root, space="  ")
    text = ET.tostring(root, encoding="unicode") + "\n"
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    try:
        if out is None:
            mujoco.MjModel.from_xml_string(text)
        else:
            mujoco.MjModel.from_xml_path(str(out))
    except ValueError as exc:
        raise ModelError(
            f"MuJoCo cannot compile the MJCF converted from {urdf_path}: {exc}"
        ) from exc
    if writer.unresolved:
        writer.warnings.append(f"meshes not found, skipped: {writer.unresolved}")
    return ConversionReport(
        text, out, writer.sites, writer.bounded, writer.unresolved, writer.warnings
    )

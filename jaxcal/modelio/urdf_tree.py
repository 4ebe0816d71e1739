"""The URDF as a kinematic tree, and the facts both the converter and the linter need
(mesh resolution, inertia floors, duplicate names). Host side: yourdfpy + numpy."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import numpy as np
import yourdfpy

from jaxcal.errors import ModelError

#: MuJoCo's own lower bound on the mass and inertia of moving bodies (mjMINVAL).
MJ_MINVAL = 1e-15
#: Default floors for moving links: mass [kg] and principal moment of inertia [kg m^2].
DEFAULT_MIN_MASS = 1e-6
DEFAULT_MIN_INERTIA = 1e-10
#: Mesh file formats MuJoCo reads.
MESH_FORMATS = (".stl", ".obj", ".msh")


def load_urdf(path: str | Path) -> yourdfpy.URDF:
    """Parse a URDF without loading meshes or building a scene graph; ModelError if unreadable."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"URDF file not found: {path}")
    try:  # strict first: yourdfpy's parser (lxml) recovers from broken XML without a word
        ET.parse(path)
    except ET.ParseError as exc:
        raise ModelError(f"cannot parse URDF {path}: not well-formed XML ({exc})") from None
    try:
        return yourdfpy.URDF.load(
            str(path), load_meshes=False, build_scene_graph=False, build_collision_scene_graph=False
        )
    except Exception as exc:  # lxml, yourdfpy and ValueError all signal a malformed file
        raise ModelError(f"cannot parse URDF {path}: {exc}") from exc


def duplicates(names: list[str]) -> list[str]:
    """The names that occur more than once, sorted."""
    return sorted(n for n, k in Counter(names).items() if k > 1)


def resolve_mesh(filename: str, base_dir: Path, mesh_dir: Path | None = None) -> Path | None:
    """Find a URDF mesh file; None if it does not exist.

    ``package://PKG/SUB`` is looked up as SUB and PKG/SUB under ``mesh_dir``, the URDF's folder and
    its parents (a package folder named PKG among them gives PKG/SUB directly); relative names
    under the URDF's folder and ``mesh_dir`` (also by bare file name under ``mesh_dir``).
    """
    name = filename.removeprefix("file://")
    roots = [r for r in (mesh_dir, base_dir) if r is not None]
    if name.startswith("package://"):
        rest = name.removeprefix("package://")
        pkg, _, sub = rest.partition("/")
        ancestors = [base_dir, *list(base_dir.parents)[:4]]
        candidates = [a / sub for a in ancestors if a.name == pkg]
        candidates += [r / p for r in roots + ancestors for p in (sub, rest)]
    elif Path(name).is_absolute():
        candidates = [Path(name)]
    else:
        candidates = [r / name for r in roots]
    if mesh_dir is not None:
        candidates.append(mesh_dir / Path(name).name)
    return next((c.resolve() for c in candidates if c.is_file()), None)


def is_frame_link(link: yourdfpy.Link) -> bool:
    """A link with no visual, no collision and no mass: a pure coordinate frame."""
    mass = link.inertial.mass if link.inertial is not None else None
    return not link.visuals and not link.collisions and not mass


def inertia_in_frame(inertial: yourdfpy.Inertial) -> tuple[np.ndarray, np.ndarray]:
    """(centre of mass [m], inertia tensor about it [kg m^2]) in the link frame."""
    T = np.eye(4) if inertial.origin is None else inertial.origin
    inertia = np.zeros((3, 3)) if inertial.inertia is None else inertial.inertia
    return T[:3, 3].copy(), T[:3, :3] @ inertia @ T[:3, :3].T


def principal(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (ascending) [kg m^2] and a proper rotation whose columns are the axes."""
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    return moments, axes


@dataclasses.dataclass(frozen=True)
class KinematicTree:
    """The link tree of a URDF, checked: known links, one parent per link, no cycles.

    Attributes:
        links: link name -> link.
        parent_joint: child link name -> the joint that carries it.
        child_joints: link name -> joints whose parent it is, in file order.
        roots: links without a parent joint, in file order.
    """

    links: dict[str, yourdfpy.Link]
    parent_joint: dict[str, yourdfpy.Joint]
    child_joints: dict[str, list[yourdfpy.Joint]]
    roots: list[str]

    @classmethod
    def from_urdf(cls, urdf: yourdfpy.URDF) -> KinematicTree:
        robot = urdf.robot
        for kind, names in (
            ("link", [lk.name for lk in robot.links]),
            ("joint", [j.name for j in robot.joints]),
        ):
            if dup := duplicates(names):
                raise ModelError(f"URDF {robot.name!r} has duplicate {kind} names: {dup}")
        links = {lk.name: lk for lk in robot.links}
        parent_joint: dict[str, yourdfpy.Joint] = {}
        child_joints: dict[str, list[yourdfpy.Joint]] = {n: [] for n in links}
        for j in robot.joints:
            for end in (j.parent, j.child):
                if end not in links:
                    raise ModelError(
                        f"joint {j.name!r} refers to unknown link {end!r}; links: {sorted(links)}"
                    )
            if j.child in parent_joint:
                raise ModelError(
                    f"link {j.child!r} is the child of two joints: "
                    f"{parent_joint[j.child].name!r} and {j.name!r}"
                )
            parent_joint[j.child] = j
            child_joints[j.parent].append(j)
        roots = [n for n in links if n not in parent_joint]
        tree = cls(links, parent_joint, child_joints, roots)
        reached = {n for r in roots for n in tree.subtree(r)}
        if reached != set(links):
            raise ModelError(
                f"URDF links in a cycle, unreachable from a root: {sorted(set(links) - reached)}"
            )
        return tree

    def subtree(self, name: str) -> list[str]:
        """``name`` and all links below it, depth first."""
        out, stack = [], [name]
        while stack:
            out.append(n := stack.pop())
            stack.extend(j.child for j in reversed(self.child_joints[n]))
        return out

    def is_moved(self, name: str) -> bool:
        """Whether a non-fixed joint lies between the link and its root."""
        while (j := self.parent_joint.get(name)) is not None:
            if j.type != "fixed":
                return True
            name = j.parent
        return False

    def is_fixed_leaf(self, name: str) -> bool:
        """A link without children that hangs from a fixed joint."""
        j = self.parent_joint.get(name)
        return j is not None and j.type == "fixed" and not self.child_joints[name]

"""Small URDFs (and a mesh) for the modelio tests, plus the ../shared NICO URDF locator."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from conftest import require_shared

from jaxcal.paths import SharedDataMissing, shared_dir

SHARED = shared_dir()  # ../shared beside the repository, or $JAXCAL_SHARED
NICO_URDF_DIR = SHARED / "nico" / "urdf"
NICO_URDFS = ("nico_upper_rh6d_r.urdf", "nico_upper_rh6d.urdf")


def _urdf(name: str) -> Path:
    path = NICO_URDF_DIR / name
    if not path.is_file():
        raise SharedDataMissing(f"shared NICO URDF not found: {path}")
    return path


def shared_urdf(name: str) -> Path:
    """A NICO URDF from ../shared; missing: fail under CI=true, else skip (conftest's one
    policy for the shared data)."""
    return require_shared(_urdf, name)


def inertial(mass: float = 0.1, diag: float = 1e-4, xyz: str = "0.01 0 0.02") -> str:
    return (
        f'<inertial><origin xyz="{xyz}" rpy="0.1 0 0"/><mass value="{mass}"/>'
        f'<inertia ixx="{diag}" iyy="{diag}" izz="{diag}" ixy="0" ixz="0" iyz="0"/></inertial>'
    )


def link(name: str, body: str | None = None) -> str:
    """A link; ``body`` is its inner XML (default: a 0.1 kg inertial and a box visual)."""
    if body is None:
        body = inertial() + '<visual><geometry><box size="0.02 0.02 0.1"/></geometry></visual>'
    return f'<link name="{name}">{body}</link>'


def joint(
    name: str,
    kind: str,
    parent: str,
    child: str,
    *,
    xyz: str = "0 0 0.1",
    rpy: str = "0 0 0",
    axis: str = "0 1 0",
    limit: str | None = "-1.5 1.5",
) -> str:
    lim = ""
    if limit is not None:
        lo, hi = limit.split()
        lim = f'<limit lower="{lo}" upper="{hi}" effort="5" velocity="1"/>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{lim}</joint>'
    )


def robot(name: str, *parts: str) -> str:
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n' + "\n".join(parts) + "\n</robot>\n"


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


def two_link_tool() -> str:
    """base -> j1 (revolute) -> link1 -> j2 (revolute) -> link2 -> tool_joint (fixed) -> tool0,
    where tool0 is a pure frame (no inertial, no geometry)."""
    return robot(
        "two_link",
        link("base"),
        link("link1"),
        link("link2"),
        link("tool0", ""),
        joint("j1", "revolute", "base", "link1", axis="0 0 1"),
        joint("j2", "revolute", "link1", "link2", xyz="0 0 0.2"),
        joint(
            "tool_joint", "fixed", "link2", "tool0", xyz="0.01 -0.02 0.15", rpy="0 -1 0", limit=None
        ),
    )


def prismatic_arm() -> str:
    return robot(
        "prismatic",
        link("base"),
        link("slider"),
        joint("slide", "prismatic", "base", "slider", axis="1 0 0", limit="-0.05 0.2"),
    )


def continuous_arm() -> str:
    return robot(
        "continuous",
        link("base"),
        link("wheel"),
        joint("spin", "continuous", "base", "wheel", axis="0 0 1", limit=None),
    )


def missing_mesh_arm() -> str:
    visual = (
        '<visual><geometry><mesh filename="meshes/not_there.stl"/></geometry></visual>'
        '<collision><geometry><sphere radius="0.03"/></geometry></collision>'
    )
    return robot(
        "missing_mesh",
        link("base"),
        link("arm", inertial() + visual),
        joint("j", "revolute", "base", "arm"),
    )


def mesh_arm(filename: str) -> str:
    """One moving link whose visual and collision are the mesh ``filename`` (scaled by 2)."""
    mesh = f'<geometry><mesh filename="{filename}" scale="2 2 2"/></geometry>'
    geoms = f"<visual>{mesh}</visual><collision>{mesh}</collision>"
    return robot(
        "mesh_arm",
        link("base"),
        link("arm", inertial() + geoms),
        joint("j", "revolute", "base", "arm"),
    )


def mimic_gripper() -> str:
    """Finger 'right' mimics finger 'left' (multiplier -1, offset 0.01); 'left' has no limits."""
    mimic = '<mimic joint="left" multiplier="-1" offset="0.01"/>'
    return robot(
        "gripper",
        link("palm"),
        link("lf"),
        link("rf"),
        joint("left", "revolute", "palm", "lf", limit=None),
        joint("right", "revolute", "palm", "rf").replace("</joint>", mimic + "</joint>"),
    )


def tiny_mass_arm() -> str:
    """A moving link of 1e-9 kg with zero inertia (MuJoCo refuses it) and a massless moving
    link without an inertial."""
    return robot(
        "tiny",
        link("base"),
        link("finger", inertial(mass=1e-9, diag=0.0)),
        link("ghost", '<visual><geometry><sphere radius="0.01"/></geometry></visual>'),
        joint("jf", "revolute", "base", "finger"),
        joint("jg", "revolute", "finger", "ghost"),
    )


def rpy_chain(seed: int = 3, n: int = 6) -> str:
    """A chain with a non-trivial rpy and xyz on every joint; joint types cycle through revolute,
    continuous, prismatic and fixed, axes are oblique; it ends in a fixed frame link ``tip``."""
    rng = np.random.default_rng(seed)
    kinds = ("revolute", "continuous", "prismatic", "fixed")
    parts = [link("l0")]
    for i in range(1, n + 1):
        kind = kinds[(i - 1) % len(kinds)]
        axis = rng.normal(size=3)
        xyz, rpy = rng.normal(0, 0.1, 3), rng.uniform(-np.pi, np.pi, 3)
        parts += [
            link(f"l{i}"),
            joint(
                f"j{i}",
                kind,
                f"l{i - 1}",
                f"l{i}",
                xyz=_vec(xyz),
                rpy=_vec(rpy),
                axis=_vec(axis / np.linalg.norm(axis)),
                limit=None if kind in ("continuous", "fixed") else "-0.8 1.2",
            ),
        ]
    parts += [
        link("tip", ""),
        joint(
            "tip_joint",
            "fixed",
            f"l{n}",
            "tip",
            xyz="0.02 0.03 0.05",
            rpy="0.3 -0.4 2.0",
            limit=None,
        ),
    ]
    return robot("rpy_chain", *parts)


def _vec(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def duplicate_names() -> str:
    """Link 'arm' and joint 'j' twice."""
    return robot(
        "dups",
        link("base"),
        link("arm"),
        link("arm"),
        link("hand"),
        joint("j", "revolute", "base", "arm"),
        joint("j", "revolute", "arm", "hand"),
    )


def floating_base() -> str:
    return robot(
        "floating",
        link("world", ""),
        link("base"),
        joint("free", "floating", "world", "base", limit=None),
    )


def write_tetra_stl(path: Path, size: float = 0.02) -> Path:
    """A binary STL tetrahedron (MuJoCo reads binary STL), edges ``size`` [m], outward normals."""
    v = np.array([[0, 0, 0], [size, 0, 0], [0, size, 0], [0, 0, size]], dtype=np.float32)
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    data = bytearray(b"\0" * 80 + struct.pack("<I", len(faces)))
    for f in faces:
        a, b, c = v[list(f)]
        normal = np.cross(b - a, c - a)
        data += struct.pack("<12fH", *(normal / np.linalg.norm(normal)), *a, *b, *c, 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(data))
    return path

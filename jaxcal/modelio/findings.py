"""What the model linter reports (:class:`Finding`), and what its URDF and MJCF checks share:
the name checks and the mass properties of a rigid group."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from collections.abc import Iterable

import numpy as np

from jaxcal.modelio.urdf_tree import duplicates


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


def duplicate_findings(kinds: Iterable[tuple[str, list[str]]]) -> list[Finding]:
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


def named(root: ET.Element, tag: str) -> list[str]:
    return [e.get("name") for e in root.iter(tag) if e.get("name")]


def composite(parts: list[tuple[float, np.ndarray, np.ndarray]]) -> tuple[float, float]:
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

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

import xml.etree.ElementTree as ET
from pathlib import Path

from jaxcal.errors import InvalidValueError, ModelError
from jaxcal.modelio.findings import Finding as Finding
from jaxcal.modelio.lint_mjcf import lint_mjcf
from jaxcal.modelio.lint_urdf import lint_urdf
from jaxcal.modelio.urdf_tree import DEFAULT_MIN_INERTIA, DEFAULT_MIN_MASS

SUFFIXES = (".urdf", ".xml")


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
        return lint_urdf(path, root, min_mass, min_inertia)
    return lint_mjcf(path, root, min_mass, min_inertia)

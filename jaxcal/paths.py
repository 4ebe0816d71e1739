"""Where jaxcal finds things outside the package: the repository folders and ../shared."""

from __future__ import annotations

import os
from pathlib import Path

from jaxcal.errors import JaxcalError

REPO_ROOT = Path(__file__).resolve().parents[1]
#: The MJCF models and robot descriptions that come with jaxcal.
MJCF_DIR = REPO_ROOT / "mjcf"


class SharedDataMissing(JaxcalError, FileNotFoundError):
    """The public reference data (../shared) is not where jaxcal looks for it."""


def shared_dir() -> Path:
    """The public reference data: ``$JAXCAL_SHARED`` if set, else ``../shared`` beside the repo."""
    return Path(os.environ.get("JAXCAL_SHARED", REPO_ROOT.parent / "shared")).resolve()


def shared_path(*parts: str) -> Path:
    """A path under :func:`shared_dir`; raises SharedDataMissing naming where it looked."""
    path = shared_dir().joinpath(*parts)
    if not path.exists():
        raise SharedDataMissing(
            f"{path} does not exist. jaxcal reads the public NICO files and the "
            "nico-2d-calibration dataset from ../shared beside the repository (or $JAXCAL_SHARED)."
        )
    return path


def nico_urdf(variant: str = "nico_upper_rh6d_r") -> Path:
    """The public NICO URDF (not part of the repository)."""
    return shared_path("nico", "urdf", f"{variant}.urdf")


def nico_dataset() -> Path:
    """Root of the real NICO measurements (nico-2d-calibration)."""
    return shared_path("datasets", "nico-2d-calibration")

"""Where jaxcal finds what it reads at run time: the files it ships (robot models and
descriptions, twin profiles, predictors) and the public reference data (../shared)."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from jaxcal.errors import InvalidValueError, JaxcalError

#: the folder that holds the ``jaxcal`` package: a checkout's root, or site-packages
REPO_ROOT = Path(__file__).resolve().parents[1]


def shipped_dir(name: str) -> Path:
    """A folder that comes with jaxcal: ``mjcf`` (the robots' models and descriptions and the
    twins' profiles) or ``models`` (the shipped predictors). In an installed wheel it is package
    data (``jaxcal/_shipped/NAME``, found with ``importlib.resources``); in a checkout, and an
    editable install of one, the repository's top-level folder of that name."""
    packaged = resources.files("jaxcal").joinpath("_shipped", name)
    if packaged.is_dir():
        return Path(str(packaged))
    return REPO_ROOT / name


#: The MJCF models and robot descriptions that come with jaxcal.
MJCF_DIR = shipped_dir("mjcf")
#: The predictors that come with jaxcal (``NAME.eqx``).
MODELS_DIR = shipped_dir("models")


def shipped_model(name: str) -> Path:
    """The path of a predictor that comes with jaxcal, by name (``"nico_twin_m3"``, with or
    without ``.eqx``), for :func:`jaxcal.load_predictor`; an unknown name lists the choices."""
    stem = name.removesuffix(".eqx")
    path = MODELS_DIR / f"{stem}.eqx"
    if not path.is_file():
        names = sorted(p.stem for p in MODELS_DIR.glob("*.eqx"))
        raise InvalidValueError(f"no shipped model {name!r}; valid choices: {', '.join(names)}")
    return path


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

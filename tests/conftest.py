"""Shared test setup: jaxcal before jax (XLA flag), float64, and the ../shared data locator."""

import os

import jax
import pytest

import jaxcal  # noqa: F401  (applies the jaxlib<0.11 CPU workaround before jax starts)

jax.config.update("jax_enable_x64", True)

#: Tolerances shared by the test layers.
FK_PARITY_M = 1e-5  # our MJCF vs the URDF (0.01 mm)
IMPL_PARITY_M = 1e-9  # chain vs MJX, float64
IK_SUCCESS_M = 1e-4  # 0.1 mm


def require_shared(path_fn, *args):
    """Return a path under ../shared; a missing one fails under CI=true, else skips."""
    from jaxcal.paths import SharedDataMissing

    try:
        return path_fn(*args)
    except SharedDataMissing as exc:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI needs the shared data: {exc}")
        pytest.skip(str(exc))


@pytest.fixture(scope="session")
def nico():
    return jaxcal.load_nico()


@pytest.fixture(scope="session")
def nico_urdf_path():
    from jaxcal.paths import nico_urdf

    return require_shared(nico_urdf)


@pytest.fixture(scope="session")
def nico_dataset_path():
    from jaxcal.paths import nico_dataset

    return require_shared(nico_dataset)

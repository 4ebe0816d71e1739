"""Shared test setup: jaxcal before jax (XLA flag), float64, and the ../shared data locator."""

import os

import jax
import pytest

import jaxcal  # noqa: F401  (applies the jaxlib<0.11 CPU workaround before jax starts)

jax.config.update("jax_enable_x64", True)

# The two worker processes of one test run share an XLA compilation cache (a fresh one per
# run; runs older than a day are removed), so that a program both compile (the NICO IK, the
# twin, a fit) is compiled once.
_RUN = os.environ.get("PYTEST_XDIST_TESTRUNUID")
if _RUN:
    import shutil
    import tempfile
    import time
    from pathlib import Path

    _CACHES = Path(tempfile.gettempdir()) / "jaxcal-test-xla"
    for _old in _CACHES.glob("*"):
        if time.time() - _old.stat().st_mtime > 86400:
            shutil.rmtree(_old, ignore_errors=True)
    jax.config.update("jax_compilation_cache_dir", str(_CACHES / _RUN))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)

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

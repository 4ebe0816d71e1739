"""Shared test setup: jaxcal before jax (XLA flag), float64, one XLA compilation cache for the
session, and the ../shared data locator."""

import os
import shutil
import tempfile

import jax
import pytest

import jaxcal  # noqa: F401  (applies the jaxlib<0.11 CPU workaround before jax starts)

jax.config.update("jax_enable_x64", True)


def _session_compilation_cache() -> str | None:
    """One on-disk XLA compilation cache for the whole test session, shared by the xdist workers
    and by every process a test starts (CLI runs, benchmarks, the paper's workers): each of them
    would otherwise compile the same programs again (the calibration procedure's IK alone costs
    about a minute of CPU per process, most of a subprocess test). A cached executable is the one
    XLA compiled for the same program, so no result changes. The first process (the xdist
    controller, or a lone pytest) makes a fresh folder and returns it (removed at its exit);
    workers and subprocesses inherit it through the environment. A cache the user configured
    (``JAX_COMPILATION_CACHE_DIR``) is used as it is and kept."""
    owned = None
    if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        owned = tempfile.mkdtemp(prefix="jaxcal-test-xla-")
        os.environ["JAX_COMPILATION_CACHE_DIR"] = owned
        # programs that compile in under half a second cost more to key and store than to compile
        os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    minimum = os.environ.get("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")
    if minimum:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", float(minimum))
    return owned


_OWNED_CACHE = _session_compilation_cache()


def pytest_configure(config):
    # Two processes that compile one program at the same moment may meet a cache file that is
    # still being written (jax writes entries in place); jax then warns and compiles it itself,
    # which is all that is lost.
    config.addinivalue_line(
        "filterwarnings", "ignore:Error reading persistent compilation cache entry:UserWarning"
    )


def pytest_unconfigure(config):
    if _OWNED_CACHE:
        shutil.rmtree(_OWNED_CACHE, ignore_errors=True)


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


@pytest.fixture
def saved(monkeypatch):
    """The figures each function saves, in order (their axes stay readable after closing)."""
    from matplotlib.figure import Figure

    figures = []
    real = Figure.savefig

    def spy(self, *args, **kwargs):
        figures.append(self)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    return figures

"""The jaxlib<0.11 CPU workaround is applied once, at import, and only where it is needed."""

import os
import subprocess
import sys

import pytest

from jaxcal import _xla


def run(code: str, env_extra: dict | None = None) -> str:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(env_extra or {})
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_flag_set_on_import_for_old_jaxlib():
    out = run("import jaxcal, os; print(os.environ.get('XLA_FLAGS', ''))")
    if _xla.needs_flag():
        assert out == _xla.FLAG
    else:
        assert "fusion_emitters" not in out


def test_existing_flags_are_kept():
    out = run(
        "import jaxcal, os; print(os.environ['XLA_FLAGS'])",
        {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"},
    )
    assert out.startswith("--xla_cpu_multi_thread_eigen=false")
    assert (_xla.FLAG in out) == _xla.needs_flag()


@pytest.mark.skipif(not _xla.needs_flag(), reason="only jaxlib < 0.11 has the slowdown")
def test_warns_when_jax_backend_started_first():
    code = (
        "import warnings, jax, jax.numpy as jnp; jnp.zeros(1).block_until_ready();"
        "warnings.simplefilter('always');"
        "import jaxcal"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600
    )
    assert "cannot take effect" in proc.stderr


def test_version_gate(monkeypatch):
    monkeypatch.setattr(_xla, "_jaxlib_version", lambda: (0, 10, 2))
    assert _xla.needs_flag()
    monkeypatch.setattr(_xla, "_jaxlib_version", lambda: (0, 11, 0))
    assert not _xla.needs_flag()
    monkeypatch.setattr(_xla, "_jaxlib_version", lambda: None)
    assert not _xla.needs_flag()

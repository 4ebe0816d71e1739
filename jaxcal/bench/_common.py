"""What every benchmark shares: machine description, versions, timing, JSON output."""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from datetime import UTC, datetime
from importlib import metadata

from jaxcal.cli.options import add_robot
from jaxcal.data.nico2d import ROBOT
from jaxcal.errors import InvalidValueError
from jaxcal.robot.description import load_robot


def _cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict:
    import jax

    devices = jax.devices()
    return {
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "jax_backend": jax.default_backend(),
        "jax_devices": [getattr(d, "device_kind", str(d)) for d in devices],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "x64": bool(jax.config.jax_enable_x64),
    }


def versions(*names: str) -> dict:
    out = {}
    for name in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "equinox", "optax", *names):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def timeit(fn: Callable[[], object], *, repeats: int = 7, min_time: float = 0.05) -> float:
    """Median seconds of one call of ``fn`` (which must block until its result is ready), after
    one warm-up call; each repeat loops until it has run ``min_time`` seconds."""
    fn()
    samples = []
    for _ in range(repeats):
        n, start = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        samples.append(elapsed / n)
    return statistics.median(samples)


def emit(name: str, figures: dict, extra_versions: tuple[str, ...] = ()) -> None:
    """Print the benchmark's JSON line (the last line of stdout)."""
    record = {
        "benchmark": name,
        "utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": machine(),
        "versions": versions(*extra_versions),
        **figures,
    }
    print(json.dumps(record, default=float))


#: ``--robot``'s help on the benchmarks that measure the real NICO recordings
REAL_DATA_ROBOT = (
    "the arm (default nico-right): this benchmark measures the real NICO right-arm recordings "
    "of ../shared, so only nico-right is accepted"
)


def add_real_data_robot(ap: argparse.ArgumentParser) -> None:
    """``--robot`` on a benchmark of the real NICO recordings (every command takes it)."""
    add_robot(ap, REAL_DATA_ROBOT)


def check_real_data_robot(ap: argparse.ArgumentParser, requested: str | None) -> None:
    """Refuse (``ap.error``: a message and exit status 2) a ``--robot`` other than the arm the
    real recordings are of, naming both."""
    if requested is None:
        return
    try:
        want = load_robot(requested)
    except InvalidValueError as exc:
        ap.error(str(exc))
    if want.name != ROBOT or want.path != load_robot(ROBOT).path:
        ap.error(
            f"{ap.prog} measures the real recordings of NICO's right arm ({ROBOT}), not "
            f"{want.name!r}: leave --robot out, or measure {want.name} on its twin with the "
            f"benchmarks that take another arm ({', '.join(TWIN_BENCHMARKS)})"
        )


#: the benchmarks that run any arm's twin (``--robot``)
TWIN_BENCHMARKS = ("calibration", "kinematics", "fleet", "load", "paper", "faults", "startup")

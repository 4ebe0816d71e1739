"""What every benchmark shares: machine description, versions, timing, JSON output."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from datetime import UTC, datetime
from importlib import metadata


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

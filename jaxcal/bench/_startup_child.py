"""One run of the main job, timed from the inside: run as a script by
:mod:`jaxcal.bench.startup` (``python _startup_child.py RESULT.json -- M3-ARGS``), with
``PYTHONPATH`` naming the checkout to measure, so that the same probe times the code at hand and
a baseline checkout. It records when each stage of the run ended (from the progress callbacks),
the figures and the recording's close, every XLA compilation and persistent-cache hit, and the
peak resident memory; then it writes them to RESULT.json.

This file imports only what every version of jaxcal has had since the progress bars: it is a
probe, not part of the package's API.
"""

from __future__ import annotations

import time

T_START = time.perf_counter()

import json  # noqa: E402
import resource  # noqa: E402
import runpy  # noqa: E402
import sys  # noqa: E402

import jax  # noqa: E402
from jax import monitoring  # noqa: E402

import jaxcal  # noqa: E402  (the XLA workaround before jax starts)

COMPILES = {"n": 0, "s": 0.0, "trace_s": 0.0, "lower_s": 0.0, "cache_hits": 0}


def _on_duration(event: str, duration: float, **_kw) -> None:
    # one XLA program compiled, or loaded from the persistent cache (then also a cache hit)
    if event == "/jax/core/compile/backend_compile_duration":
        COMPILES["n"] += 1
        COMPILES["s"] += duration
    elif event == "/jax/core/compile/jaxpr_trace_duration":
        COMPILES["trace_s"] += duration
    elif event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
        COMPILES["lower_s"] += duration


def _on_event(event: str, **_kw) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        COMPILES["cache_hits"] += 1


monitoring.register_event_duration_secs_listener(_on_duration)  # before the stack is imported
monitoring.register_event_listener(_on_event)

import jaxcal.experiments.common as common  # noqa: E402
from jaxcal.cli import progress  # noqa: E402

T_IMPORTED = time.perf_counter()


def _probe(result_path: str, argv: list[str]) -> None:
    compiles = COMPILES

    t_imported = T_IMPORTED
    marks: dict[str, float] = {}  # progress step -> time of its last update
    order: list[str] = []
    bars_call = progress.Bars.__call__

    def record(self, step, done, total):
        if step not in marks:
            order.append(step)
        marks[step] = time.perf_counter()
        return bars_call(self, step, done, total)

    progress.Bars.__call__ = record
    spans: dict[str, float] = {"figures": 0.0, "recording_close": 0.0}

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spans[name] += time.perf_counter() - t

        return wrapper

    for attr in dir(common):
        if attr.startswith("fig_"):
            setattr(common, attr, timed("figures", getattr(common, attr)))
    common.Recording.close = timed("recording_close", common.Recording.close)
    run_start = {}
    run_twin = common.run_twin

    def run_twin_timed(*args, **kwargs):
        run_start["t"] = time.perf_counter()
        return run_twin(*args, **kwargs)

    common.run_twin = run_twin_timed
    sys.argv = ["python -m jaxcal.experiments.m3", *argv]
    code = 0
    try:
        runpy.run_module("jaxcal.experiments.m3", run_name="__main__")
    except SystemExit as exc:
        code = exc.code or 0
    t_end = time.perf_counter()
    stages, last = {}, run_start.get("t", t_imported)
    for step in order:  # the steps run one after another: each ends where the next begins
        stages[step] = marks[step] - last
        last = marks[step]
    record_out = {
        "exit_code": code,
        "jaxcal_file": jaxcal.__file__,
        "wall_s": t_end - T_START,
        "imports_s": t_imported - T_START,
        "setup_s": run_start.get("t", t_imported) - t_imported,
        "stages_s": stages,
        "after_stages_s": t_end - last,
        "figures_s": spans["figures"],
        "recording_close_s": spans["recording_close"],
        "programs": compiles["n"],  # compiled or loaded from the cache
        "compilations": compiles["n"] - compiles["cache_hits"],
        "compile_s": compiles["s"],  # compiling and loading
        "trace_s": compiles["trace_s"],
        "lower_s": compiles["lower_s"],
        "cache_hits": compiles["cache_hits"],
        "compilation_cache_dir": jax.config.jax_compilation_cache_dir,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    with open(result_path, "w") as f:
        json.dump(record_out, f, indent=2)


if __name__ == "__main__":
    path, sep, *rest = sys.argv[1:]
    if sep != "--":
        raise SystemExit("usage: _startup_child.py RESULT.json -- M3-ARGS")
    _probe(path, rest)

"""Worker processes for an experiment's independent runs: float64 as the procedure needs, and
one XLA compilation cache shared with the parent (:mod:`jaxcal._cache`: the parent's folder and
settings, or a folder for the run), so that the workers compile each program once between them.
``workers`` <= 1 runs every task in this process."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor

import jax

from jaxcal._cache import apply_settings, current_settings, settings_for


def worker_setup(cache: dict | None) -> None:
    """A worker process (or the sequential run): float64, and the cache ``settings`` given."""
    jax.config.update("jax_enable_x64", True)
    if cache:
        apply_settings(cache)


class Inline:
    """``concurrent.futures``' executor interface, run in this process (``workers=1``): no
    compilation cache on disk (the process keeps its compiled programs; a cache directory set
    here would outlive the run's temporary folder)."""

    def submit(self, fn, *args):
        f = Future()
        f.set_result(fn(*args))
        return f

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def worker_pool(workers: int, cache_dir: str):
    """``workers`` processes sharing the compilation cache this process uses, or else one in
    ``cache_dir`` (a folder for this run), with jaxcal's settings (the paper experiment's twin
    runs and replays, the fleet benchmark's physics fleet)."""
    if workers <= 1:
        return Inline()
    cache = current_settings() if jax.config.jax_compilation_cache_dir else settings_for(cache_dir)
    return ProcessPoolExecutor(
        workers,
        mp_context=multiprocessing.get_context("spawn"),  # no fork of a process running XLA
        initializer=worker_setup,
        initargs=(cache,),
    )

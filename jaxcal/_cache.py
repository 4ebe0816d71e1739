"""The persistent XLA compilation cache of jaxcal's command line and experiments.

A run of the main job compiles a few dozen XLA programs (IK, training, the predictors); on a
2-core machine that is a large part of its time. The ``jaxcal`` command and the
``python -m jaxcal.experiments.*`` entry points keep the compiled programs on disk so that the
next run loads them instead of compiling again:

- where: ``$XDG_CACHE_HOME/jaxcal/xla`` (``~/.cache/jaxcal/xla`` when ``XDG_CACHE_HOME`` is
  unset), or the folder ``JAXCAL_COMPILATION_CACHE`` names;
- off: ``JAXCAL_COMPILATION_CACHE=off`` (also ``0``, ``false``, ``no``);
- several processes at once: JAX's least-recently-used file cache, which holds a file lock for
  every read and write once a size limit is set (:data:`MAX_BYTES`; the oldest entries go first);
- a folder the user already gave JAX (``JAX_COMPILATION_CACHE_DIR``) is left as it is;
- trust: JAX loads and runs what it finds in the folder, so it is created private to the user.

Only entry points call :func:`use_compilation_cache`: it changes JAX's global configuration, which
library code never does. This module must not import jax at import time.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from pathlib import Path

ENV = "JAXCAL_COMPILATION_CACHE"
OFF = ("0", "off", "false", "no")
ON = ("", "1", "on", "true", "yes")
MAX_BYTES = 2 * 1024**3  # LRU limit of the cache folder: a main-job run writes about 30 MB


def cache_dir(environ: Mapping[str, str] | None = None) -> Path | None:
    """The folder the cache is kept in, or None where ``JAXCAL_COMPILATION_CACHE`` turns it off."""
    env = os.environ if environ is None else environ
    value = env.get(ENV, "").strip()
    if value.lower() in OFF:
        return None
    if value.lower() not in ON:
        return Path(value).expanduser()
    root = env.get("XDG_CACHE_HOME", "").strip() or Path.home() / ".cache"
    return Path(root) / "jaxcal" / "xla"


def use_compilation_cache(environ: Mapping[str, str] | None = None) -> Path | None:
    """Turn the persistent compilation cache on for this process (before its first compilation);
    returns the folder in use, or None where it is off. A folder that cannot be created warns and
    leaves the cache off: the run goes on, only slower."""
    import jax  # here, not at the top: importing this module must stay free of JAX

    given = jax.config.jax_compilation_cache_dir
    if given:  # the user's own JAX setting wins
        return Path(given)
    path = cache_dir(environ)
    if path is None:
        return None
    try:  # private to the user: JAX runs what it finds there (its docs: a trusted folder)
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        warnings.warn(
            f"the compilation cache folder {path} cannot be created ({exc.strerror}); running "
            f"without it. Set {ENV} to another folder, or to 'off'.",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    apply_settings(settings_for(path))
    return path


def settings_for(path: str | Path) -> dict:
    """jaxcal's cache settings for the folder ``path``: every program, however quick to compile
    (the main job's are many and small), and a size limit, which turns on JAX's LRU eviction and,
    with it, the file lock around every read and write."""
    return {
        "jax_compilation_cache_dir": str(path),
        "jax_persistent_cache_min_compile_time_secs": 0.0,
        "jax_persistent_cache_min_entry_size_bytes": -1,
        "jax_compilation_cache_max_size": MAX_BYTES,
    }


def current_settings() -> dict:
    """This process's cache settings, for worker processes that share its folder: every process
    must use a folder the same way (one that evicts expects the access times that only an
    evicting process writes)."""
    import jax  # here, not at the top: importing this module must stay free of JAX

    return {name: getattr(jax.config, name) for name in settings_for("")}


def apply_settings(settings: dict) -> None:
    """Apply cache ``settings`` (:func:`settings_for`, :func:`current_settings`) to this
    process, before its first compilation."""
    import jax  # here, not at the top: importing this module must stay free of JAX

    for name, value in settings.items():
        jax.config.update(name, value)
    _reopen_cache()


def _reopen_cache() -> None:
    """JAX decides once per process, at its first compilation, whether it uses a cache: if
    anything compiled before the folder was set, make it decide again."""
    try:
        from jax._src import compilation_cache
    except ImportError:  # pragma: no cover - private module moved: the cache may stay off
        return
    if getattr(compilation_cache, "_cache_checked", False):
        compilation_cache.reset_cache()

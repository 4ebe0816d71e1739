"""Work around the jaxlib 0.10 CPU slowdown before jax is first imported.

jaxlib 0.10.x's CPU fusion emitters make ``mjx.kinematics`` and some FK forms 100x to 15,000x
slower (measured on this project's machines, see ../shared/hw_notes.md); the flag
``--xla_cpu_use_fusion_emitters=false`` removes it. jaxlib 0.11 and newer abort on that flag, so it
is only ever added for older jaxlib. This module must not import jax.
"""

from __future__ import annotations

import os
import sys
import warnings
from importlib import metadata

FLAG = "--xla_cpu_use_fusion_emitters=false"


def _jaxlib_version() -> tuple[int, ...] | None:
    try:
        text = metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        return None
    parts = []
    for piece in text.split(".")[:3]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits or 0))
    return tuple(parts)


def needs_flag() -> bool:
    """True where the installed jaxlib is older than 0.11 (the versions with the slowdown)."""
    version = _jaxlib_version()
    return version is not None and version < (0, 11)


def configure() -> bool:
    """Add the flag to ``XLA_FLAGS`` when jaxlib < 0.11; return whether it is in force.

    Idempotent. If jax was imported (and its CPU backend started) before this ran, the flag can no
    longer take effect: a warning says so once.
    """
    if not needs_flag():
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags:
        return FLAG in flags
    backend_started = False
    if "jax" in sys.modules:
        try:
            from jax._src import xla_bridge

            backend_started = bool(getattr(xla_bridge, "_backends", {}))
        except Exception:  # pragma: no cover - private API moved
            backend_started = True
    os.environ["XLA_FLAGS"] = (flags + " " + FLAG).strip()
    if backend_started:
        warnings.warn(
            "jax's backend was started before jaxcal was imported, so the jaxlib<0.11 CPU "
            f"workaround {FLAG} cannot take effect; MJX and FK may run 100x slower. "
            "Import jaxcal before jax, or export XLA_FLAGS yourself.",
            RuntimeWarning,
            stacklevel=3,
        )
        return False
    return True

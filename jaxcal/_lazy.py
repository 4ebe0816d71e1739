"""Names a package exports but imports only when first used (PEP 562).

``import jaxcal`` and the ``jaxcal`` command must start without importing JAX (several seconds on
a 2-core machine): a package's face lists its public names here, and each is imported from its
module the first time it is looked up, then kept as an ordinary attribute. ``dir()``,
``from package import name`` and attribute access behave as with eager imports. This module must
not import jax.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable, Mapping


def lazy_exports(
    package: str, exports: Mapping[str, str], namespace: dict
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``: ``exports`` maps each public name to
    the module that defines it (the name is looked up there); ``namespace``: the package's
    ``globals()``, where a resolved name is stored so that later look-ups are plain. A name that
    is not exported but is a subpackage or module of ``package`` (``jaxcal.kinematics``) is
    imported as such, as eager imports of the package used to make it an attribute."""

    def __getattr__(name: str) -> object:
        module = exports.get(name)
        if module is not None:
            value = getattr(importlib.import_module(module), name)
        elif not name.startswith("__") and importlib.util.find_spec(f"{package}.{name}"):
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__

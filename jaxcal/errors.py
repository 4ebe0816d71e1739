"""The exceptions jaxcal raises. Every message names the problem and, where there is a choice,
the valid options."""

from __future__ import annotations

import sys
from collections.abc import Iterable


class JaxcalError(Exception):
    """Base class of every error jaxcal raises on purpose."""


class NameNotFoundError(JaxcalError, KeyError):
    """A joint, body, site or other named thing does not exist. Lists the names that do."""

    def __init__(self, kind: str, name: str, available: Iterable[str]):
        self.kind, self.name, self.available = kind, name, sorted(available)
        super().__init__(f"unknown {kind} {name!r}. Available {kind} names: {self.available}")

    def __str__(self) -> str:  # KeyError would repr() the message
        return self.args[0]


class ShapeError(JaxcalError, ValueError):
    """An array has the wrong shape."""


class InvalidValueError(JaxcalError, ValueError):
    """A value is out of range, non-finite or not one of the valid choices."""


class ModelError(JaxcalError):
    """A robot model (URDF or MJCF) cannot be read, converted or used."""


class UnsupportedModelError(ModelError):
    """The model uses something this part of jaxcal does not support (e.g. a ball joint in the
    kinematic chain)."""


def check_choice(kind: str, value: str, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``; else raise an error that lists them."""
    choices = list(choices)
    if value not in choices:
        raise InvalidValueError(f"invalid {kind} {value!r}; valid choices: {choices}")
    return value


class Float64Required(InvalidValueError):
    """A computation that needs float64 was called with JAX in float32 (its default). Library
    functions never switch float64 on themselves: it would change the caller's own programs."""


#: the one line a program adds to compute in float64
FLOAT64_LINE = 'jax.config.update("jax_enable_x64", True)'


def require_float64(what: str) -> None:
    """Raise :class:`Float64Required` naming ``what`` and the line to add, unless JAX computes in
    float64 (``jax_enable_x64``). The command line, experiments and benchmarks switch it on."""
    import jax  # here: this module stays free of JAX at import time

    if not jax.config.jax_enable_x64:
        raise Float64Required(
            f"{what} computes in float64: add `{FLOAT64_LINE}` at the start of your program "
            "(before any JAX array is made); the jaxcal command and python -m "
            "jaxcal.experiments.* do it for you"
        )


class LimitError(InvalidValueError):
    """A command outside the joint limits or speed limits; nothing was sent to the hardware."""


class HardwareError(JaxcalError):
    """A device did not answer, answered garbage, or reported an error (overload, overheating,
    angle limit, ...). The message names the device, the servo id or path, and what happened."""


def run_command(prog: str, fn, interrupted=None) -> int:
    """Run a command-line entry point ``fn()`` (its exit code): a user's mistake or a problem
    of the machine (a :class:`JaxcalError`, a file that is missing or unreadable) prints one
    line, ``PROG: error: ...``, and exits with 2; Ctrl-C prints ``PROG: interrupted`` and
    ``interrupted()``'s advice (e.g. how to resume) and exits with 130. Anything else is a
    defect of jaxcal and keeps its traceback."""
    try:
        return fn()
    except KeyboardInterrupt:
        advice = interrupted() if interrupted else None
        print(f"\n{prog}: interrupted" + (f" {advice}" if advice else ""), file=sys.stderr)
        return 130
    except JaxcalError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        what = exc.strerror or str(exc)
        where = f": {exc.filename}" if exc.filename else ""
        print(f"{prog}: error: {what}{where}", file=sys.stderr)
        return 2

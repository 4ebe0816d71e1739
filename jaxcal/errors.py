"""The exceptions jaxcal raises. Every message names the problem and, where there is a choice,
the valid options."""

from __future__ import annotations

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


class LimitError(InvalidValueError):
    """A command outside the joint limits or speed limits; nothing was sent to the hardware."""


class HardwareError(JaxcalError):
    """A device did not answer, answered garbage, or reported an error (overload, overheating,
    angle limit, ...). The message names the device, the servo id or path, and what happened."""

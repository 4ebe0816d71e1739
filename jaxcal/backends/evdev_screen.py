"""Old import path of :class:`jaxcal.backends.evdev.EvdevTouchscreen`, kept for code written
against it."""

from jaxcal.backends.evdev.screen import EvdevTouchscreen as EvdevTouchscreen  # noqa: F401

"""A real touchscreen through Linux evdev: :class:`EvdevTouchscreen` (``screen.py``) reads a
``/dev/input/event*`` device (or any stream of ``struct input_event`` records) with evdev's own
reader; ``tracker.py`` turns multitouch protocol A/B events into touches; ``events.py`` encodes
and writes event streams (the twin's touchscreen, the tests); ``evemu.py`` reads and writes
evemu recordings. Needs python-evdev (Linux)."""

from jaxcal.backends.evdev.touchscreen import EvdevTouchscreen as EvdevTouchscreen

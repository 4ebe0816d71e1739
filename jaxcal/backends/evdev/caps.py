"""Which input devices are touchscreens, and through which axes (from their capabilities)."""

from __future__ import annotations

import logging

from evdev import ecodes as e

from jaxcal.errors import HardwareError

log = logging.getLogger("jaxcal.backends.evdev.touchscreen")

MT_XY = (e.ABS_MT_POSITION_X, e.ABS_MT_POSITION_Y)
ST_XY = (e.ABS_X, e.ABS_Y)


def _names(table: dict, codes) -> list[str]:
    out = []
    for c in sorted(codes):
        n = table.get(c, str(c))
        out.append(n[0] if isinstance(n, list) else n)
    return out


def touch_axes_of(device) -> tuple[bool, tuple[int, int]]:
    """``(multitouch, (x code, y code))`` of an ``evdev.InputDevice``: ABS_MT_POSITION_X/Y with
    ABS_MT_SLOT (protocol B), else ABS_X/ABS_Y with BTN_TOUCH (single touch, also protocol-A
    devices' pointer emulation). Raises HardwareError naming what the device has instead; a
    device without INPUT_PROP_DIRECT (a touchpad?) is accepted with a warning."""
    caps = device.capabilities(absinfo=False)
    axes, keys = set(caps.get(e.EV_ABS, ())), set(caps.get(e.EV_KEY, ()))
    props = set(device.input_props())
    if set(MT_XY) <= axes and e.ABS_MT_SLOT in axes:
        found = True, MT_XY
    elif set(ST_XY) <= axes and e.BTN_TOUCH in keys:
        found = False, ST_XY
    else:
        proto_a = " (MT protocol A without ABS_MT_SLOT is not supported)" * (set(MT_XY) <= axes)
        raise HardwareError(
            f"{device.path} ({device.name!r}) is not a touchscreen: it has no "
            "ABS_MT_POSITION_X/Y axes with ABS_MT_SLOT (nor ABS_X/ABS_Y with BTN_TOUCH)"
            f"{proto_a}. It has properties {_names(e.INPUT_PROP, props)}, axes "
            f"{_names(e.ABS, axes)}, keys {_names(e.KEY, keys)[:20]}, event types "
            f"{_names(e.EV, caps)}"
        )
    if e.INPUT_PROP_DIRECT not in props:
        log.warning("%s (%r) lacks INPUT_PROP_DIRECT: a touchpad?", device.path, device.name)
    return found

"""evemu-record files (the text format of ``evemu-record`` / ``evemu-play``): a device's
description (name, ids, properties, supported codes, axis ranges) and its events; read, parsed,
formatted and written here."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable

from evdev import AbsInfo, InputEvent
from evdev import ecodes as e

from jaxcal.errors import InvalidValueError

#: Highest code per event type, for evemu's ``B:`` bit masks.
_TYPE_MAX = {
    e.EV_KEY: e.KEY_MAX,
    e.EV_REL: e.REL_MAX,
    e.EV_ABS: e.ABS_MAX,
    e.EV_MSC: e.MSC_MAX,
    e.EV_SW: e.SW_MAX,
    e.EV_LED: e.LED_MAX,
    e.EV_SND: e.SND_MAX,
    e.EV_REP: e.REP_MAX,
    e.EV_FF: e.FF_MAX,
}


@dataclasses.dataclass
class EvemuRecording:
    """An evemu-record file: device description and events.

    Attributes:
        absinfo: axis code -> AbsInfo (``A:`` lines: code min max fuzz flat resolution [units/mm]).
        events: the ``E:`` lines (sec.usec type code value) as evdev ``InputEvent``.
        name: device name (``N:``); ids: (bustype, vendor, product, version) (``I:``).
        props: input properties (``P:``, e.g. INPUT_PROP_DIRECT).
        bits: event type -> supported codes (``B:``).
    """

    absinfo: dict[int, AbsInfo]
    events: list[InputEvent]
    name: str = "jaxcal touchscreen"
    ids: tuple[int, int, int, int] = (0x18, 0, 0, 0)
    props: list[int] = dataclasses.field(default_factory=lambda: [e.INPUT_PROP_DIRECT])
    bits: dict[int, list[int]] = dataclasses.field(default_factory=dict)


def _strip(line: str) -> str:
    return line.split("#", 1)[0].strip()


def parse_evemu(text: str, source: str = "<evemu>") -> EvemuRecording:
    """Parse evemu-record output (file format 1.0-1.3; ``A:`` lines without resolution give 0)."""
    rec = EvemuRecording(absinfo={}, events=[], name="", ids=(0, 0, 0, 0), props=[])
    nbytes: dict[int, int] = {}
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip() if raw.startswith("N:") else _strip(raw)
        if not line:
            continue
        tag, _, rest = line.partition(":")
        f = rest.split()
        try:
            if tag == "N":
                rec.name = rest.strip()
            elif tag == "I":
                rec.ids = tuple(int(v, 16) for v in f[:4])
            elif tag == "P":
                rec.props += _bits_of(f, 8 * nbytes.get(-1, 0))
                nbytes[-1] = nbytes.get(-1, 0) + len(f)
            elif tag == "B":
                typ = int(f[0], 16)
                codes = _bits_of(f[1:], 8 * nbytes.get(typ, 0))
                rec.bits.setdefault(typ, []).extend(codes)
                nbytes[typ] = nbytes.get(typ, 0) + len(f) - 1
            elif tag == "A":
                v = [int(x) for x in f[1:6]] + [0] * (6 - len(f))
                rec.absinfo[int(f[0], 16)] = AbsInfo(0, v[0], v[1], v[2], v[3], v[4])
            elif tag == "E":
                sec, usec = f[0].split(".")
                rec.events.append(
                    InputEvent(int(sec), int(usec), int(f[1], 16), int(f[2], 16), int(f[3]))
                )
            elif tag not in ("L", "S"):
                raise ValueError(f"unknown line type {tag!r}")
        except (ValueError, IndexError) as exc:
            raise InvalidValueError(
                f"{source}:{lineno}: not an evemu line ({exc}): {raw!r}"
            ) from None
    return rec


def _bits_of(hex_bytes: list[str], first_bit: int) -> list[int]:
    return [
        first_bit + 8 * i + b
        for i, byte in enumerate(int(x, 16) for x in hex_bytes)
        for b in range(8)
        if byte >> b & 1
    ]


def read_evemu(path: str | os.PathLike) -> EvemuRecording:
    """Read an evemu-record file."""
    with open(path, encoding="utf-8") as f:
        return parse_evemu(f.read(), str(path))


def _mask_lines(tag: str, codes: Iterable[int], max_code: int) -> list[str]:
    mask = bytearray(-(-(max_code + 1) // 64) * 8)  # whole lines of 8 bytes
    for c in codes:
        mask[c // 8] |= 1 << (c % 8)
    return [
        f"{tag}: " + " ".join(f"{b:02x}" for b in mask[i : i + 8]) for i in range(0, len(mask), 8)
    ]


def _name(typ: int, code: int) -> str:
    name = e.bytype.get(typ, {}).get(code, "?")
    return name[0] if isinstance(name, list) else name


def format_evemu(rec: EvemuRecording) -> str:
    """An evemu-record file (format 1.3) for ``rec``. Missing ``bits`` are derived from the absinfo
    axes and the event codes."""
    bits = {t: set(c) for t, c in rec.bits.items()}
    bits.setdefault(e.EV_ABS, set()).update(rec.absinfo)
    for ev in rec.events:
        if ev.type != e.EV_SYN:
            bits.setdefault(ev.type, set()).add(ev.code)
    out = ["# EVEMU 1.3", f'# Input device name: "{rec.name}"']
    ix, iy = rec.absinfo.get(e.ABS_X), rec.absinfo.get(e.ABS_Y)
    if ix and iy and ix.resolution and iy.resolution:
        w, h = (ix.max - ix.min) // ix.resolution, (iy.max - iy.min) // iy.resolution
        out.append(f"# Size in mm: {w}x{h}")
    out += [f"N: {rec.name}", "I: " + " ".join(f"{v:04x}" for v in rec.ids)]
    out += _mask_lines("P", rec.props, e.INPUT_PROP_MAX)
    out.append("B: 00 0b 00 00 00 00 00 00 00")  # EV_SYN: SYN_REPORT, SYN_CONFIG, SYN_DROPPED
    for typ, max_code in _TYPE_MAX.items():
        out += [f"B: {typ:02x} " + ln[3:] for ln in _mask_lines("B", bits.get(typ, ()), max_code)]
    for code, a in sorted(rec.absinfo.items()):
        out.append(f"A: {code:02x} {a.min} {a.max} {a.fuzz} {a.flat} {a.resolution}")
    out += ["#" * 32, "#      Waiting for events      #", "#" * 32]
    last_ms = None
    for ev in rec.events:
        line = f"E: {ev.sec}.{ev.usec:06d} {ev.type:04x} {ev.code:04x} {ev.value:04d}\t"
        if ev.type == e.EV_SYN:
            ms = ev.sec * 1000 + ev.usec // 1000
            dt, last_ms = ms - (ms if last_ms is None else last_ms), ms
            line += f"# ------------ {_name(ev.type, ev.code)} ({ev.value}) ---------- {dt:+d}ms"
        else:
            line += f"# {e.EV[ev.type]} / {_name(ev.type, ev.code):<20s} {ev.value}"
        out.append(line)
    return "\n".join(out) + "\n"


def write_evemu(path: str | os.PathLike, rec: EvemuRecording) -> None:
    """Write ``rec`` as an evemu-record file (readable by ``evemu-play`` and :func:`read_evemu`)."""
    with open(path, "w", encoding="utf-8") as f:
        f.write(format_evemu(rec))

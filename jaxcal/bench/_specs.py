"""The spec language of the headline rows (:mod:`jaxcal.bench.headlines`): a row's value is a
spec, ``"main | extra | extra"``, shown ``main (extra, extra)``; its figures are
``<path/in/the/record>`` or ``<path:style>`` (:data:`STYLES`; by default 3 significant digits,
counts exactly). A figure the record lacks drops its part, or its row where it is in the main
part: no number is defaulted. No jax here.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable

Specs = list[tuple[str, str]]  # (label, spec)
Filler = Callable[[str], "str | None"]
FIELD = re.compile(r"<([\w./-]+)(?::(\w+))?>")


def _getter(record) -> Callable[[str], object]:
    """``get("a/b/0")``: ``record["a"]["b"][0]``, None where a level is missing."""

    def get(path: str):
        d = record
        for k in path.split("/"):
            if isinstance(d, dict) and k in d:
                d = d[k]
            elif isinstance(d, list) and k.isdigit() and int(k) < len(d):
                d = d[int(k)]
            else:
                return None
        return d

    return get


def _is_num(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _num(x, sig: int = 3) -> str | None:
    """``x`` to ``sig`` significant digits (trailing zeros dropped), thousands separated; an int
    exactly; a string as it is; a bool as yes / no."""
    if isinstance(x, str | bool):
        return x if isinstance(x, str) else ("yes" if x else "no")
    if isinstance(x, int):
        return f"{x:,}"
    if not isinstance(x, float):
        return None
    if not math.isfinite(x) or x == 0:
        return f"{x:g}"  # 0, nan, inf
    digits = sig - 1 - math.floor(math.log10(abs(x)))
    text = f"{round(x, digits):,.{max(digits, 0)}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def _le(x, limit) -> bool | None:
    return bool(x <= limit) if _is_num(x) and _is_num(limit) else None


#: how a ``<path:style>`` figure is written
STYLES: dict[str, Callable[[object], str | None]] = {
    "": _num,
    "2": lambda x: _num(x, 2),  # 2 significant digits
    "pct": lambda x: f"{100 * x:.2f} %" if _is_num(x) else None,  # a fraction in per cent
    "rate": lambda x: f"{_num(x / 1e6)} M" if _is_num(x) and abs(x) >= 1e6 else _num(x),
    "ms": lambda x: _num(x * 1e3) if _is_num(x) else None,  # seconds in milliseconds
    "met": lambda ok: ("met" if ok else "not met") if isinstance(ok, bool) else None,
    "sci": lambda x: f"{x:.1e}" if _is_num(x) else None,
}


def _join(parts: Iterable[str | None], sep: str = ", ") -> str | None:
    kept = [p for p in parts if p]
    return sep.join(kept) if kept else None


def _filler(record) -> tuple[Filler, Callable[[str], object]]:
    """(``fill(spec)``: the spec rendered from ``record``, or None; the record's getter)."""
    get = _getter(record)

    def part(text: str) -> str | None:
        values = [STYLES[style or ""](get(path)) for path, style in FIELD.findall(text)]
        if None in values:
            return None
        it = iter(values)
        return FIELD.sub(lambda _: next(it), text).strip() or None

    def fill(spec: str) -> str | None:
        main, *extras = (part(p) for p in spec.split(" | "))
        more = _join(extras)
        return main if main is None or more is None else f"{main} ({more})"

    return fill, get


def _series(fill: Filler, items: Iterable[tuple[str, str]], unit: str) -> str | None:
    """``"A: 1.5, B: 2 unit"`` of the (name, path) items that have a figure."""
    body = _join(fill(f"{name}: <{path}>") for name, path in items)
    return None if body is None else f"{body} {unit}"


def _duration(key: str) -> str:
    """A record's duration key (``"2s"``) as a label (``"2 s"``)."""
    return f"{key[:-1]} s" if key.endswith("s") else key


def _keys(d) -> list[str]:
    return list(d) if isinstance(d, dict) else []


def _ends(d, pattern: str, above: int = 0) -> list[int]:
    """The smallest and the largest ``N > above`` of the keys of ``d`` matching ``pattern`` (one
    ``(\\d+)``): one of them where they are equal, none where no key matches."""
    found = {int(m[1]) for k in _keys(d) if (m := re.fullmatch(pattern, k))}
    sizes = sorted(n for n in found if n > above)
    return sorted({sizes[0], sizes[-1]}) if sizes else []


def _expand(table: Specs, **names) -> Specs:
    """``table``'s rows with their ``{name}`` fields filled in (``str.format``); a row that
    needs a name given as None is left out."""
    rows = []
    for label, spec in table:
        used = re.findall(r"\{(\w+)", label + spec)
        if all(names.get(u) is not None for u in used):
            rows.append((label.format(**names), spec.format(**names)))
    return rows

"""Reading a TOML file's tables strictly (:class:`Table`): every key is taken by name with its
type, a missing key is named with the nearest one the file has ("did you mean"), and the keys left
over are refused with the valid ones. The robot description reads its file this way."""

from __future__ import annotations

import dataclasses
import difflib
from pathlib import Path

from jaxcal.errors import InvalidValueError


class Table:
    """One TOML table, its keys taken one by one; :meth:`done` refuses those left over."""

    def __init__(self, doc, where: str, path: Path):
        if not isinstance(doc, dict):
            raise InvalidValueError(f"{path}: {where or 'the file'} must be a table")
        self.doc, self.where, self.path, self.seen = doc, where, path, set()

    def key_path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def get(self, key: str, kind, default=dataclasses.MISSING):
        self.seen.add(key)
        if key not in self.doc:
            if default is dataclasses.MISSING:
                near = difflib.get_close_matches(key, [k for k in self.doc if k not in self.seen])
                hint = f"; did you mean {near[0]}?" if near else ""
                raise InvalidValueError(f"{self.path}: {self.key_path(key)} is missing{hint}")
            return default
        value = self.doc[key]
        ok = isinstance(value, kind) and not (kind in (int, float) and isinstance(value, bool))
        if not ok:
            raise InvalidValueError(
                f"{self.path}: {self.key_path(key)} must be {kind_name(kind)}, got {value!r}"
            )
        return value

    def table(self, key: str, required: bool = True) -> Table | None:
        if key not in self.doc and not required:
            self.seen.add(key)
            return None
        return Table(self.get(key, dict), self.key_path(key), self.path)

    def done(self) -> None:
        extra = sorted(set(self.doc) - self.seen)
        if extra:
            unknown = ", ".join(self.key_path(k) for k in extra)
            raise InvalidValueError(
                f"{self.path}: unknown key{'s' * (len(extra) > 1)} {unknown}; valid here: "
                f"{', '.join(sorted(self.seen))}"
            )


def kind_name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {str: "a string", int: "an integer", float: "a number", list: "a list", dict: "a table"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def numbers(t: Table, key: str, n: int | None = None, default=dataclasses.MISSING):
    values = t.get(key, list, default)
    if values is default and default is not dataclasses.MISSING:
        return default
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise InvalidValueError(f"{t.path}: {t.key_path(key)} must be numbers, got {values!r}")
    if n is not None and len(values) != n:
        raise InvalidValueError(f"{t.path}: {t.key_path(key)} needs {n} values, got {len(values)}")
    return tuple(float(v) for v in values)


def per_joint(t: Table, names: tuple[str, ...]) -> tuple[float, ...]:
    """A table keyed by joint name with a number for each of ``names``."""
    values = tuple(float(t.get(n, (int, float))) for n in names)
    extra = sorted(set(t.doc) - set(names))
    if extra:
        raise InvalidValueError(
            f"{t.path}: {t.where} has {', '.join(extra)}, which joints.names does not list "
            f"({', '.join(names)})"
        )
    return values

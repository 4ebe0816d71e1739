"""``python -m jaxcal.bench.report [--check]``: BENCHMARKS.md's measured tables, regenerated from
the benchmarks' JSON records.

The records are the JSON lines the benchmarks printed, one file each, in ``docs/benchmarks/``
(``python -m jaxcal.bench --out docs/benchmarks`` writes them; a second run of one benchmark,
e.g. on eight devices or a GPU, is saved beside it as ``NAME.VARIANT.json``). BENCHMARKS.md is
prose (what was run, why, what it means) around generated blocks::

    <!-- record: fleet.8-cpu-devices -->
    ...the machine and the record's headline figures (jaxcal.bench.headlines)...
    <!-- /record -->

This script rewrites every block from its record; ``--check`` changes nothing and exits 1 when
a block differs from its record (a test runs it, so a table cannot drift from the figures).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from jaxcal.bench.headlines import headline, machine_line
from jaxcal.errors import InvalidValueError
from jaxcal.paths import REPO_ROOT

RECORDS = REPO_ROOT / "docs" / "benchmarks"
DOCUMENT = REPO_ROOT / "BENCHMARKS.md"
_BLOCK = re.compile(r"(<!-- record: ([\w.\-]+) -->\n)(.*?)(<!-- /record -->)", re.DOTALL)


def render(record: dict, name: str) -> str:
    """The generated block of one record (without its markers)."""
    lines = [
        f"Measured (`docs/benchmarks/{name}.json`): {machine_line(record)}",
        "",
        "| figure | value |",
        "| --- | --- |",
    ]
    lines += [f"| {label} | {value} |" for label, value in headline(record)]
    return "\n".join(lines) + "\n"


def load_record(records: Path, name: str) -> dict:
    path = records / f"{name}.json"
    if not path.is_file():
        have = sorted(p.stem for p in records.glob("*.json"))
        raise InvalidValueError(f"BENCHMARKS.md names the record {name!r}: no {path}; have {have}")
    return json.loads(path.read_text())


def regenerate(text: str, records: Path = RECORDS) -> str:
    """``text`` with every record block rewritten from its record."""

    def block(m: re.Match) -> str:
        return m.group(1) + render(load_record(records, m.group(2)), m.group(2)) + m.group(4)

    return _BLOCK.sub(block, text)


def stale_blocks(text: str, records: Path = RECORDS) -> list[str]:
    """The names of the blocks of ``text`` that differ from their records."""
    return [
        m.group(2)
        for m in _BLOCK.finditer(text)
        if m.group(3) != render(load_record(records, m.group(2)), m.group(2))
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench.report")
    ap.add_argument("--records", default=str(RECORDS), help="folder of the JSON records")
    ap.add_argument("--file", default=str(DOCUMENT), help="the document to regenerate")
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if stale")
    args = ap.parse_args(argv)
    path, records = Path(args.file), Path(args.records)
    if not path.is_file():
        print(f"error: no document {path} (--file)", file=sys.stderr)
        return 2
    text = path.read_text()
    try:
        stale = stale_blocks(text, records)
        if args.check:
            if stale:
                print(f"{path}: stale blocks {stale}; run python -m jaxcal.bench.report")
                return 1
            print(f"{path}: every block matches its record")
            return 0
        path.write_text(regenerate(text, records))
    except InvalidValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{path}: {len(stale)} block(s) rewritten {stale}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Every shell command that the README and the user docs show: listed, checked and run.

    python scripts/doc_commands.py list            # each command, its page and what CI does with it
    python scripts/doc_commands.py check           # each jaxcal / python command parses
    python scripts/doc_commands.py run --out DIR   # run them in DIR, pages in order (CI does)

The commands are those of the ``bash`` blocks of README.md and of docs/ (in the order of
mkdocs.yml's navigation), a ``\\``-continued line joined, ``&&`` chains split, a trailing
``# comment`` dropped. An optional part written ``[--option VALUE]`` is left out, and ``a|b|c``
in a module's name is each of them. Each command is one of these kinds:

- ``run``: run as written, in a scratch folder beside a link to ../shared (the docs' ``../shared``
  paths) with the checkout's ``scripts/`` and ``experiments/`` linked in, the pages' commands in
  order (a page's later commands use the files its earlier ones wrote; a command that several
  pages show runs once). The few names that stand for a user's file are filled in from
  :data:`PLACEHOLDERS`.
- ``reduced``: run in a smaller form (:data:`REDUCED`, with the reason): the same command on
  fewer seeds.
- ``ci``: what ``.ci/run`` does itself: the virtual environment, the install, the tests.
- ``bench``: a benchmark (minutes to most of an hour each; their figures are made by hand for
  BENCHMARKS.md). ``run`` runs every benchmark's smoke form once instead
  (``python -m jaxcal.bench --quick``).
- ``hardware``: needs the real robot, its serial port and touch panel, or root: checked, not run.

``check`` parses each ``jaxcal`` and ``python -m`` / ``python scripts/`` command with its real
argument parser (stopped right after parsing) and exits 1 naming those that do not.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import runpy
import shlex
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the kinds of command, in the order ``list`` prints them
KINDS = ("run", "reduced", "ci", "bench", "hardware")
#: names in the docs that stand for a user's own file: what ``run`` puts there
PLACEHOLDERS = {
    "my_arm.xml": "docs/examples/my_arm.xml (the 4-joint pen arm the page's output shows)",
    "robot.urdf": "NICO's URDF from ../shared, with its meshes",
    "SESSION": "logs/cal40 (the run folder the M4 page's calibration wrote)",
}
#: commands run in a smaller form: {the documented command: (what runs, why)}
REDUCED = {
    "python scripts/sweep_profiles.py --seeds 1-50 --severity 2": (
        "python scripts/sweep_profiles.py --seeds 1-2 --severity 2",
        "fifty calibrations on the twin take about half an hour; two take the same path",
    ),
}
_CI = (
    r"python3 -m venv ",
    r"\. \.venv/bin/activate$",
    r"bash scripts/install\.sh",
    r"python3 -m pytest",
)
_HARDWARE = (
    r"ls (-l )?/dev/",
    r"sudo ",
    r"\| sudo ",
    r"-m evdev",
    r"--backend dynamixel",
    r"runs/nico-",
)
_BENCH = (r"-m jaxcal\.bench( |$)", r"-m jaxcal\.bench\.report")


@dataclasses.dataclass(frozen=True)
class Command:
    page: str  # the file, relative to the checkout
    line: int  # the line of the block it starts on
    text: str
    kind: str

    def __str__(self) -> str:
        return f"{self.page}:{self.line}: {self.text}"


def pages() -> list[Path]:
    """README.md, then the docs in the order of mkdocs.yml's navigation."""
    nav = re.findall(r"^\s+- [^:]+: (\S+\.md)\s*$", (REPO / "mkdocs.yml").read_text(), re.M)
    return [REPO / "README.md", *(REPO / "docs" / n for n in nav)]


def _lines(block: str, first: int):
    """A block's commands as (line, text): continuations joined, comments and prompts dropped."""
    pending, start = "", first
    for i, raw in enumerate(block.splitlines()):
        line = raw.strip()
        if not pending:
            start = first + i
        if not line or (line.startswith("#") and not pending):
            continue
        line = re.sub(r"\s+#\s.*$", "", line)
        if line.endswith("\\"):
            pending += line[:-1].strip() + " "
            continue
        yield start, (pending + line).strip()
        pending = ""


def _expand(text: str) -> list[str]:
    """Optional ``[...]`` parts left out; ``a|b|c`` in a module name: each of them."""
    text = re.sub(r"\s*\[[^\]]*\]", "", text).strip()
    m = re.search(r"(-m \S*?\.)(\w+(?:\|\w+)+)(\s|$)", text)
    if not m:
        return [text]
    return [text[: m.start(2)] + alt + text[m.end(2) :] for alt in m.group(2).split("|")]


def _kind(text: str) -> str:
    if text in REDUCED:
        return "reduced"
    for kind, patterns in (("ci", _CI), ("hardware", _HARDWARE), ("bench", _BENCH)):
        if any(re.search(p, text) for p in patterns):
            return kind
    return "run"


def commands() -> list[Command]:
    """Every command of the README and the docs, pages in order."""
    out = []
    for page in pages():
        text = page.read_text()
        for m in re.finditer(r"^```(?:bash|sh|shell)\n(.*?)^```", text, re.M | re.S):
            first = text[: m.start(1)].count("\n") + 1
            for line, cmd in _lines(m.group(1), first):
                for part in cmd.split(" && "):
                    for each in _expand(part.strip()):
                        rel = str(page.relative_to(REPO))
                        out.append(Command(rel, line, each, _kind(each)))
    return out


# -- check -----------------------------------------------------------------------------------------
class _Parsed(BaseException):
    """Raised by the patched parser once the arguments parsed."""


def parse_error(text: str) -> str | None:
    """Why ``text`` does not parse (None: it parses): a ``jaxcal`` command, ``python -m
    jaxcal.*`` or ``python scripts/*.py`` (None for any other)."""
    argv = shlex.split(text)
    if argv[0] == "jaxcal":
        target = ("module", "jaxcal.cli", argv[1:])
    elif argv[0].startswith("python") and argv[1:2] == ["-m"] and argv[2].startswith("jaxcal."):
        target = ("module", argv[2], argv[3:])
    elif argv[0].startswith("python") and argv[1].endswith(".py"):
        target = ("path", str(REPO / argv[1]), argv[2:])
    else:
        return None
    kind, name, args = target
    original = argparse.ArgumentParser.parse_args

    def parse_args(self, a=None, namespace=None):
        original(self, a, namespace)
        raise _Parsed

    saved = sys.argv
    warnings.filterwarnings("ignore", category=RuntimeWarning, module="runpy")
    argparse.ArgumentParser.parse_args = parse_args
    sys.argv = [name, *args]
    try:
        if kind == "path":
            runpy.run_path(name, run_name="__main__")
        elif name == "jaxcal.cli":
            from jaxcal.cli import main

            main(args)
        else:
            runpy.run_module(name, run_name="__main__", alter_sys=True)
    except _Parsed:
        return None
    except SystemExit as exc:
        return None if exc.code in (0, None) else f"exits {exc.code} while parsing its arguments"
    except Exception as exc:  # noqa: BLE001  (whatever stops it is the answer)
        return f"{type(exc).__name__}: {exc}"
    finally:
        argparse.ArgumentParser.parse_args = original
        sys.argv = saved
    return "ran to the end without parsing arguments"


# -- run -------------------------------------------------------------------------------------------
def _scratch(out: Path) -> Path:
    """``out/work``, the folder the commands run in, beside ``out/shared`` (a link)."""
    from jaxcal.paths import shared_dir

    work = out / "work"
    work.mkdir(parents=True, exist_ok=True)
    if not (out / "shared").exists():
        (out / "shared").symlink_to(shared_dir())
    for name in ("scripts", "experiments"):
        if not (work / name).exists():
            (work / name).symlink_to(REPO / name)
    shutil.copy(REPO / "docs" / "examples" / "my_arm.xml", work / "my_arm.xml")
    urdf = out / "shared" / "nico" / "urdf"
    shutil.copy(urdf / "nico_upper_rh6d_r.urdf", work / "robot.urdf")
    if not (work / "mesh").exists():
        (work / "mesh").symlink_to(urdf / "mesh")
    return work


def run(out: Path, only: str | None = None, timeout: int = 1800) -> int:
    """Run the ``run`` and ``reduced`` commands (and the benchmarks' smoke forms) in ``out``."""
    work = _scratch(out)
    todo = [c for c in commands() if c.kind in ("run", "reduced")]
    if only:
        todo = [c for c in todo if re.search(only, c.text)]
    steps, seen = [], set()
    for c in todo:  # a command that several pages show runs once
        text = REDUCED[c.text][0] if c.kind == "reduced" else c.text
        if text not in seen:
            seen.add(text)
            steps.append((c, text))
    if not only:
        smoke = "python -m jaxcal.bench --quick --out bench-quick"
        steps.append((Command("(every benchmark)", 0, smoke, "bench"), smoke))
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    failed, start = [], time.time()
    for c, text in steps:
        text = text.replace("SESSION", "logs/cal40")
        print(f"--- {c.page}:{c.line}: {text}", flush=True)
        t = time.time()
        try:
            proc = subprocess.run(text, shell=True, cwd=work, env=env, timeout=timeout)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
        print(f"--- rc {rc} in {time.time() - t:.0f} s", flush=True)
        if rc != 0:
            failed.append(f"{c} (rc {rc})")
    print(f"{len(steps) - len(failed)} of {len(steps)} commands ran in {time.time() - start:.0f} s")
    for f in failed:
        print(f"FAILED {f}", file=sys.stderr)
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python scripts/doc_commands.py", description=__doc__)
    sub = ap.add_subparsers(dest="what", required=True)
    sub.add_parser("list", help="each command, its page and its kind")
    sub.add_parser("check", help="each jaxcal / python command parses")
    r = sub.add_parser("run", help="run them in a scratch folder (CI)")
    r.add_argument("--out", type=Path, required=True, help="the scratch folder")
    r.add_argument("--only", help="a regular expression: only the commands it matches")
    r.add_argument("--timeout", type=int, default=1800, help="per command [s]")
    args = ap.parse_args(argv)
    if args.what == "list":
        for kind in KINDS:
            for c in commands():
                if c.kind == kind:
                    print(f"{kind:9s} {c}")
        return 0
    if args.what == "check":
        bad = [(c, e) for c in commands() if (e := parse_error(c.text)) is not None]
        for c, e in bad:
            print(f"{c}: {e}", file=sys.stderr)
        return 1 if bad else 0
    return run(args.out.resolve(), args.only, args.timeout)


if __name__ == "__main__":
    sys.exit(main())

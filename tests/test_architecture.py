"""The package's shape: layers import downward only, few function-local imports of jaxcal (each
with its reason), no module above 400 lines, no module using another package's private names.
Each checker is tested on a planted violation."""

import ast
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxcal"

#: Top to bottom. A module may import its own layer and any lower one, never a higher one.
LAYERS = (
    ("cli", "experiments", "bench", "__main__"),
    ("runs",),
    ("recording",),
    ("models", "refine", "fleet"),
    ("calib",),
    ("backends",),
    ("kinematics", "robot", "modelio", "data"),
    ("geometry",),
    ("errors", "_xla", "_lazy", "_cache", "paths", "_version", "fileio"),
)
MAX_LINES = 400
MAX_LOCAL_IMPORTS = 5


def layer_of(name: str) -> int | None:
    """Layer index of a top-level package or module name of jaxcal (None: not in any layer)."""
    for i, names in enumerate(LAYERS):
        if name in names:
            return i
    return None


@dataclass
class Report:
    upward: list[str] = field(default_factory=list)
    local: list[str] = field(default_factory=list)  # "path:line module  # reason"
    unexplained_local: list[str] = field(default_factory=list)
    big: list[str] = field(default_factory=list)
    unknown: set[str] = field(default_factory=set)


def _imported(node) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        if node.module == "jaxcal":  # from jaxcal import kinematics, ...
            return [f"jaxcal.{a.name}" for a in node.names]
        return [node.module]
    return []


def check(package: Path) -> Report:
    report = Report()
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package)
        head = rel.parts[0].removesuffix(".py")
        face = rel.parts == ("__init__.py",)
        mine = None if face else layer_of(head)
        if not face and mine is None:
            report.unknown.add(head)
            continue
        src = path.read_text()
        lines = src.splitlines()
        if len(lines) > MAX_LINES:
            report.big.append(f"{rel} {len(lines)}")
        tree = ast.parse(src)
        inner = {
            id(n)
            for fn in ast.walk(tree)
            if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef)
            for n in ast.walk(fn)
        }
        for node in ast.walk(tree):
            for mod in _imported(node):
                if mod != "jaxcal" and not mod.startswith("jaxcal."):
                    continue
                parts = mod.split(".")[1:]
                where = f"{rel}:{node.lineno} {mod}"
                if id(node) in inner:
                    report.local.append(where)
                    # the reason: a comment on the import's line or the line above it
                    near = lines[node.lineno - 1] + (
                        lines[node.lineno - 2] if node.lineno > 1 else ""
                    )
                    if "#" not in near:
                        report.unexplained_local.append(where)
                if not parts:
                    continue  # `import jaxcal`: the package face
                other = layer_of(parts[0])
                if other is None:
                    if parts[0] != "__init__":
                        report.unknown.add(parts[0])
                    continue
                if mine is not None and other < mine:
                    report.upward.append(f"{where} (layer {mine} imports layer {other})")
    return report


def test_layers_import_downward_only():
    r = check(PACKAGE)
    assert not r.unknown, f"packages in no layer (add them to LAYERS): {sorted(r.unknown)}"
    assert not r.upward, "upward imports:\n" + "\n".join(r.upward)


def test_few_function_local_imports_each_with_its_reason():
    r = check(PACKAGE)
    assert len(r.local) <= MAX_LOCAL_IMPORTS, "\n".join(r.local)
    assert not r.unexplained_local, "local imports without a reason:\n" + "\n".join(
        r.unexplained_local
    )


def test_no_module_above_the_size_limit():
    assert not check(PACKAGE).big


def planted_copy(tmp_path: Path, module: str, planted: str) -> Path:
    """A copy of the package with ``planted`` appended to ``module``."""
    copy = tmp_path / "jaxcal"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    target = copy / module
    target.write_text(target.read_text() + "\n" + planted)
    return copy


@pytest.mark.parametrize(
    "module, planted",
    [
        ("kinematics/fk.py", "from jaxcal.models.m1 import M1\n"),
        ("calib/journal.py", "import jaxcal.experiments.common\n"),
        ("robot/model.py", "from jaxcal import backends\n"),
    ],
)
def test_the_checker_finds_a_planted_upward_import(tmp_path, module, planted):
    copy = planted_copy(tmp_path, module, "")
    before = set(check(copy).upward)
    target = copy / module
    target.write_text(target.read_text() + "\n" + planted)
    new = set(check(copy).upward) - before
    assert len(new) == 1 and next(iter(new)).startswith(module), new


def _package(package: Path, path: Path) -> str:
    """The top-level package of ``path`` (a module directly in ``package``: the root, ``""``)."""
    rel = path.relative_to(package)
    return rel.parts[0] if len(rel.parts) > 1 else ""


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_reach_ins(package: Path) -> list[str]:
    """Uses of a private name (``_x``) that another top-level package defines: imported from it
    (``from jaxcal.runs.collect import _x``), or an attribute (``obj._x``, not on ``self`` or
    ``cls``) that only other packages define (a method, a class, or ``self._x = ...``). The
    root's own private modules (``jaxcal._cache``) serve every package."""
    trees = {p: ast.parse(p.read_text()) for p in sorted(package.rglob("*.py"))}
    owners: dict[str, set[str]] = {}
    for path, tree in trees.items():
        for node in ast.walk(tree):
            names = []
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names = [node.name]
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
                    names = [node.attr]
            for name in filter(_private, names):
                owners.setdefault(name, set()).add(_package(package, path))
    found = []
    for path, tree in trees.items():
        mine, rel = _package(package, path), path.relative_to(package)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jaxcal."):
                theirs = node.module.split(".")[1]
                if theirs != mine and not _private(theirs):
                    for a in filter(lambda a: _private(a.name), node.names):
                        found.append(f"{rel}:{node.lineno} imports {node.module}.{a.name}")
            elif isinstance(node, ast.Attribute) and _private(node.attr):
                on_self = isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")
                where = owners.get(node.attr, set())
                if not on_self and where and mine not in where:
                    found.append(f"{rel}:{node.lineno} uses {ast.unparse(node)} of {sorted(where)}")
    return found


def test_no_module_uses_another_packages_private_names():
    assert not private_reach_ins(PACKAGE), "\n".join(private_reach_ins(PACKAGE))


@pytest.mark.parametrize(
    "module, planted",
    [
        ("fleet/fit.py", "from jaxcal.refine.solve import _FITS\n"),
        ("runs/active.py", "def _peek(cal):\n    return cal._mj_data\n"),
    ],
)
def test_the_checker_finds_a_planted_private_reach_in(tmp_path, module, planted):
    found = private_reach_ins(planted_copy(tmp_path, module, planted))
    assert len(found) == 1 and found[0].startswith(module), found


#: the packages whose modules are entry points: they may switch float64 on for the process
ENTRY_POINTS = ("cli", "experiments", "bench")


def float64_switches(package: Path) -> list[str]:
    """Calls that set ``jax_enable_x64`` (``jax.config.update("jax_enable_x64", ...)``) outside
    the entry points: library code checks (``jaxcal.errors.require_float64``), never sets."""
    found = []
    for path in sorted(package.rglob("*.py")):
        if _package(package, path) in ENTRY_POINTS:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "update"
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and node.args[0].value == "jax_enable_x64"
            ):
                found.append(f"{path.relative_to(package)}:{node.lineno}")
    return found


def test_only_entry_points_switch_float64_on():
    assert not float64_switches(PACKAGE), float64_switches(PACKAGE)


def test_the_checker_finds_a_planted_float64_switch(tmp_path):
    planted = '\ndef _x():\n    jax.config.update("jax_enable_x64", True)\n'
    found = float64_switches(planted_copy(tmp_path, "runs/refine_job.py", planted))
    assert len(found) == 1 and found[0].startswith("runs/refine_job.py"), found


#: ``# fmt: skip`` markers the package may hold (each with its reason on the line above)
MAX_FMT_SKIPS = 5


def test_few_format_exemptions():
    """Modules are split by concept when they grow, never squeezed past the formatter."""
    marks = [
        f"{path.relative_to(PACKAGE)}:{i}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for i, line in enumerate(path.read_text().splitlines(), 1)
        if "fmt: skip" in line
    ]
    assert len(marks) <= MAX_FMT_SKIPS, marks


#: the file names of a run folder, which only ``runs/folder.py`` spells out
RUN_FOLDER_FILES = ("run.json", "journal.jsonl", "dataset.parquet", "recording.rrd", "summary.json")
#: modules that name a file of the same name in another kind of folder, and why
OTHER_FOLDERS = {"bench/suite.py": "the benchmark suite's summary of its records"}


def run_folder_names(package: Path) -> list[str]:
    """String constants that are a run folder's file name, outside ``runs/folder.py``."""
    found = []
    for path in sorted(package.rglob("*.py")):
        rel = str(path.relative_to(package))
        if rel in ("runs/folder.py", *OTHER_FOLDERS):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value in RUN_FOLDER_FILES:
                found.append(f"{rel}:{node.lineno} {node.value}")
    return found


def test_run_folder_file_names_live_in_one_module():
    assert not run_folder_names(PACKAGE), run_folder_names(PACKAGE)


def test_the_checker_finds_a_planted_run_folder_name(tmp_path):
    found = run_folder_names(
        planted_copy(tmp_path, "runs/refine_job.py", '\nSAVED = "dataset.parquet"\n')
    )
    assert len(found) == 1 and found[0].startswith("runs/refine_job.py"), found


def may_import_line(package: str) -> str:
    """The line a package's ``__init__`` docstring gives for what it may import: its own layer's
    other packages and every lower layer's (public names; the root's private modules serve all)."""
    mine = layer_of(package)
    names = [
        n
        for i, layer in enumerate(LAYERS)
        if i >= mine
        for n in layer
        if n != package and not n.startswith("_")
    ]
    return "May import (tests/test_architecture.py): " + ", ".join(names) + "."


def test_each_package_says_what_it_may_import():
    """A maintainer reads a package's place in the layers in its own docstring."""
    wrong = {}
    for init in sorted(PACKAGE.glob("*/__init__.py")):
        package = init.parent.name
        doc = " ".join((ast.get_docstring(ast.parse(init.read_text())) or "").split())
        if may_import_line(package) not in doc:
            wrong[package] = may_import_line(package)
    assert not wrong, wrong

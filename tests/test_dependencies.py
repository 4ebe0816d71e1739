"""Every third-party module that jaxcal or its tests import is provided by a distribution that
pyproject.toml declares: the package's code by ``dependencies`` (or an extra for optional parts),
the tests by ``dependencies`` plus the ``dev`` extra that the README's install step installs. A
package that happens to be on the developer's machine (installed by hand, or pulled in by another
package) cannot hide a missing declaration: a fresh machine installs only what is declared."""

import ast
import importlib.metadata as md
import re
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _norm(name: str) -> str:
    """A distribution name as PEP 503 compares them."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(spec: str) -> str:
    return _norm(re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", spec).group(1))


def declared() -> dict[str, set[str]]:
    """'' -> the runtime dependencies; each extra's name -> its requirements (names only)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    out = {"": {_requirement_name(s) for s in project["dependencies"]}}
    for extra, specs in project.get("optional-dependencies", {}).items():
        out[extra] = {_requirement_name(s) for s in specs}
    return out


def imported_modules(paths) -> dict[str, list[str]]:
    """Top-level module name -> 'file:line' of every absolute import of it, function-local
    imports included."""
    found: dict[str, list[str]] = {}
    for path in paths:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
                where = f"{shown}:{node.lineno}"
                found.setdefault(name.split(".")[0], []).append(where)
    return found


def undeclared(modules: dict[str, list[str]], allowed: set[str], local: set[str]) -> list[str]:
    """The third-party modules not provided by an ``allowed`` distribution, each with where it is
    imported and the distribution that provides it here (if any)."""
    providers = md.packages_distributions()
    out = []
    for module, where in sorted(modules.items()):
        if module in sys.stdlib_module_names or module in local or module == "__future__":
            continue
        dists = {_norm(d) for d in providers.get(module, [])} or {_norm(module)}
        if not dists & allowed:
            out.append(f"{module} (from {sorted(dists)}; imported at {where[0]})")
    return out


def test_the_package_imports_only_what_it_declares():
    deps = declared()
    allowed = set().union(*(v for k, v in deps.items() if k != "dev"))
    modules = imported_modules(sorted((ROOT / "jaxcal").rglob("*.py")))
    assert "jax" in modules and "mujoco" in modules  # the walk saw the package
    assert undeclared(modules, allowed, {"jaxcal"}) == []


def test_the_tests_import_only_what_the_install_step_installs():
    deps = declared()
    allowed = deps[""] | deps["dev"]
    tests = sorted((ROOT / "tests").rglob("*.py"))
    folders = {p.name for p in (ROOT / "tests").iterdir() if p.is_dir()}  # tests/support, ...
    local = {p.stem for p in tests} | folders | {"jaxcal"}
    modules = imported_modules(tests)
    assert "pytest" in modules and "hypothesis" in modules  # the walk saw the tests
    assert undeclared(modules, allowed, local) == []


def test_the_install_step_installs_the_dev_extra():
    """The README's install command is scripts/install.sh; it installs the extra the test
    check above allows (and CI runs the same script into a fresh virtual environment)."""
    script = (ROOT / "scripts" / "install.sh").read_text()
    assert re.search(r'extras="dev"', script) and 'pip install -q -e ".[${extras}]"' in script
    readme = (ROOT / "README.md").read_text()
    assert "bash scripts/install.sh" in readme
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python3 -m venv" in ci and "bash scripts/install.sh" in ci and "pip check" in ci


@pytest.mark.parametrize(
    "source, missing",
    [
        ("import hypothesis\n", "hypothesis"),
        ("def f():\n    from totally_unknown_pkg.sub import x\n", "totally_unknown_pkg"),
    ],
)
def test_the_checker_sees_an_undeclared_import(tmp_path, source, missing):
    """The check can fail: an import that no allowed distribution provides is named, also when
    it sits inside a function; stdlib and local modules are not."""
    path = tmp_path / "test_planted.py"
    path.write_text(source + "import os\nimport conftest\n")
    modules = imported_modules([path])
    found = undeclared(modules, {"numpy"}, {"conftest"})
    assert len(found) == 1 and found[0].startswith(missing), found

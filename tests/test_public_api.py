"""The public surface imports and is what the user documentation shows: every ``jaxcal`` name
that the README's and docs/'s Python blocks and inline code use exists, and the tour's first
block runs as written."""

import ast
import importlib
import re
from pathlib import Path

import numpy as np
import pytest

import jaxcal

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: the user documentation: the README, then docs/ (the tour first: its first block is run)
DOCS = [
    README,
    ROOT / "docs" / "tour.md",
    *sorted(set((ROOT / "docs").glob("*.md")) - {ROOT / "docs" / "tour.md"}),
]


def _text() -> str:
    return "\n".join(p.read_text() for p in DOCS)


def _python_blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", _text(), flags=re.S | re.M)


def _dotted(node) -> str | None:
    """``a.b.c`` of an attribute chain on a plain name, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    return ".".join([node.id, *reversed(parts)]) if isinstance(node, ast.Name) else None


def _readme_names() -> set[str]:
    """The dotted ``jaxcal...`` names of the README: imported or used in its Python blocks
    (``from jaxcal.x import Y`` gives ``jaxcal.x.Y``), and written in its inline code."""
    names = set()
    for code in _python_blocks():
        for node in ast.walk(ast.parse(code)):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jaxcal"):
                names |= {f"{node.module}.{a.name}" for a in node.names}
            elif isinstance(node, ast.Import):
                names |= {a.name for a in node.names if a.name.split(".")[0] == "jaxcal"}
            elif isinstance(node, ast.Attribute) and (_dotted(node) or "").startswith("jaxcal."):
                names.add(_dotted(node))
    return names | set(re.findall(r"`(jaxcal(?:\.\w+)+)", _text()))


def _resolve(name: str):
    """The object ``name`` names: its longest importable module prefix, then attributes."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        module = ".".join(parts[:i])
        try:
            obj = importlib.import_module(module)
            break
        except ModuleNotFoundError as exc:
            if exc.name is None or not module.startswith(exc.name):
                raise  # the module exists but needs something missing
    for attr in parts[i:]:
        obj = getattr(obj, attr)
    return obj


def test_public_names():
    for name in (
        "ForwardKinematics",
        "IKSolver",
        "IKOptions",
        "IKResult",
        "KinematicParams",
        "RobotModel",
        "load_nico",
        "JaxcalError",
        "NameNotFoundError",
        "ShapeError",
        "InvalidValueError",
        "ModelError",
    ):
        assert hasattr(jaxcal, name), name
    assert jaxcal.__version__


def test_error_hierarchy():
    for cls in (
        jaxcal.NameNotFoundError,
        jaxcal.ShapeError,
        jaxcal.InvalidValueError,
        jaxcal.ModelError,
    ):
        assert issubclass(cls, jaxcal.JaxcalError)
    err = jaxcal.NameNotFoundError("joint", "elbow", ["b", "a"])
    assert str(err) == "unknown joint 'elbow'. Available joint names: ['a', 'b']"
    assert isinstance(err, KeyError)


def test_pure_layers_do_not_import_hardware_or_rerun():
    import subprocess
    import sys

    code = (
        "import sys, jaxcal, jaxcal.kinematics, jaxcal.modelio, jaxcal.geometry, jaxcal.data;"
        "bad=[m for m in ('rerun','evdev','dynamixel_sdk') if m in sys.modules];"
        "print(bad)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stderr


OLD_PATHS = (
    "jaxcal.calib.screen",
    "jaxcal.calib.heights",
    "jaxcal.calib.dataset",
    "jaxcal.backends.evdev_screen",
)


@pytest.mark.parametrize("old", OLD_PATHS)
def test_the_old_import_paths_are_gone(old):
    """The screen frame and height grid live in jaxcal.geometry, the dataset in jaxcal.data, the
    evdev screen in jaxcal.backends.evdev: one path each (0.1.0 keeps no aliases)."""
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(old)


def test_every_jaxcal_name_in_the_readme_exists():
    names = _readme_names()
    # what the README's blocks show (a sample, so that the extraction itself is tested)
    assert {"jaxcal.load_nico", "jaxcal.IKSolver", "jaxcal.load_predictor"} <= names
    assert {"jaxcal.fleet.fit_fleet", "jaxcal.backends.twin.make_twin"} <= names
    assert len(_python_blocks()) >= 5 and len(names) >= 25
    missing = []
    for name in sorted(names):
        try:
            _resolve(name)
        except (ImportError, AttributeError) as exc:
            missing.append(f"{name}: {type(exc).__name__}: {exc}")
    assert not missing, missing


def test_the_readmes_first_python_block_runs_as_written():
    """The tour's first block, run as a user would paste it; what its comments promise."""
    ns: dict = {}
    exec(compile(_python_blocks()[0], f"{DOCS[1]}: the first python block", "exec"), ns)
    fk, res = ns["fk"], ns["res"]
    assert isinstance(fk, jaxcal.ForwardKinematics) and fk.method == "chain"
    assert np.shape(ns["p"]) == (3,) and np.shape(ns["J"]) == (100, 3, 6)
    # the last line: the home posture's fingertip through the nominal parameters, i.e. none
    home = ns["arm"].keyframe("home")
    np.testing.assert_allclose(ns["p"], fk.position(home), rtol=0, atol=1e-12)
    assert res.q.shape == (1, 6) and bool(res.converged[0])
    np.testing.assert_allclose(fk.position(res.q[0]), [0.35, -0.1, 0.07], atol=1e-5)

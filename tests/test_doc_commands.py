"""Every command the README and the docs show parses with its real parser, and each is run:
by CI's own steps, by ``scripts/doc_commands.py run`` (a step of ``.ci/run``), or, for the real
robot's, nowhere (each named here)."""

import importlib.util
import re
import sys
from pathlib import Path

import pytest

from jaxcal.paths import REPO_ROOT, shared_dir

SCRIPT = REPO_ROOT / "scripts" / "doc_commands.py"


@pytest.fixture(scope="module")
def docs():
    spec = importlib.util.spec_from_file_location("doc_commands", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up
    spec.loader.exec_module(module)
    return module


def test_every_jaxcal_and_python_command_of_the_docs_parses(docs):
    found = docs.commands()
    assert len(found) > 50  # the blocks were found
    bad = [f"{c}: {e}" for c in found if (e := docs.parse_error(c.text)) is not None]
    assert not bad, "\n".join(bad)


def test_a_command_that_does_not_parse_is_found(docs):
    assert docs.parse_error("jaxcal calibrate --backend twin --strategy sprad") is not None
    assert "exits 2" in docs.parse_error("python -m jaxcal.experiments.m3 --seed x")
    assert docs.parse_error("python scripts/sweep_profiles.py --seeds 1-2 --colour") is not None
    assert docs.parse_error("python -m jaxcal.bench refine --touches 24") is None


def test_continuations_options_and_alternatives_become_commands(docs):
    block = "a --x 1 \\\n  --y 2   # a comment\n# a line of comment\nb [--z Z] && c\n"
    assert list(docs._lines(block, 10)) == [(10, "a --x 1 --y 2"), (13, "b [--z Z] && c")]
    assert docs._expand("b [--z Z] [--w 1 2]") == ["b"]
    assert docs._expand("python -m jaxcal.experiments.m1|m2 --seed 3") == [
        "python -m jaxcal.experiments.m1 --seed 3",
        "python -m jaxcal.experiments.m2 --seed 3",
    ]


def test_each_command_is_run_somewhere_and_the_ones_that_are_not_are_the_real_robots(docs):
    found = docs.commands()
    assert {c.kind for c in found} <= set(docs.KINDS)
    ci = (REPO_ROOT / ".ci" / "run").read_text()
    for step in ("python3 -m venv", "bash scripts/install.sh", "python3 -m pytest -q"):
        assert step in ci, step  # the README's own commands are CI's
    assert "scripts/doc_commands.py run" in ci
    assert "python -m jaxcal.bench --quick" in SCRIPT.read_text()  # the benchmarks' smoke forms
    hardware = {c.text.split()[0] + " " + c.page for c in found if c.kind == "hardware"}
    assert hardware == {
        "jaxcal docs/tour.md",
        "jaxcal docs/real_robot.md",
        "ls docs/real_robot.md",
        "python3 docs/real_robot.md",
        "sudo docs/real_robot.md",
        "echo docs/real_robot.md",
    }
    for c in found:
        if c.kind == "hardware" and c.text.startswith("jaxcal"):
            assert "dynamixel" in c.text or "runs/nico-" in c.text, c  # the real arm's run


def test_the_files_the_commands_read_exist(docs):
    for c in docs.commands():
        if c.kind not in ("run", "reduced"):
            continue
        for word in c.text.split():
            if word.startswith("../shared/"):
                assert (shared_dir() / word.removeprefix("../shared/")).exists(), c
            elif re.fullmatch(r"(scripts|experiments|docs)/\S+\.\w+", word):
                assert (REPO_ROOT / word).exists(), c
    assert Path(REPO_ROOT / "docs" / "examples" / "my_arm.xml").is_file()  # my_arm.xml's copy

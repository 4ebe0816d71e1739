"""The commands' --help speaks to users: what each does and examples, and every example is a
command line the parser takes."""

import re
import shlex

import pytest

from jaxcal.cli import build_parser
from jaxcal.cli.help_text import COMMANDS, OVERVIEW


def _examples() -> list[str]:
    lines = [e for _, examples in COMMANDS.values() for e in examples]
    return lines + [ln.strip() for ln in OVERVIEW.splitlines() if ln.startswith("  jaxcal ")]


@pytest.mark.parametrize("line", _examples())
def test_every_example_parses(line):
    argv = shlex.split(line)
    assert argv[0] == "jaxcal"
    args = build_parser().parse_args(argv[1:])
    assert hasattr(args, "func")


def test_each_command_has_its_text_and_examples(capsys):
    for command in COMMANDS:
        with pytest.raises(SystemExit):
            build_parser().parse_args([*command.split(), "--help"])
        out = capsys.readouterr().out
        assert "examples:\n  jaxcal " + command in out, command
        # the description, not a developer's note
        assert COMMANDS[command][0].split()[0] in out
    with pytest.raises(SystemExit):
        build_parser().parse_args(["calibrate", "--help"])
    out = capsys.readouterr().out
    assert re.search(r"--backend twin", out) and re.search(r"--backend dynamixel --port", out)

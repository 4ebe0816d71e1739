"""Command-line options that several commands share (the ``jaxcal`` subcommands, the
experiments, the benchmarks), defined once. JAX-free: ``--help`` stays fast."""

from __future__ import annotations

import argparse

#: ``--profile``'s help where the twin is the backend
PROFILE_HELP = "twin profile TOML (default: the fitted default profile)"
#: ``--robot``'s help where the data record their robot
ROBOT_OF_DATA = (
    "the arm the data must be of: a robot description's name (jaxcal robots) or its .toml "
    "path; refused when the data record another (default: the robot they record)"
)


def add_profile(ap: argparse.ArgumentParser, help: str = PROFILE_HELP) -> None:
    """``--profile TOML``: the twin's profile (default: None, the fitted default profile)."""
    ap.add_argument("--profile", metavar="TOML", help=help)


def add_robot(ap: argparse.ArgumentParser, help: str | None = None) -> None:
    """``--robot NAME|PATH``: the arm (a shipped description's name, ``jaxcal robots``, or a
    description's path); default None: ``nico-right``, or what the data record."""
    ap.add_argument(
        "--robot",
        metavar="NAME|PATH",
        help=help
        or "the arm: a robot description's name (jaxcal robots) or its .toml path "
        "(default: nico-right)",
    )


def add_seed(ap: argparse.ArgumentParser, default: int | None = 0, help: str | None = None):
    """``--seed N``: an integer seed (what it seeds: ``help``)."""
    ap.add_argument("--seed", type=int, default=default, help=help)


def option_names(ap: argparse.ArgumentParser) -> set[str]:
    """The destinations of ``ap``'s options (what a settings file may set): the parser's
    namespace with every default, no command line."""
    return set(vars(ap.parse_args([])))

"""jaxcal: touchscreen calibration of robot arms with differentiable kinematics.

jaxcal convert model.urdf -o model.xml     URDF -> MJCF keeping fixed end-effector frames
jaxcal lint model.urdf|model.xml           report what breaks MuJoCo or calibration
jaxcal robots                              the robot descriptions that come with jaxcal
jaxcal twin serve [--protocol 2]           the twin as hardware: a Dynamixel bus + touch events
jaxcal calibrate --backend twin --out DIR  the calibration procedure into a run folder
jaxcal train --model m3 --data PATH --out MODEL.eqx   train a model on recorded touches
jaxcal relocate --model M.eqx --data SESSION --out M2.eqx   the model for a moved screen
jaxcal refine --data PATH --out DIR        identify the arm and the screen from the touches

May import (tests/test_architecture.py): experiments, bench, runs, recording, models, refine,
fleet, calib, backends, kinematics, robot, modelio, data, geometry, errors, paths, fileio."""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys
import textwrap

from jaxcal._cache import ENV as CACHE_ENV
from jaxcal._cache import use_compilation_cache
from jaxcal._version import __version__
from jaxcal.cli.help_text import COMMANDS, OVERVIEW, epilog
from jaxcal.cli.options import PROFILE_HELP, ROBOT_OF_DATA, add_profile, add_robot, add_seed
from jaxcal.errors import HardwareError, run_command
from jaxcal.refine.groups import ALIASES, GROUPS


def _command(sub, name: str, help: str, key: str | None = None) -> argparse.ArgumentParser:
    """A subcommand whose --help says what it does and shows examples (``help_text``)."""
    text, _ = COMMANDS[key or name]
    return sub.add_parser(
        name,
        help=help,
        description=textwrap.fill(text, 88),
        epilog=epilog(key or name),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxcal",
        description=OVERVIEW,
        epilog="Each command's --help shows examples. Compiled XLA programs are kept in "
        f"$XDG_CACHE_HOME/jaxcal/xla (~/.cache/jaxcal/xla) for the next run; {CACHE_ENV}=off "
        f"turns that off, {CACHE_ENV}=DIR moves it.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"jaxcal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    conv = _command(sub, "convert", "convert a URDF to MJCF (fixed frames kept as sites)")
    conv.add_argument("model", help="input .urdf")
    conv.add_argument("-o", "--output", help="output .xml (default: beside the input)")
    conv.add_argument("--mesh-dir", help="extra folder to resolve mesh files in")
    conv.add_argument("--min-mass", type=float, default=1e-6, help="mass floor [kg]")
    conv.add_argument("--min-inertia", type=float, default=1e-10, help="inertia floor [kg m^2]")
    conv.add_argument("--no-sites", action="store_true", help="keep frame links as bodies only")
    conv.set_defaults(func="model_commands:cmd_convert")

    lint = _command(sub, "lint", "check a URDF or MJCF model")
    lint.add_argument("model", help=".urdf or .xml file")
    lint.add_argument("--strict", action="store_true", help="exit 1 on warnings too")
    lint.set_defaults(func="model_commands:cmd_lint")

    robots = _command(sub, "robots", "list the robot descriptions that come with jaxcal")
    robots.set_defaults(func="model_commands:cmd_robots")

    robot = sub.add_parser("robot", help="robot descriptions: write one for your own arm")
    robot_sub = robot.add_subparsers(dest="robot_command", metavar="ROBOT_COMMAND", required=True)
    init = _command(
        robot_sub,
        "init",
        "write a robot description for an arm from its MJCF or URDF",
        key="robot init",
    )
    init.add_argument("model", help="the arm's .xml (MJCF) or .urdf")
    init.add_argument(
        "--tip",
        required=True,
        metavar="BODY:X,Y,Z",
        help="the touching point: a body of the model and the offset in its frame [m]",
    )
    init.add_argument(
        "--tip-axis",
        metavar="X,Y,Z",
        help="the direction the tip points along, in BODY's frame (a stylus): it touches "
        "pointing down (default: any posture that keeps the tip lowest)",
    )
    init.add_argument("--out", required=True, metavar="DIR", help="folder for the description")
    init.add_argument("--name", help="the robot's name (default: from the model's file name)")
    init.add_argument("--force", action="store_true", help="overwrite DIR/NAME.toml")
    init.set_defaults(func="model_commands:cmd_robot_init")

    twin = sub.add_parser("twin", help="an arm's digital twin (default: NICO's right arm)")
    twin_sub = twin.add_subparsers(dest="twin_command", metavar="TWIN_COMMAND", required=True)
    prof = _command(
        twin_sub, "profile", key="twin profile", help="write a random plausible twin profile (TOML)"
    )
    prof.add_argument("--seed", type=int, default=0)
    add_robot(prof)
    prof.add_argument("--severity", type=float, default=1.0, help="0 = base, 1 = typical, <= 3")
    prof.add_argument(
        "--around",
        choices=("default", "nominal"),
        default="default",
        help="draw around the robot's default profile or its nominal model",
    )
    prof.add_argument("--move-session", type=int, help="draw a screen move from this session on")
    prof.add_argument("-o", "--output", required=True, help="profile TOML to write")
    prof.set_defaults(func="commands:cmd_twin_profile")
    serve = _command(
        twin_sub,
        "serve",
        "serve the twin as hardware: a virtual Dynamixel bus (pty) and a touch event FIFO",
        key="twin serve",
    )
    add_profile(serve)
    add_robot(serve)
    add_seed(serve, None, "noise seed (default: profile's)")
    serve.add_argument(
        "--protocol",
        choices=("1", "2", "1.0", "2.0"),
        help="Dynamixel protocol (default: the robot's)",
    )
    serve.add_argument("--dir", help="folder for the touch FIFO and header (default: temporary)")
    serve.add_argument(
        "--time",
        choices=("wall", "packet", "move"),
        default="wall",
        help="simulated clock: wall time, per packet, or whole moves per goal",
    )
    serve.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="simulated seconds per wall second (--time wall)",
    )
    serve.add_argument(
        "--dt-per-packet",
        type=float,
        default=0.005,
        help="simulated seconds per packet (--time packet)",
    )
    serve.set_defaults(func="commands:cmd_twin_serve")

    cal = _command(sub, "calibrate", "run the calibration procedure (steps 1-5)")
    cal.add_argument("--backend", choices=("twin", "dynamixel"), default="twin")
    cal.add_argument("--out", required=True, help="run folder")
    add_robot(cal)
    add_profile(cal, "twin: " + PROFILE_HELP)
    add_seed(cal, None, "twin: noise seed (default: profile's)")
    cal.add_argument("--port", help="dynamixel: serial device, e.g. /dev/ttyUSB0")
    cal.add_argument(
        "--config", help="dynamixel: NICO motor-config JSON (default: the robot's servo table)"
    )
    cal.add_argument("--touch", help="dynamixel: touchscreen event device /dev/input/eventN")
    cal.add_argument("--resume", action="store_true", help="continue the run in --out")
    cal.add_argument("--duration", type=float, default=2.0, help="move duration [s] (default 2)")
    cal.add_argument(
        "--grid",
        type=int,
        nargs=2,
        metavar=("NX", "NY"),
        help="height grid nodes along x and y (default: the robot's, NICO's 4 9)",
    )
    cal.add_argument(
        "--lines",
        type=int,
        nargs=7,
        default=(11, 11, 18, 18, 12, 12, 12),
        metavar="N",
        help="points on the 2 diagonals, 2 horizontals, 3 verticals",
    )
    cal.add_argument("--random-per-quadrant", type=int, default=30)
    cal.add_argument("--edge", type=int, default=0, help="edge targets (default 0)")
    cal.add_argument("--targets-seed", type=int, default=0, help="seed of the random targets")
    cal.add_argument("--session", type=int, help="twin: the session of its screen moves (1)")
    cal.add_argument("--check-every", type=int, default=0, help="touches per screen check (0: off)")
    cal.add_argument("--check-mm", type=float, default=5.0, help="stop: check %(default)s+ mm off")
    cal.add_argument(
        "--ik",
        help="the IK the touches are aimed with: posture (default: its posture follows the "
        "target continuously), starts (the earlier solver), or posture+starts (posture, and "
        "the earlier solver's answer where posture does not reach: try it where the search "
        "for a reference point finds no touch)",
    )
    cal.add_argument(
        "--strategy",
        choices=("paper", "spread", "active"),
        default="paper",
        help="paper (default: heights, lines, random, aimed by M1); for jaxcal refine: spread "
        "(--budget targets spread out) or active (each next target where a refit learns most)",
    )
    cal.add_argument("--budget", type=int, help="spread / active: the number of touches")
    cal.add_argument("--seed-touches", type=int, default=8, help="active: spread ones first")
    cal.add_argument(
        "--stop-mm", type=float, help="active: stop once the predicted 95 %% error is under MM"
    )
    cal.set_defaults(func="commands:cmd_calibrate")

    tr = _command(sub, "train", "train M1, M2, M3 or M4 on recorded touches")
    tr.add_argument(
        "--model",
        required=True,
        choices=("m1", "m2", "m3", "m4"),
        help="m4: the refined arm and screen plus a learned residual (needs joint read-backs)",
    )
    tr.add_argument(
        "--data",
        required=True,
        help="a run folder of jaxcal calibrate, a jaxcal dataset (.parquet) or a NICO-format "
        "folder (.../2seconds)",
    )
    tr.add_argument("--out", required=True, help="model file to write (NAME.eqx)")
    tr.add_argument("--seed", type=int, default=0)
    add_robot(tr, ROBOT_OF_DATA)
    tr.set_defaults(func="commands:cmd_train")

    rel = _command(sub, "relocate", "a model for a moved screen, from a few of its touches")
    rel.add_argument("--model", required=True, help="model file (NAME.eqx) to re-locate")
    rel.add_argument("--data", required=True, help="one session: .parquet or a NICO folder")
    rel.add_argument("--out", required=True, help="relocated model file to write (NAME.eqx)")
    rel.add_argument("--touches", metavar="I,J,K", help="rows to fit (default: spread, --count)")
    rel.add_argument(
        "--count",
        type=int,
        default=3,
        metavar="K",
        help="without --touches: the K touches spanning the screen (3: the largest triangle)",
    )
    rel.add_argument(
        "--transform",
        default="rigid",
        help="rigid (turn and shift; default), similarity (and a scale) or affine (and a "
        "stretch, with a prior)",
    )
    rel.add_argument("--height", action="store_true", help="fit the height (needs targets' z)")
    add_robot(rel, ROBOT_OF_DATA)
    rel.set_defaults(func="commands:cmd_relocate")

    ref = _command(sub, "refine", "identify joint offsets, links, fingertip and screen")
    ref.add_argument(
        "--data",
        required=True,
        help="a calibration run folder, a dataset (.parquet) or the nico-2d-calibration folder",
    )
    ref.add_argument("--out", required=True, help="folder for refined.xml, report.json, ...")
    ref.add_argument(
        "--params",
        default="default",
        help=f"groups to fit, comma-separated: {', '.join(ALIASES)} or {', '.join(GROUPS)} "
        "(default: offsets, fingertip, screen, pitch, servo)",
    )
    ref.add_argument("--robust", default="none", choices=("none", "huber", "cauchy"))
    ref.add_argument(
        "--joints",
        default="readback",
        choices=("readback", "goal"),
        help="fit the touches to the read-back joints (default) or to the joint goals alone "
        "(a model to aim with)",
    )
    ref.add_argument("--motor-config", help="a NICO motor-config JSON to write a corrected copy of")
    ref.add_argument("--no-record", action="store_true", help="no Rerun recording")
    add_robot(ref, ROBOT_OF_DATA)
    ref.set_defaults(func="commands:cmd_refine")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    prog = f"jaxcal {args.command}"

    def run() -> int:
        import jax

        # the subcommands' stacks (JAX, MuJoCo) load only here, so that parsing and --help
        # stay fast: each parser names its handler, "MODULE:FUNCTION" of jaxcal.cli
        module, handler = args.func.split(":")
        handle = getattr(importlib.import_module(f"jaxcal.cli.{module}"), handler)
        use_compilation_cache()  # the compiled programs of earlier runs (jaxcal._cache)
        # the procedure's IK, the models and the refinement compute in float64: an entry point
        # switches it on (library functions only check, jaxcal.errors.require_float64)
        jax.config.update("jax_enable_x64", True)
        try:
            return handle(args)
        except HardwareError:
            if hasattr(args, "resume") and args.out:
                print(
                    f"{prog}: the run stopped; {args.out} keeps every touch so far. Fix the "
                    f"cause, then continue with: {resume_command(argv)}",
                    file=sys.stderr,
                )
            raise

    def interrupted() -> str | None:
        if not hasattr(args, "resume"):
            return None
        done = getattr(getattr(args, "progress", None), "last", {}).get("touch")
        where = f"at touch {done[0]}/{done[1]}" if done else "before the first touch"
        return (
            f"{where}; {args.out} keeps every touch so far; continue with: {resume_command(argv)}"
        )

    return run_command(prog, run, interrupted)


def resume_command(argv: list[str]) -> str:
    """The command line that continues a run: the same one, with ``--resume``."""
    args = list(argv) if "--resume" in argv else [*argv, "--resume"]
    return shlex.join(["jaxcal", *args])

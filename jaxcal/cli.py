"""The ``jaxcal`` command line. Subcommands are thin: parse, call the library, print.

jaxcal convert model.urdf -o model.xml     URDF -> MJCF keeping fixed end-effector frames
jaxcal lint model.urdf|model.xml           report what breaks MuJoCo or calibration
jaxcal twin serve [--protocol 2]           the twin as hardware: a Dynamixel bus + touch events
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxcal.errors import JaxcalError


def _convert(args: argparse.Namespace) -> int:
    from jaxcal.modelio import convert_urdf

    out = Path(args.output) if args.output else Path(args.model).with_suffix(".xml")
    if out.resolve() == Path(args.model).resolve():
        raise JaxcalError(f"output {out} would overwrite the input; give -o OUT.xml")
    report = convert_urdf(
        args.model,
        out,
        mesh_dir=args.mesh_dir,
        min_mass=args.min_mass,
        min_inertia=args.min_inertia,
        keep_frames=not args.no_sites,
    )
    print(f"wrote {report.out_path}")
    if report.sites:
        print(f"frames kept as sites: {', '.join(report.sites)}")
    for link, what, old, new in report.bounded:
        print(f"bounded {what} of {link}: {old:g} -> {new:g}")
    for mesh in report.unresolved_meshes:
        print(f"unresolved mesh (skipped): {mesh}")
    for warning in report.warnings:
        print(f"warning: {warning}")
    return 0


def _lint(args: argparse.Namespace) -> int:
    from jaxcal.modelio import lint_model

    findings = lint_model(args.model)
    for f in findings:
        print(f"{f.severity}: [{f.code}] {f.message}")
    errors = sum(f.severity == "error" for f in findings)
    warnings = sum(f.severity == "warning" for f in findings)
    print(f"{args.model}: {errors} error(s), {warnings} warning(s), {len(findings)} finding(s)")
    return 1 if errors or (args.strict and warnings) else 0


def _twin_profile(args: argparse.Namespace) -> int:
    from jaxcal.backends.twin import default_profile, random_profile
    from jaxcal.backends.twin.profile import TwinProfile

    base = TwinProfile.nominal() if args.around == "nominal" else default_profile()
    profile = random_profile(args.seed, args.severity, base=base)
    path = profile.save(args.output)
    print(f"wrote {path} (profile id {profile.id})")
    return 0


def _twin_serve(args: argparse.Namespace) -> int:
    import signal

    from jaxcal.backends.twin.serve import serve_twin

    def _terminate(signum, frame):
        raise KeyboardInterrupt  # clean up (FIFO, files) on SIGTERM too

    signal.signal(signal.SIGTERM, _terminate)
    serve_twin(
        args.profile,
        args.seed,
        float(args.protocol),
        args.dir,
        announce=lambda line: print(line, flush=True),
        time_mode=args.time,
        time_scale=args.time_scale,
        dt_per_packet=args.dt_per_packet,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxcal", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    conv = sub.add_parser("convert", help="convert a URDF to MJCF (fixed frames kept as sites)")
    conv.add_argument("model", help="input .urdf")
    conv.add_argument("-o", "--output", help="output .xml (default: beside the input)")
    conv.add_argument("--mesh-dir", help="extra folder to resolve mesh files in")
    conv.add_argument("--min-mass", type=float, default=1e-6, help="mass floor [kg]")
    conv.add_argument("--min-inertia", type=float, default=1e-10, help="inertia floor [kg m^2]")
    conv.add_argument("--no-sites", action="store_true", help="keep frame links as bodies only")
    conv.set_defaults(func=_convert)

    lint = sub.add_parser("lint", help="check a URDF or MJCF model")
    lint.add_argument("model", help=".urdf or .xml file")
    lint.add_argument("--strict", action="store_true", help="exit 1 on warnings too")
    lint.set_defaults(func=_lint)

    twin = sub.add_parser("twin", help="the NICO digital twin")
    twin_sub = twin.add_subparsers(dest="twin_command", metavar="TWIN_COMMAND", required=True)
    prof = twin_sub.add_parser("profile", help="write a random plausible twin profile (TOML)")
    prof.add_argument("--seed", type=int, default=0)
    prof.add_argument("--severity", type=float, default=1.0, help="0 = base, 1 = typical, <= 3")
    prof.add_argument(
        "--around",
        choices=("default", "nominal"),
        default="default",
        help="draw around the default (fitted) profile or the nominal MJCF",
    )
    prof.add_argument("-o", "--output", required=True, help="profile TOML to write")
    prof.set_defaults(func=_twin_profile)
    serve = twin_sub.add_parser(
        "serve",
        help="serve the twin as hardware: a virtual Dynamixel bus (pty) and a touch event FIFO",
    )
    serve.add_argument("--profile", help="profile TOML (default: the fitted default profile)")
    serve.add_argument("--seed", type=int, default=None, help="noise seed (default: profile's)")
    serve.add_argument(
        "--protocol", choices=("1", "2", "1.0", "2.0"), default="1", help="Dynamixel protocol"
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
    serve.set_defaults(func=_twin_serve)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except JaxcalError as exc:
        print(f"jaxcal {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

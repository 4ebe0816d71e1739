"""The ``jaxcal`` command line. Subcommands are thin: parse, call the library, print.

jaxcal convert model.urdf -o model.xml     URDF -> MJCF keeping fixed end-effector frames
jaxcal lint model.urdf|model.xml           report what breaks MuJoCo or calibration
jaxcal twin serve [--protocol 2]           the twin as hardware: a Dynamixel bus + touch events
jaxcal calibrate --backend twin --out DIR  the calibration procedure into a run folder
jaxcal train --model m3 --data PATH --out MODEL.eqx   train a model on recorded touches
jaxcal refine --data PATH --out DIR        identify the arm and the screen from the touches
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

import jax
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from jaxcal.backends.twin import default_profile, random_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.backends.twin.serve import serve_twin
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.calib.run import calibrate
from jaxcal.errors import JaxcalError
from jaxcal.models.fitting import train_model, training_data
from jaxcal.models.io import save_model
from jaxcal.models.m1 import M1
from jaxcal.refine.job import run_refinement
from jaxcal.refine.params import ALIASES, GROUPS, parse_groups


def _convert(args: argparse.Namespace) -> int:
    # lazy: jaxcal.modelio loads yourdfpy and trimesh (~1 s), which only convert and lint need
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
    # lazy: jaxcal.modelio loads yourdfpy and trimesh (~1 s), which only convert and lint need
    from jaxcal.modelio import lint_model

    findings = lint_model(args.model)
    for f in findings:
        print(f"{f.severity}: [{f.code}] {f.message}")
    errors = sum(f.severity == "error" for f in findings)
    warnings = sum(f.severity == "warning" for f in findings)
    print(f"{args.model}: {errors} error(s), {warnings} warning(s), {len(findings)} finding(s)")
    return 1 if errors or (args.strict and warnings) else 0


def _twin_profile(args: argparse.Namespace) -> int:
    base = TwinProfile.nominal() if args.around == "nominal" else default_profile()
    profile = random_profile(args.seed, args.severity, base=base)
    path = profile.save(args.output)
    print(f"wrote {path} (profile id {profile.id})")
    return 0


def _twin_serve(args: argparse.Namespace) -> int:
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


def _calibrate(args: argparse.Namespace) -> int:
    jax.config.update("jax_enable_x64", True)  # the procedure's IK and maps in float64
    cfg = CalibrationConfig(
        duration_s=args.duration,
        seed=args.targets_seed,
        grid_shape=tuple(args.grid),
        random_per_quadrant=args.random_per_quadrant,
        line_counts=tuple(args.lines),
        n_edge=args.edge,
    )
    columns = (
        TextColumn("{task.description:10}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, transient=False) as bars:
        tasks: dict[str, int] = {}

        def progress(step: str, done: int, total: int) -> None:
            if step not in tasks:
                tasks[step] = bars.add_task(step, total=total)
            bars.update(tasks[step], completed=done)

        result = calibrate(
            Path(args.out),
            args.backend,
            cfg,
            target_map=M1.from_calibration,
            profile=args.profile,
            seed=args.seed,
            port=args.port,
            motor_config=args.config,
            touch=args.touch,
            resume=args.resume,
            progress=progress,
        )
    summary = json.loads((Path(args.out) / "summary.json").read_text())
    m1 = summary["m1_error_mm"]
    print(
        f"{len(result.dataset)} touches ({summary['misses']} misses, {summary['timeouts']} "
        f"timeouts); M1 error mean {m1['mean']:.1f} mm, median {m1['median']:.1f} mm; "
        f"run folder {args.out}"
    )
    return 0


def _train(args: argparse.Namespace) -> int:
    jax.config.update("jax_enable_x64", True)
    data = training_data(args.data)
    model, report = train_model(args.model, data, seed=args.seed)
    path = save_model(
        args.out,
        model,
        hyper=report.get("hyper"),
        data_sha256=data.sha256,
        domain=data.domain,
        extra={"training": report},
    )
    print(json.dumps(report))
    print(f"wrote {path}")
    return 0


def _refine(args: argparse.Namespace) -> int:
    report = run_refinement(
        args.data,
        args.out,
        groups=parse_groups(args.params),
        robust=args.robust,
        motor_config=args.motor_config,
        record=not args.no_record,
        joints=args.joints,
    )
    if report.get("export_refused"):
        print(f"jaxcal refine: the fit was not exported: {report['export_refused']}")
        return 1
    bad = report["plausible"]
    if not bad["plausible"]:
        names = bad["outside_range"] + [b["name"] for b in bad["beyond_3_sigma"]]
        print(f"warning: implausible parameters (outside their range or 3 sigma): {names}")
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

    cal = sub.add_parser("calibrate", help="run the calibration procedure (steps 1-5)")
    cal.add_argument("--backend", choices=("twin", "dynamixel"), default="twin")
    cal.add_argument("--out", required=True, help="run folder")
    cal.add_argument("--profile", help="twin: profile TOML (default: the fitted default profile)")
    cal.add_argument("--seed", type=int, default=None, help="twin: noise seed (default: profile's)")
    cal.add_argument("--port", help="dynamixel: serial device, e.g. /dev/ttyUSB0")
    cal.add_argument("--config", help="dynamixel: NICO motor-config JSON")
    cal.add_argument("--touch", help="dynamixel: touchscreen event device /dev/input/eventN")
    cal.add_argument("--resume", action="store_true", help="continue the run in --out")
    cal.add_argument("--duration", type=float, default=2.0, help="move duration [s] (default 2)")
    cal.add_argument(
        "--grid",
        type=int,
        nargs=2,
        default=(4, 9),
        metavar=("NX", "NY"),
        help="height grid nodes along x and y (default 4 9)",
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
    cal.set_defaults(func=_calibrate)

    tr = sub.add_parser("train", help="train M1, M2 or M3 on recorded touches")
    tr.add_argument("--model", required=True, choices=("m1", "m2", "m3"))
    tr.add_argument(
        "--data",
        required=True,
        help="a jaxcal dataset (.parquet) or a NICO-format folder (.../2seconds)",
    )
    tr.add_argument("--out", required=True, help="model file to write (NAME.eqx)")
    tr.add_argument("--seed", type=int, default=0)
    tr.set_defaults(func=_train)

    ref = sub.add_parser("refine", help="identify joint offsets, links, fingertip and screen")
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
    ref.set_defaults(func=_refine)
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

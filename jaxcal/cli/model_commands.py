"""``jaxcal convert``, ``jaxcal lint`` and ``jaxcal robots``: robot model files and
descriptions. A module of their own because
:mod:`jaxcal.modelio` loads yourdfpy and trimesh (about 1 s), which only these two need, while
the other subcommands (:mod:`jaxcal.cli.commands`) load the calibration stack."""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxcal.errors import JaxcalError
from jaxcal.modelio import convert_urdf, lint_model
from jaxcal.robot.description import load_robot, robot_names


def cmd_convert(args: argparse.Namespace) -> int:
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


def cmd_lint(args: argparse.Namespace) -> int:
    findings = lint_model(args.model)
    for f in findings:
        print(f"{f.severity}: [{f.code}] {f.message}")
    errors = sum(f.severity == "error" for f in findings)
    warnings = sum(f.severity == "warning" for f in findings)
    print(f"{args.model}: {errors} error(s), {warnings} warning(s), {len(findings)} finding(s)")
    return 1 if errors or (args.strict and warnings) else 0


def cmd_robots(args: argparse.Namespace) -> int:
    for name in robot_names():
        robot = load_robot(name)
        print(f"{name:<14} {robot.summary} ({robot.path})")
    return 0

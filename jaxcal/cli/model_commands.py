"""``jaxcal convert``, ``jaxcal lint``, ``jaxcal robots`` and ``jaxcal robot init``: robot
model files and descriptions. A module of their own because
:mod:`jaxcal.modelio` loads yourdfpy and trimesh (about 1 s), which only these two need, while
the other subcommands (:mod:`jaxcal.cli.commands`) load the calibration stack."""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxcal.errors import JaxcalError
from jaxcal.modelio import convert_urdf, lint_model
from jaxcal.robot.description import load_robot, robot_names
from jaxcal.robot.new_robot import init_robot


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


def cmd_robot_init(args: argparse.Namespace) -> int:
    r = init_robot(
        args.model,
        args.tip,
        args.out,
        tip_axis=args.tip_axis,
        name=args.name,
        overwrite=args.force,
    )
    p = r.placement
    print(f"wrote {r.path}")
    print(f"joints ({len(r.joints)}, base first): {', '.join(r.joints)}")
    print(
        f"screen: a {p.panel.name} panel, its centre at "
        f"({', '.join(f'{v:.3f}' for v in p.center_m)}) m; the joints stay {p.margin_deg:.0f} "
        "deg or more inside their limits on it"
    )
    if r.added_servos:
        print(f"servos added for the twin (the model drives none): {', '.join(r.added_servos)}")
    for finding in lint_model(r.model_path):
        if finding.code != "missing-ee-frame":  # the description adds the tip's site
            print(f"model {finding.severity}: [{finding.code}] {finding.message}")
    for w in r.warnings:
        print(f"warning: {w}")
    print(f"it runs on the twin now: jaxcal calibrate --backend twin --robot {r.path} --out RUN")
    print("for the real arm, fill in (docs/new_robot.md):")
    for t in r.todo:
        print(f"  {t}")
    print("  joints.max_speed_rad_s: 1 rad/s each, a cautious start")
    return 0

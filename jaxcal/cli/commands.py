"""What the ``jaxcal`` subcommands do: one handler per subcommand (parsed arguments in, an exit
code out).
"""

from __future__ import annotations

import argparse
import json
import signal
from pathlib import Path

import numpy as np

from jaxcal.backends.open import BackendSpec, check_spec
from jaxcal.backends.twin import default_profile, random_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.backends.twin.serve import serve_twin
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.cli.progress import progress_bars
from jaxcal.errors import InvalidValueError, JaxcalError
from jaxcal.models.io import read_header
from jaxcal.models.m1 import M1
from jaxcal.refine.groups import parse_groups
from jaxcal.robot.description import expect_robot
from jaxcal.runs.active import ActiveSettings, collect_active
from jaxcal.runs.collect import calibrate, collect_spread
from jaxcal.runs.folder import RunFolder
from jaxcal.runs.refine_job import run_refinement
from jaxcal.runs.relocation import read_session, relocate_model
from jaxcal.runs.training import save_trained, train_model, training_data


def cmd_twin_profile(args: argparse.Namespace) -> int:
    robot = args.robot
    base = TwinProfile.nominal(robot) if args.around == "nominal" else default_profile(robot)
    profile = random_profile(args.seed, args.severity, base=base, move_session=args.move_session)
    path = profile.save(args.output)
    print(f"wrote {path} (profile id {profile.id})")
    return 0


def cmd_twin_serve(args: argparse.Namespace) -> int:
    def _terminate(signum, frame):
        raise KeyboardInterrupt  # clean up (FIFO, files) on SIGTERM too

    signal.signal(signal.SIGTERM, _terminate)
    serve_twin(
        args.profile,
        args.seed,
        None if args.protocol is None else float(args.protocol),
        args.dir,
        robot=args.robot,
        announce=lambda line: print(line, flush=True),
        time_mode=args.time,
        time_scale=args.time_scale,
        dt_per_packet=args.dt_per_packet,
    )
    return 0


def _backend_spec(args: argparse.Namespace) -> BackendSpec:
    """The backend ``jaxcal calibrate``'s options name."""
    return BackendSpec(
        args.backend,
        profile=args.profile,
        seed=args.seed,
        session=args.session,
        port=args.port,
        motor_config=args.config,
        touch=args.touch,
        robot=args.robot,
    )


def _collect(args: argparse.Namespace, cfg: CalibrationConfig, progress) -> int:
    """``--strategy spread|active``: the screen located, then ``--budget`` touches to refine."""
    if args.budget is None and not args.resume:
        raise InvalidValueError(f"--strategy {args.strategy} needs --budget N (touches)")
    if args.stop_mm is not None and args.strategy != "active":
        raise InvalidValueError("--stop-mm applies to --strategy active only")
    out, spec, how = (
        Path(args.out),
        _backend_spec(args),
        dict(resume=args.resume, progress=progress),
    )
    if args.strategy == "spread":
        ds = collect_spread(out, spec, cfg, n_touches=args.budget or 1, **how)
    else:
        settings = None
        if not args.resume:
            settings = ActiveSettings(args.budget, args.seed_touches, args.stop_mm)
        ds = collect_active(out, spec, cfg, settings, **how)
    miss, late = (int((ds.status == k).sum()) for k in ("miss", "timeout"))
    print(f"{len(ds)} touches ({miss} misses, {late} timeouts); next: jaxcal refine --data {out}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    if args.strategy == "paper" and (args.budget is not None or args.stop_mm is not None):
        raise InvalidValueError("--budget and --stop-mm apply to --strategy spread or active")
    cfg = CalibrationConfig(
        duration_s=args.duration,
        seed=args.targets_seed,
        grid_shape=None if args.grid is None else tuple(args.grid),
        random_per_quadrant=args.random_per_quadrant,
        line_counts=tuple(args.lines),
        n_edge=args.edge,
        check_every=args.check_every,
        check_mm=args.check_mm,
        **({} if args.ik is None else {"ik": args.ik}),  # None: CalibrationConfig's default
    )
    if not args.resume:  # a missing option or file: said before the progress display starts
        check_spec(_backend_spec(args))
    with progress_bars() as progress:
        args.progress = progress  # what the run reached, for the message on Ctrl-C
        if args.strategy != "paper":
            return _collect(args, cfg, progress)
        result = calibrate(
            Path(args.out),
            _backend_spec(args),
            cfg,
            target_map=M1.from_calibration,
            resume=args.resume,
            progress=progress,
        )
    summary = json.loads(RunFolder(args.out).summary.read_text())
    m1 = summary["m1_error_mm"]
    checks = summary.get("check_touches", 0)
    print(
        f"{len(result.dataset)} touches ({summary['misses']} misses, {summary['timeouts']} "
        f"timeouts{f', {checks} screen-check touches' if checks else ''}); "
        f"M1 error mean {m1['mean']:.1f} mm, median {m1['median']:.1f} mm; "
        f"run folder {args.out}"
    )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    data = training_data(args.data)
    expect_robot(args.robot, data.dataset.meta if data.dataset else {}, f"the data {args.data}")
    training = f"training {args.model.upper()}"
    with progress_bars() as bars:
        model, report = train_model(
            args.model, data, seed=args.seed, progress=bars.prefixed(training)
        )
    path = save_trained(args.out, model, report, data)
    print(json.dumps(report))
    print(f"wrote {path}")
    return 0


def cmd_relocate(args: argparse.Namespace) -> int:
    try:
        touches = args.touches and [int(v) for v in args.touches.split(",")]
    except ValueError:
        raise JaxcalError(f"--touches takes row numbers like 0,8,30: {args.touches!r}") from None
    s = read_session(args.data)
    header = read_header(args.model)
    model_robot = {"robot_ref": header.get("robot_ref"), "robot_name": header.get("robot")}
    robot = expect_robot(args.robot, model_robot, f"the model {args.model}")
    expect_robot(robot, s.meta, f"the session {args.data}")
    r = relocate_model(
        args.model,
        s.px,
        s.target_m,
        args.out,
        height=args.height,
        touches=touches,
        transform=args.transform,
        n_touches=args.count,
    )
    how = "as given" if touches else f"the {len(r['rows'])} spanning the screen"
    print(f"session {s.name}: {len(s.px)} rows; touches rows {r['rows']} ({how})")
    (sx, sy), (mx, my), dz = r["shift_px"], r["shift_mm"], r["dz_mm"]
    print(
        f"{r['transform']}: shift {sx:+.1f}, {sy:+.1f} px (the centre pixel moves {mx:+.1f}, "
        f"{my:+.1f} mm in x, y)"
    )
    print(f"angle {r['angle_deg']:+.2f} deg" + (f"; dz {dz:+.1f} mm" if args.height else ""))
    if r["transform"] != "rigid":
        sv = np.linalg.eigvalsh(np.asarray(r["stretch"]))
        print(f"stretch {sv[1]:.3f} and {sv[0]:.3f} along its axes (scale {r['scale']:.3f})")
    pairs = zip(r["rows"], r["residual_mm"], r["before_mm"], strict=True)
    print("x, y residuals [mm]:", ", ".join(f"row {i} {e:.1f} (was {b:.1f})" for i, e, b in pairs))
    print(f"wrote {r['out']}")
    return 0


def cmd_refine(args: argparse.Namespace) -> int:
    groups = parse_groups(args.params)
    with progress_bars() as bars:
        report = run_refinement(
            args.data,
            args.out,
            groups=groups,
            robust=args.robust,
            motor_config=args.motor_config,
            record=not args.no_record,
            joints=args.joints,
            progress=bars,
            robot=args.robot,
        )
    if report.get("export_refused"):
        print(f"jaxcal refine: the fit was not exported: {report['export_refused']}")
        return 1
    bad = report["plausible"]
    if not bad["plausible"]:
        names = bad["outside_range"] + [b["name"] for b in bad["beyond_3_sigma"]]
        print(f"warning: implausible parameters (outside their range or 3 sigma): {names}")
    return 0

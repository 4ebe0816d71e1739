"""``python -m jaxcal.bench calibration``: the whole procedure on the twin and M1's error.

For each movement duration (default 1, 2, 3 s) the procedure runs with the paper's numbers
(4 x 9 height grid, 130 patterned + 120 random touches) on the default twin of ``--robot``
(default ``nico-right``; or ``--profile``)
and the 2-D error of every touch (target pixel -> touch pixel) is reported in mm: in the located
screen's metric (what the procedure knows) and in the twin's true pixel pitch (what a ruler
would say), overall, for the grid, for the random targets and per quadrant (mean +- std), next to
the paper's M1 figures (Gavura et al., Table 1 and Sec. 4.1: 1.15 +- 0.58 cm over the quadrants
at 2 s, grid 2.16 cm at 1 s and 1.17 cm at 2 s). Also: misses, wall time of each run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from jaxcal.backends.open import BackendSpec
from jaxcal.backends.twin import default_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.bench._common import emit
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.cli.options import add_profile, add_robot
from jaxcal.experiments.metrics import PAPER_TABLE1, error_stats, quadrants_of, screen_error_mm
from jaxcal.models.m1 import M1
from jaxcal.robot.description import load_robot
from jaxcal.runs.collect import calibrate

PAPER_M1 = {
    "source": "Gavura et al., Table 1 (2 s, random targets per quadrant) and Sec. 4.1 (grid)",
    "per_quadrant_2s_mm": {q: list(v) for q, v in PAPER_TABLE1["m1"].items() if q != "mean"},
    "mean_2s_mm": list(PAPER_TABLE1["m1"]["mean"]),
    "grid_mean_mm": {"1": 21.6, "2": 11.7},  # Sec. 4.1: 2.16 and 1.17 cm
}


def figures_of(result, profile) -> dict:
    ds, frame = result.dataset, result.screen
    hit = ds.touched
    rnd = hit & np.char.startswith(ds.set.astype(str), "random")
    grid = hit & (ds.set == "grid")
    quad = quadrants_of(ds, frame)
    pitch = profile.get("screen", "pixel_pitch_mm")
    out = {
        "touches": int(len(ds)),
        "misses": int((ds.status == "miss").sum()),
        "height_misses": result.height_misses,
    }
    for name, err in (
        ("located_metric", screen_error_mm(ds, frame)),
        ("true_metric", np.linalg.norm((ds.c_r - ds.target_px) * pitch, axis=1)),
    ):
        out[name] = {
            "all": error_stats(err[hit], quad[hit]),
            "random": error_stats(err[rnd], quad[rnd]),  # per quadrant as the paper's Fig. 5
            "grid": {"mean_mm": float(err[grid].mean()), "n": int(grid.sum())},
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench calibration")
    add_robot(ap)
    add_profile(ap)
    ap.add_argument("--durations", default="1,2,3", help="comma-separated move durations [s]")
    ap.add_argument("--out", help="keep the run folders here (default: a temporary folder)")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    robot = load_robot(args.robot)
    profile = TwinProfile.load(args.profile, robot) if args.profile else default_profile(robot)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.out) if args.out else Path(tmp)
        for d in (float(x) for x in args.durations.split(",")):
            t0 = time.perf_counter()
            result = calibrate(
                base / f"m1-{d:g}s",
                BackendSpec("twin", profile=args.profile, robot=args.robot),
                CalibrationConfig(duration_s=d),
                target_map=M1.from_calibration,
                record=False,
            )
            runs[f"{d:g}s"] = {
                **figures_of(result, profile),
                "wall_s": round(time.perf_counter() - t0, 1),
            }
    for key, r in runs.items():
        a, g = r["true_metric"]["all"], r["true_metric"]["grid"]
        print(
            f"# {key}: M1 error {a['mean_mm']:.1f} +- {a['std_mm']:.1f} mm "
            f"(grid {g['mean_mm']:.1f} mm), misses {r['misses']}, {r['wall_s']} s",
            flush=True,
        )
    robot_key = {} if args.robot is None else {"robot": robot.name}  # NICO's keys as they were
    emit(
        "calibration",
        {**robot_key, "profile_id": profile.id, "m1_on_twin": runs, "paper_m1": PAPER_M1},
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``python -m jaxcal.experiments.paper``: the paper's results section in one command, on the
NICO twin, plus the replay numbers on the real NICO data.

- M1 at 1, 2 and 3 s: a full collection each (36 height-grid points, 130 patterned + 120 random
  touches); its touches' 2-D errors per quadrant (the paper's Fig. 5) and joint deviations
  (Fig. 6); grid deviations at 1 and 2 s (Fig. 4).
- M2 and M3 at 2 s, trained on the 2-s M1 collection, and M1 itself, each evaluated closed-loop on
  the same 250 new targets (200 random, 50 near the edge): Table 1, Fig. 7 (boxplots), Fig. 8
  (M3's error over the screen).
- The real data: 5-fold held-out errors of M1, M2, M3 on the 245 two-second rows.
Writes ``results.json`` and the figures into the run folder (default ``logs/paper-<time>``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import jaxcal  # noqa: F401  (XLA workaround before jax starts)
from jaxcal.experiments import common as E


def run(
    out: Path,
    profile: str | None = None,
    seed: int = 0,
    record: bool = False,
    replay: Path | None = None,
    log=print,
) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal.backends.twin import default_profile
    from jaxcal.backends.twin.profile import TwinProfile
    from jaxcal.calib.procedure import CalibrationConfig
    from jaxcal.calib.run import calibrate, evaluate
    from jaxcal.paths import nico_dataset

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    prof = TwinProfile.load(profile) if profile else default_profile()
    results: dict = {"backend": "twin", "profile": prof.id, "seed": seed, "m1_by_duration": {}}
    collections, diffs, grid_dev = {}, {}, {}
    for d in (1.0, 2.0, 3.0):
        log(f"M1 collection at {d:g} s ...")
        cfg = CalibrationConfig(duration_s=d, seed=seed)
        col = calibrate(out / f"m1-{d:g}s", "twin", cfg, profile=profile, seed=seed, record=record)
        collections[d] = col
        ds = col.dataset
        err = E.screen_error_mm(ds, col.screen)
        quad = E.quadrants_of(ds, col.screen)
        ok = np.isfinite(err)
        rnd = ok & np.char.startswith(ds.set.astype(str), "random")
        results["m1_by_duration"][f"{d:g}s"] = {
            "all": E.error_stats(err[ok], quad[ok]),
            "random": E.error_stats(err[rnd], quad[rnd]),
            "grid_mean_cm": float(np.nanmean(err[ds.set == "grid"]) / 10),
            "misses": int((ds.status == "miss").sum()),
        }
        diffs[f"{d:g} s"] = E.joint_diffs_deg(ds)
        g = ds.set == "grid"
        grid_dev[d] = (ds.target_px[g], ds.c_r[g])
    for d in (1.0, 2.0):
        E.fig_deviations(
            out / f"fig4_grid_{d:g}s.png",
            *grid_dev[d],
            title=f"M1, grid targets, {d:g}-s moves (twin)",
        )
    E.fig_joints(out / "fig6_joints.png", diffs, title="joint deviation by movement duration (M1)")
    _fig_quadrants(out / "fig5_quadrants.png", collections)

    col = collections[2.0]
    table, errs = {}, {}
    cfg = CalibrationConfig(duration_s=2.0, seed=seed)
    for kind in ("m1", "m2", "m3"):
        path, report = E.train_on_collection(kind, col, out / "m1-2s", out, seed)
        log(f"evaluating {kind} on 250 new targets ...")
        ev = evaluate(
            out / f"eval-{kind}",
            path,
            col,
            "twin",
            cfg,
            targets_seed=seed + 1000,
            profile=profile,
            seed=seed,
            record=record,
        )
        err = E.screen_error_mm(ev, col.screen)
        quad = E.quadrants_of(ev, col.screen)
        ok = np.isfinite(err)
        table[kind.upper()] = {
            **E.error_stats(err[ok], quad[ok]),
            "misses": int((ev.status == "miss").sum()),
            "training": {k: v for k, v in report.items() if k != "hyper"},
        }
        errs[kind.upper()] = err[ok] / 10
        if kind == "m3":
            E.fig_contour(
                out / "fig8_m3_contour.png",
                ev.target_px,
                err,
                title="M3 error over the screen (twin, 2 s)",
            )
    E.fig_boxplot(out / "fig7_models.png", errs, title="2-D error per model (twin, 2 s)")
    results["table1_twin_2s"] = table
    results["paper_table1"] = E.PAPER_TABLE1
    real = Path(replay) if replay else nico_dataset() / "model1" / "2seconds"
    results["replay_real_2s"] = {}
    for kind in ("m1", "m2", "m3"):
        r = E.run_replay(kind, real, out / f"replay-{kind}", seed, log=log)
        results["replay_real_2s"][kind] = {
            k: r[k] for k in ("mean_cm", "std_cm", "median_cm", "per_quadrant", "n_eval")
        }
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


def _fig_quadrants(path: Path, collections: dict) -> None:
    """Fig. 5: M1's 2-D error on the random targets per quadrant, one box per duration."""
    from jaxcal.calib.targets import QUADRANTS

    plt = E._plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    n = len(collections)
    for k, (d, col) in enumerate(collections.items()):
        ds = col.dataset
        err = E.screen_error_mm(ds, col.screen) / 10
        data = [err[(ds.set == f"random_{q}") & np.isfinite(err)] for q in QUADRANTS]
        pos = np.arange(4) + (k - (n - 1) / 2) * 0.25
        b = ax.boxplot(data, positions=pos, widths=0.22, patch_artist=True, manage_ticks=False)
        for patch in b["boxes"]:
            patch.set_facecolor(f"C{k}")
        ax.plot([], [], color=f"C{k}", lw=6, label=f"{d:g} s")
    ax.set_xticks(np.arange(4), QUADRANTS)
    ax.set_ylabel("2-D error [cm]")
    ax.set_title("M1, random targets per quadrant (twin)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.experiments.paper")
    ap.add_argument("--profile")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    ap.add_argument("--replay", metavar="PATH", help="real 2-s data (default: ../shared)")
    ap.add_argument("--record", action="store_true", help="also write the Rerun recordings")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else E.default_out("paper")
    r = run(out, args.profile, args.seed, args.record, args.replay)
    print("M1 on the twin by movement duration (all touches):")
    for d, v in r["m1_by_duration"].items():
        print(
            f"  {d}: {v['all']['mean_cm']:.2f} +- {v['all']['std_cm']:.2f} cm "
            f"(grid {v['grid_mean_cm']:.2f}, misses {v['misses']})"
        )
    print("Table 1 (twin, 2 s, 250 new targets incl. edge points):")
    print(E.table1(r["table1_twin_2s"]))
    print("Paper:")
    print(
        "\n".join(
            f"  {k.upper()}: mean {v['mean'][0]} +- {v['mean'][1]} cm"
            for k, v in E.PAPER_TABLE1.items()
        )
    )
    print("Real NICO 2-s data, 5-fold held out:")
    print(E.table1({k.upper(): v for k, v in r["replay_real_2s"].items()}))
    print(f"wall {r['wall_s']:.0f} s; results in {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What the experiment entry points share: run the procedure on the twin (or replay the real NICO
data), train a model, evaluate it, and write the run folder (results.json, figures, datasets,
recordings, the model).

Twin (default): the procedure collects with M1 (36 height-grid points, 130 patterned + 120
random touches, as the paper's M1 data set), the model is trained on those touches, and it is
evaluated closed-loop on new targets: 200 random (50 per quadrant) and 50 near the workspace
edge (the paper's 250 random targets including edge points). Errors are 2-D distances on the
screen (target pixel -> touch pixel) in the located screen's metric.

Replay (``--replay PATH``): the real NICO 2-s runs, 5-fold held-out evaluation of the model's
pixel -> simulator map: x, y error [mm] against the commanded targets.
"""

from __future__ import annotations

import argparse
import json
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from jaxcal.calib.targets import QUADRANTS

PAPER_TABLE1 = {  # Gavura et al., Table 1: mean +- std [cm], 2-s moves, per quadrant
    "m1": {
        "Q1": (0.78, 0.45),
        "Q2": (1.00, 0.27),
        "Q3": (1.46, 0.53),
        "Q4": (1.34, 0.66),
        "mean": (1.15, 0.58),
    },
    "m2": {
        "Q1": (0.76, 0.45),
        "Q2": (1.18, 0.88),
        "Q3": (0.62, 0.29),
        "Q4": (0.80, 0.39),
        "mean": (0.88, 0.65),
    },
    "m3": {
        "Q1": (0.56, 0.42),
        "Q2": (0.61, 0.53),
        "Q3": (0.46, 0.29),
        "Q4": (0.70, 0.53),
        "mean": (0.58, 0.46),
    },
}
#: the real NICO sessions' quadrants (our convention, jaxcal.calib.targets: Q1 near-left,
#: Q2 near-right, Q3 far-right, Q4 far-left; the data's "n" is near, "e" is +y)
NICO_QUADRANT = {"random_ne": "Q1", "random_nw": "Q2", "random_sw": "Q3", "random_se": "Q4"}


def default_out(name: str) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    return Path("logs") / f"{name}-{stamp}"


def error_stats(err_mm: np.ndarray, quadrant: np.ndarray) -> dict:
    e = np.asarray(err_mm, float) / 10.0  # cm
    out = {
        "mean_cm": float(e.mean()),
        "std_cm": float(e.std()),
        "median_cm": float(np.median(e)),
        "p95_cm": float(np.percentile(e, 95)),
        "max_cm": float(e.max()),
        "per_quadrant": {},
    }
    for q in QUADRANTS:
        k = quadrant == q
        out["per_quadrant"][q] = {
            "mean_cm": float(e[k].mean()) if k.any() else None,
            "std_cm": float(e[k].std()) if k.any() else None,
            "n": int(k.sum()),
        }
    return out


def table1(rows: dict[str, dict]) -> str:
    """The paper's Table 1 layout: per quadrant mean +- std [cm] and the overall mean."""
    head = f"{'model':<10}" + "".join(f"{q:>15}" for q in QUADRANTS) + f"{'mean':>15}"
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        cells = []
        for q in QUADRANTS:
            c = r["per_quadrant"][q]
            cells.append(
                "-" if c["mean_cm"] is None else f"{c['mean_cm']:.2f} +- {c['std_cm']:.2f}"
            )
        cells.append(f"{r['mean_cm']:.2f} +- {r['std_cm']:.2f}")
        lines.append(f"{name:<10}" + "".join(f"{c:>15}" for c in cells))
    return "\n".join(lines)


# -- figures ----------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_deviations(path: Path, target_px, touch_px, resolution=(1920, 1080), title=""):
    """Fig. 4: targets (red), hits (blue) and their deviation on the screen."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    ok = np.all(np.isfinite(touch_px), axis=1)
    for t, h in zip(target_px[ok], touch_px[ok]):
        ax.plot([t[0], h[0]], [t[1], h[1]], color="0.6", lw=0.8)
    ax.scatter(*target_px.T, s=10, c="tab:red", label="target")
    ax.scatter(*touch_px[ok].T, s=10, c="tab:blue", label="hit")
    if (~ok).any():
        ax.scatter(*target_px[~ok].T, s=30, marker="x", c="k", label="miss")
    ax.set_xlim(0, resolution[0])
    ax.set_ylim(resolution[1], 0)
    ax.set_aspect("equal")
    ax.set_xlabel("px_x")
    ax.set_ylabel("px_y")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_boxplot(path: Path, errors_cm: dict[str, np.ndarray], title=""):
    """Fig. 7: 2-D error per model [cm]."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.boxplot(list(errors_cm.values()), tick_labels=list(errors_cm))
    ax.set_ylabel("2-D error [cm]")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_contour(path: Path, target_px, err_mm, resolution=(1920, 1080), title=""):
    """Fig. 8: error over the screen (interpolated between targets)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    ok = np.isfinite(err_mm)
    if ok.sum() >= 3:
        cs = ax.tricontourf(
            target_px[ok, 0], target_px[ok, 1], err_mm[ok] / 10.0, levels=12, cmap="viridis"
        )
        fig.colorbar(cs, ax=ax, label="2-D error [cm]")
    ax.scatter(*target_px[ok].T, s=4, c="w")
    ax.set_xlim(0, resolution[0])
    ax.set_ylim(resolution[1], 0)
    ax.set_aspect("equal")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_joints(path: Path, diffs_deg: dict[str, np.ndarray], title=""):
    """Fig. 6: joint deviation (goal - read-back) per joint [NICO deg], one box per duration."""
    from jaxcal.robot.constants import JOINT_NAMES

    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    n = len(diffs_deg)
    width = 0.8 / max(n, 1)
    for k, (label, d) in enumerate(diffs_deg.items()):
        d = d[np.all(np.isfinite(d), axis=1)]
        pos = np.arange(6) + (k - (n - 1) / 2) * width
        b = ax.boxplot(
            [d[:, j] for j in range(6)],
            positions=pos,
            widths=width * 0.9,
            patch_artist=True,
            manage_ticks=False,
        )
        for patch in b["boxes"]:
            patch.set_facecolor(f"C{k}")
        ax.plot([], [], color=f"C{k}", lw=6, label=label)
    ax.set_xticks(np.arange(6), [j.removeprefix("r_") for j in JOINT_NAMES])
    ax.set_ylabel("goal - read-back [NICO deg]")
    ax.axhline(0, color="0.5", lw=0.5)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -- the twin experiment ----------------------------------------------------------------------
def screen_error_mm(ds, frame) -> np.ndarray:
    """|touch - target| per row in the located screen's metric [mm]; NaN for misses."""
    return np.linalg.norm(frame.to_sim(ds.c_r) - frame.to_sim(ds.target_px), axis=1) * 1e3


def quadrants_of(ds, frame) -> np.ndarray:
    """Each row's target quadrant around the split its session recorded."""
    from jaxcal.calib.targets import quadrant_of

    return quadrant_of(frame.to_sim(ds.target_px)[:, :2], np.asarray(ds.meta["quadrant_split_xy"]))


def joint_diffs_deg(ds) -> np.ndarray:
    from jaxcal.robot.constants import rad_to_nico_deg

    return rad_to_nico_deg(ds.j_s) - rad_to_nico_deg(ds.j_r)


def train_on_collection(kind: str, collection, collection_dir: Path, out: Path, seed: int):
    """Train ``kind`` on a collection's touches and save it as ``out/KIND.eqx``; returns
    (path, training report)."""
    from jaxcal.models.fitting import TrainingData, train_model
    from jaxcal.models.io import save_model

    ds = collection.dataset
    hit = ds.touched
    data = TrainingData(
        ds.c_r[hit],
        ds.c_s[hit],
        collection.heights,
        collection.screen,
        str(Path(collection_dir) / "dataset.parquet"),
        ds.set[hit],
        collection.screen.resolution_px,
    )
    model, report = train_model(kind, data, seed=seed)
    path = save_model(
        Path(out) / f"{kind}.eqx",
        model,
        hyper=report.get("hyper"),
        data_sha256=data.sha256,
        domain=data.domain,
        extra={"training": report},
    )
    return path, report


def run_twin(
    kind: str,
    out: Path,
    profile: str | None,
    seed: int,
    duration: float,
    record: bool = True,
    collect_config=None,
    n_random: int = 200,
    n_edge: int = 50,
    collection=None,
    log=print,
) -> dict:
    """Collect with M1 (unless ``collection`` is given), train ``kind``, evaluate; returns the
    results dictionary (also written to ``out/results.json``)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal.backends.twin import default_profile
    from jaxcal.backends.twin.profile import TwinProfile
    from jaxcal.calib.procedure import CalibrationConfig
    from jaxcal.calib.run import calibrate, evaluate

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = collect_config or CalibrationConfig(duration_s=duration, seed=seed)
    prof = TwinProfile.load(profile) if profile else default_profile()
    if collection is None:
        log(f"collecting with M1 on the twin (profile {prof.id}, seed {seed}, {duration:g} s) ...")
        collection = calibrate(
            out / "collection", "twin", cfg, profile=profile, seed=seed, record=record
        )
    ds = collection.dataset
    hit = ds.touched
    model_path, report = train_on_collection(kind, collection, out / "collection", out, seed)
    log(f"trained {kind}: {json.dumps({k: v for k, v in report.items() if k != 'hyper'})}")
    ev = evaluate(
        out / "evaluation",
        model_path,
        collection,
        "twin",
        cfg,
        n_random=n_random,
        n_edge=n_edge,
        targets_seed=seed + 1000,
        profile=profile,
        seed=seed,
        record=record,
    )
    err = screen_error_mm(ev, collection.screen)
    quad = quadrants_of(ev, collection.screen)
    ok = np.isfinite(err)
    results = {
        "model": kind,
        "backend": "twin",
        "profile": prof.id,
        "profile_path": str(profile) if profile else "default",
        "seed": seed,
        "duration_s": duration,
        "n_train": int(hit.sum()),
        "n_eval": int(len(ev)),
        **error_stats(err[ok], quad[ok]),
        "misses": int((ev.status == "miss").sum()),
        "timeouts": int((ev.status == "timeout").sum()),
        "training": {k: v for k, v in report.items() if k != "hyper"},
        "collection_m1_mean_cm": float(np.nanmean(screen_error_mm(ds, collection.screen)) / 10),
        "paper_table1": PAPER_TABLE1.get(kind),
    }
    fig_deviations(
        out / "fig4_deviations.png",
        ev.target_px,
        ev.c_r,
        title=f"{kind.upper()} on the twin: targets and hits ({duration:g} s)",
    )
    fig_boxplot(
        out / "fig7_errors.png",
        {
            "M1 (collection)": screen_error_mm(ds, collection.screen)[hit] / 10,
            kind.upper(): err[ok] / 10,
        },
        title="2-D error",
    )
    fig_contour(out / "fig8_contour.png", ev.target_px, err, title=f"{kind.upper()} error")
    fig_joints(
        out / "fig6_joints.png",
        {f"{duration:g} s": joint_diffs_deg(ev)},
        title="joint deviation, evaluation touches",
    )
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


# -- the replay experiment --------------------------------------------------------------------
def _fig_sim_deviations(path: Path, target_xy, pred_xy, title):
    """Fig. 4 for recorded data (no target pixels): commanded target vs the model's held-out
    prediction for the real touch, in the simulator's x-y plane [m]."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 5))
    for t, h in zip(target_xy, pred_xy):
        ax.plot([t[1], h[1]], [t[0], h[0]], color="0.6", lw=0.8)
    ax.scatter(target_xy[:, 1], target_xy[:, 0], s=8, c="tab:red", label="commanded target")
    ax.scatter(pred_xy[:, 1], pred_xy[:, 0], s=8, c="tab:blue", label="model, held out")
    ax.invert_xaxis()
    ax.set_xlabel("simulator y [m]")
    ax.set_ylabel("simulator x [m]")
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def nico_quadrants(ds) -> np.ndarray:
    """Quadrant of each real row: the random sessions by name; others by position, split at the
    middle of the random sessions' targets."""
    rnd = np.isin(ds.set, list(NICO_QUADRANT))
    xy = ds.c_s[:, :2]
    lo, hi = xy[rnd].min(0), xy[rnd].max(0)
    from jaxcal.calib.targets import quadrant_of

    by_pos = quadrant_of(xy, (lo + hi) / 2)
    return np.array([NICO_QUADRANT.get(s, q) for s, q in zip(ds.set, by_pos)])


def run_replay(kind: str, path: Path, out: Path, seed: int, log=print) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal.calib.dataset import from_nico
    from jaxcal.models.fitting import _nico_grid
    from jaxcal.models.m1 import M1
    from jaxcal.models.train import TrainConfig, cross_validate, fold_of

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ds = from_nico(path)
    grid = _nico_grid(ds)
    cfg = TrainConfig()
    if kind == "m1":
        folds = fold_of(len(ds), cfg.folds, seed)
        pred = np.zeros((len(ds), 2))
        for f in range(cfg.folds):
            tr = folds != f
            m = M1.fit(ds.c_r[tr], ds.c_s[tr], grid)
            pred[~tr] = np.asarray(m(ds.c_r[~tr]))[:, :2]
        err = np.linalg.norm(pred - ds.c_s[:, :2], axis=1) * 1e3
        pred_xy = pred
    else:
        Y = ds.c_s[:, :2] if kind == "m2" else ds.c_s
        res = cross_validate(kind, ds.c_r, Y, cfg, seeds=(seed,), grid=grid, fold_seed=seed)
        err = res.heldout_err_m[0] * 1e3
        pred_xy = np.zeros((len(ds), 2))
        for f, m in enumerate(res.models[0]):
            held = res.folds == f
            pred_xy[held] = np.asarray(m(ds.c_r[held]))[:, :2]
    quad = nico_quadrants(ds)
    results = {
        "model": kind,
        "backend": "replay",
        "profile": None,
        "data": str(path),
        "seed": seed,
        "duration_s": 2.0,
        "n_train": int(len(ds) * (cfg.folds - 1) / cfg.folds),
        "n_eval": int(len(ds)),
        **error_stats(err, quad),
        "misses": 0,
        "evaluation": "5-fold held-out x, y error against the commanded targets",
    }
    fig_boxplot(
        out / "fig7_errors.png", {kind.upper(): err / 10}, title="real NICO, 5-fold held out"
    )
    fig_contour(
        out / "fig8_contour.png",
        ds.c_r,
        err,
        title=f"{kind.upper()} held-out error at the real touches",
    )
    fig_joints(
        out / "fig6_joints.png",
        {"2 s (real)": joint_diffs_deg(ds)},
        title="real NICO joint deviation",
    )
    _fig_sim_deviations(
        out / "fig4_deviations.png",
        ds.c_s[:, :2],
        pred_xy,
        f"{kind.upper()}: commanded targets and held-out predictions",
    )
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


def main(kind: str, argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=f"python -m jaxcal.experiments.{kind}",
        description=f"model {kind.upper()}: collect, train, evaluate",
    )
    ap.add_argument("--profile", help="twin profile TOML (default: the fitted default profile)")
    ap.add_argument("--seed", type=int, default=0, help="targets, training and twin noise seed")
    ap.add_argument("--duration", type=float, default=2.0, choices=(1.0, 2.0, 3.0))
    ap.add_argument("--out", help=f"run folder (default logs/{kind}-<timestamp>)")
    ap.add_argument(
        "--replay",
        metavar="PATH",
        help="real NICO data (e.g. .../nico-2d-calibration/model1/2seconds) instead of the twin",
    )
    ap.add_argument("--no-record", action="store_true", help="skip the Rerun recordings")
    small = ap.add_argument_group("collection and evaluation size (default: the paper's)")
    small.add_argument("--grid", type=int, nargs=2, default=(4, 9), metavar=("NX", "NY"))
    small.add_argument(
        "--lines", type=int, nargs=7, default=(11, 11, 18, 18, 12, 12, 12), metavar="N"
    )
    small.add_argument("--random-per-quadrant", type=int, default=30)
    small.add_argument("--eval-random", type=int, default=200, help="new random targets")
    small.add_argument("--eval-edge", type=int, default=50, help="new targets near the edge")
    ap.add_argument(
        "--config",
        metavar="TOML",
        help="settings file (keys: the long options, e.g. experiments/smoke.toml); "
        "options on the command line override it",
    )
    args = ap.parse_args(argv)
    if args.config:
        import tomllib

        settings = tomllib.loads(Path(args.config).read_text())
        known = {a.dest for a in ap._actions}
        unknown = {k.replace("-", "_") for k in settings} - known
        if unknown:
            raise SystemExit(
                f"{args.config}: unknown settings {sorted(unknown)}; valid: "
                f"{sorted(known - {'help', 'config'})}"
            )
        ap.set_defaults(**{k.replace("-", "_"): v for k, v in settings.items()})
        args = ap.parse_args(argv)
    out = Path(args.out) if args.out else default_out(kind)
    if args.replay:
        r = run_replay(kind, Path(args.replay), out, args.seed)
    else:
        from jaxcal.calib.procedure import CalibrationConfig

        cfg = CalibrationConfig(
            duration_s=args.duration,
            seed=args.seed,
            grid_shape=tuple(args.grid),
            line_counts=tuple(args.lines),
            random_per_quadrant=args.random_per_quadrant,
        )
        r = run_twin(
            kind,
            out,
            args.profile,
            args.seed,
            args.duration,
            record=not args.no_record,
            collect_config=cfg,
            n_random=args.eval_random,
            n_edge=args.eval_edge,
        )
    print(table1({kind.upper(): r}))
    print(f"misses {r['misses']}; results in {out / 'results.json'}")
    return 0

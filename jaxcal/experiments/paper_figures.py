"""The paper experiment's figures of its three M1 collections (:mod:`jaxcal.experiments.paper`):
M1 by movement duration and Figs. 4-6."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxcal.calib.targets import QUADRANTS
from jaxcal.experiments import figures, metrics


def collection_results(out: Path, collections: dict, joints) -> dict:
    """M1 by duration (the results' ``m1_by_duration``) and Figs. 4-6 of the three
    collections (``joints``: the arm's joint names)."""
    by_duration = {}
    diffs, grid_dev = {}, {}
    for d, c in collections.items():
        ds = c.dataset
        err = metrics.screen_error_mm(ds, c.screen)
        quad = metrics.quadrants_of(ds, c.screen)
        ok = np.isfinite(err)
        rnd = ok & np.char.startswith(ds.set.astype(str), "random")
        by_duration[f"{d:g}s"] = {
            "all": metrics.error_stats(err[ok], quad[ok]),
            "random": metrics.error_stats(err[rnd], quad[rnd]),
            "grid_mean_mm": float(np.nanmean(err[ds.set == "grid"])),
            "misses": int((ds.status == "miss").sum()),
        }
        diffs[f"{d:g} s"] = metrics.joint_diffs_deg(ds)
        g = ds.set == "grid"
        grid_dev[d] = (ds.target_px[g], ds.c_r[g])
    for d in (1.0, 2.0):
        figures.fig_deviations(
            out / f"fig4_grid_{d:g}s.png",
            *grid_dev[d],
            title=f"M1, grid targets, {d:g}-s moves (twin)",
            subtitle=f"the {len(grid_dev[d][0])} height-grid targets of the collection",
        )
    figures.fig_joints(
        out / "fig6_joints.png",
        diffs,
        title="joint deviation by movement duration (M1)",
        subtitle="every touch of each duration's collection (their targets differ in number)",
        joints=joints,
    )
    fig_quadrants(out / "fig5_quadrants.png", collections)

    return by_duration


def fig_quadrants(path: Path, collections: dict) -> None:
    """Fig. 5: M1's 2-D error on the random targets per quadrant, one box per duration."""

    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    n = len(collections)
    for k, (d, col) in enumerate(collections.items()):
        ds = col.dataset
        err = metrics.screen_error_mm(ds, col.screen)
        data = [err[(ds.set == f"random_{q}") & np.isfinite(err)] for q in QUADRANTS]
        pos = np.arange(4) + (k - (n - 1) / 2) * 0.25
        b = ax.boxplot(data, positions=pos, widths=0.22, patch_artist=True, manage_ticks=False)
        for patch in b["boxes"]:
            patch.set_facecolor(f"C{k}")
        ax.plot([], [], color=f"C{k}", lw=6, label=f"{d:g} s")
    ax.set_xticks(np.arange(4), QUADRANTS)
    ax.set_xlabel("quadrant of the target")
    ax.set_ylabel("2-D error [mm]")
    ax.set_title("M1, random targets per quadrant (twin)\neach duration's own random targets")
    ax.legend(fontsize=8)
    figures.save_figure(fig, path)

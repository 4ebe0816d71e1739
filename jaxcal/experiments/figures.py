"""The experiments' figures, numbered as in the paper: Fig. 4 deviations on the screen (or in the
simulator's plane for recorded data), Fig. 6 joint deviations, Fig. 7 error box plots, Fig. 8
the error over the screen."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxcal.robot.constants import JOINT_NAMES


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend (imported on first use: pyplot is slow
    to import and only the figures need it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot


def fig_deviations(path: Path, target_px, touch_px, resolution=(1920, 1080), title=""):
    """Fig. 4: targets (red), hits (blue) and their deviation on the screen."""
    plt = pyplot()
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
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.boxplot(list(errors_cm.values()), tick_labels=list(errors_cm))
    ax.set_ylabel("2-D error [cm]")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_contour(path: Path, target_px, err_mm, resolution=(1920, 1080), title=""):
    """Fig. 8: error over the screen (interpolated between targets)."""
    plt = pyplot()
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
    plt = pyplot()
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


def fig_sim_deviations(path: Path, target_xy, pred_xy, title):
    """Fig. 4 for recorded data (no target pixels): commanded target vs the model's held-out
    prediction for the real touch, in the simulator's x-y plane [m]."""
    plt = pyplot()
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

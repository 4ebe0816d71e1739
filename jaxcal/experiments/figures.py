"""The experiments' figures, numbered as in the paper: Fig. 4 deviations on the screen (or in the
simulator's plane for recorded data), Fig. 6 joint deviations, Fig. 7 error box plots, Fig. 8
the error over the screen. Every axis names its quantity and unit; lengths are in millimetres,
joint angles in degrees of the joint; each figure's subtitle says which targets it shows."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: the error colour scale of Fig. 8 ends at this percentile of the errors (one outlier does not
#: wash out the rest; the worst error is printed beside the scale)
CLIP_PERCENTILE = 95.0


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend (imported on first use: pyplot is slow
    to import and only the figures need it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot


def _titles(ax, title, subtitle):
    ax.set_title(f"{title}\n{subtitle}" if subtitle else title, fontsize=10)


def _screen_axes(ax, resolution):
    ax.set_xlim(0, resolution[0])
    ax.set_ylim(resolution[1], 0)
    ax.set_aspect("equal")
    ax.set_xlabel("screen x [px]")
    ax.set_ylabel("screen y [px]")


def save_figure(fig, path) -> None:
    """Lay ``fig`` out, write it to ``path`` (110 dpi) and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)


def fig_deviations(path: Path, target_px, touch_px, resolution=(1920, 1080), title="", subtitle=""):
    """Fig. 4: targets (red), touches (blue) and their deviation on the screen [px]."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    target_px, touch_px = np.asarray(target_px, float), np.asarray(touch_px, float)
    ok = np.all(np.isfinite(touch_px), axis=1)
    for t, h in zip(target_px[ok], touch_px[ok]):
        ax.plot([t[0], h[0]], [t[1], h[1]], color="0.6", lw=0.8)
    ax.scatter(*target_px.T, s=10, c="tab:red", label="target")
    ax.scatter(*touch_px[ok].T, s=10, c="tab:blue", label="touch")
    if (~ok).any():
        ax.scatter(*target_px[~ok].T, s=30, marker="x", c="k", label=f"miss ({(~ok).sum()})")
    _screen_axes(ax, resolution)
    _titles(ax, title, subtitle)
    ax.legend(loc="upper right", fontsize=8)
    save_figure(fig, path)


def fig_boxplot(path: Path, errors_mm: dict[str, np.ndarray], title="", subtitle=""):
    """Fig. 7: 2-D error per model [mm] (each box: its model's errors on the targets the
    subtitle names; give models only the same targets)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    labels = [f"{k}\n(n = {np.isfinite(v).sum()})" for k, v in errors_mm.items()]
    ax.boxplot([np.asarray(v)[np.isfinite(v)] for v in errors_mm.values()], tick_labels=labels)
    ax.set_ylabel("2-D error [mm]")
    _titles(ax, title, subtitle)
    save_figure(fig, path)


def smooth_error_field(points, err, gx, gy, bandwidth_px=None):
    """The error field on the grid ``gx``, ``gy`` [px]: a Gaussian-weighted mean of the errors
    at ``points`` (k, 2) (bandwidth: twice the median distance between neighbouring points),
    NaN outside their convex hull. A weighted mean, unlike interpolation through every point,
    does not make a spike of each noisy touch."""
    from scipy.spatial import Delaunay, cKDTree

    pts, err = np.asarray(points, float), np.asarray(err, float)
    if bandwidth_px is None:
        d, _ = cKDTree(pts).query(pts, k=2)
        bandwidth_px = 2.0 * float(np.median(d[:, 1]))
    grid = np.c_[gx.ravel(), gy.ravel()]
    field = np.empty(len(grid))
    step = max(1, 2_000_000 // len(pts))  # grid rows per chunk: memory stays ~16 MB
    for i in range(0, len(grid), step):
        d2 = ((grid[i : i + step, None, :] - pts[None, :, :]) ** 2).sum(-1)
        w = np.exp(-0.5 * d2 / bandwidth_px**2)
        field[i : i + step] = (w @ err) / np.maximum(w.sum(1), 1e-300)
    field[Delaunay(pts).find_simplex(grid) < 0] = np.nan
    return field.reshape(gx.shape)


def fig_contour(path: Path, target_px, err_mm, resolution=(1920, 1080), title="", subtitle=""):
    """Fig. 8: the error over the screen [mm]: a smooth field of the errors at the targets
    (:func:`smooth_error_field`, inside their convex hull), its contour lines labelled, the
    targets drawn on it coloured by their own error; the colour scale ends at the
    :data:`CLIP_PERCENTILE` th percentile (the worst error is printed beside it)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    target_px, err = np.asarray(target_px, float), np.asarray(err_mm, float)
    ok = np.isfinite(err) & np.all(np.isfinite(target_px), axis=1)
    if ok.sum() >= 4:
        top = max(float(np.percentile(err[ok], CLIP_PERCENTILE)), 1e-6)
        levels = np.linspace(0.0, top, 11)
        gx, gy = np.meshgrid(np.linspace(0, resolution[0], 193), np.linspace(0, resolution[1], 109))
        try:
            field = smooth_error_field(target_px[ok], np.minimum(err[ok], top), gx, gy)
        except Exception:  # noqa: BLE001  (collinear targets: no hull; the points alone)
            field = None
        if field is not None and np.isfinite(field).any():
            ax.contourf(gx, gy, field, levels=levels, cmap="viridis", extend="max")
            lines = ax.contour(gx, gy, field, levels=levels[2:-1:2], colors="w", linewidths=0.7)
            ax.clabel(lines, fmt="%.1f mm", fontsize=7)
        sc = ax.scatter(
            *target_px[ok].T,
            c=np.minimum(err[ok], top),
            s=14,
            cmap="viridis",
            vmin=0,
            vmax=top,
            edgecolors="k",
            linewidths=0.3,
        )
        bar = fig.colorbar(sc, ax=ax, extend="max")
        bar.set_label(
            f"2-D error [mm] (scale to the {CLIP_PERCENTILE:g}th percentile; "
            f"worst {err[ok].max():.1f} mm)"
        )
    miss = ~np.isfinite(err) & np.all(np.isfinite(target_px), axis=1)
    if miss.any():
        ax.scatter(*target_px[miss].T, s=30, marker="x", c="r", label=f"miss ({miss.sum()})")
        ax.legend(loc="upper right", fontsize=8)
    _screen_axes(ax, resolution)
    _titles(ax, title, subtitle)
    save_figure(fig, path)


def fig_joints(path: Path, diffs_deg: dict[str, np.ndarray], *, joints, title="", subtitle=""):
    """Fig. 6: joint deviation (goal - read-back) per joint [deg of the joint], one box per
    duration; ``joints``: the arm's joint names."""
    plt = pyplot()
    nj = len(joints)
    fig, ax = plt.subplots(figsize=(9, 4))
    n = len(diffs_deg)
    width = 0.8 / max(n, 1)
    for k, (label, d) in enumerate(diffs_deg.items()):
        d = d[np.all(np.isfinite(d), axis=1)]
        pos = np.arange(nj) + (k - (n - 1) / 2) * width
        b = ax.boxplot(
            [d[:, j] for j in range(nj)],
            positions=pos,
            widths=width * 0.9,
            patch_artist=True,
            manage_ticks=False,
        )
        for patch in b["boxes"]:
            patch.set_facecolor(f"C{k}")
        ax.plot([], [], color=f"C{k}", lw=6, label=label)
    ax.set_xticks(np.arange(nj), [j.removeprefix("r_") for j in joints])
    ax.set_xlabel("joint")
    ax.set_ylabel("goal - read-back [deg of the joint]")
    ax.axhline(0, color="0.5", lw=0.5)
    ax.legend(fontsize=8)
    _titles(ax, title, subtitle)
    save_figure(fig, path)


def fig_sim_deviations(path: Path, target_xy, pred_xy, title, subtitle=""):
    """Fig. 4 for recorded data (no target pixels): commanded target vs the model's held-out
    prediction for the real touch, in the simulator's x-y plane [mm]."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    t, h = np.asarray(target_xy, float) * 1e3, np.asarray(pred_xy, float) * 1e3
    for a, b in zip(t, h):
        ax.plot([a[1], b[1]], [a[0], b[0]], color="0.6", lw=0.8)
    ax.scatter(t[:, 1], t[:, 0], s=8, c="tab:red", label="commanded target")
    ax.scatter(h[:, 1], h[:, 0], s=8, c="tab:blue", label="model, held out")
    ax.invert_xaxis()
    ax.set_xlabel("simulator y [mm]")
    ax.set_ylabel("simulator x [mm]")
    ax.set_aspect("equal")
    _titles(ax, title, subtitle)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def evaluation_figures(out: Path, ev, err, name: str, which: str, label: str | None = None):
    """Figs. 4, 7 and 8 of the closed-loop evaluation ``ev`` of the model ``name`` (its errors
    ``err`` [mm], NaN where a target was missed) into ``out``: targets and touches, the error's
    box (labelled ``label``, default ``name``) and the error over the screen; ``which``: the
    subtitle saying which targets they are."""
    out = Path(out)
    fig_deviations(
        out / "fig4_deviations.png",
        ev.target_px,
        ev.c_r,
        title=f"{name} on the twin: targets and touches",
        subtitle=which,
    )
    ok = np.isfinite(err)
    fig_boxplot(
        out / "fig7_errors.png", {label or name: err[ok]}, title="2-D error", subtitle=which
    )
    fig_contour(
        out / "fig8_contour.png",
        ev.target_px,
        err,
        title=f"{name} error over the screen",
        subtitle=which,
    )

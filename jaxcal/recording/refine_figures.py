"""The refinement's figures (PNG files, matplotlib's file-only Agg backend): the touch residuals
before and after, the predicted error over the screen, and the spectrum of the identification
Jacobian. Each function saves one figure and returns its path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: zero singular values are drawn here on the log axis
SPECTRUM_FLOOR = 1e-12


def _pyplot():
    """pyplot on the Agg backend (imported on first use: it is slow to import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _screen_axes(ax, resolution_px, title: str) -> None:
    """Screen-pixel axes: the border drawn, equal aspect, y pointing down."""
    w, h = resolution_px
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="0.3", lw=1)
    ax.set_xlim(-0.03 * w, 1.03 * w)
    ax.set_ylim(1.03 * h, -0.03 * h)
    ax.set_aspect("equal")
    ax.set_xlabel("screen x [px]")
    ax.set_ylabel("screen y [px]")
    ax.set_title(title)


def _save(fig, path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def residual_figure(path, measured_px, before_px, after_px, resolution_px, pitch_mm: float) -> Path:
    """Touches before and after refinement, side by side: an arrow from each measured pixel to
    the predicted one, coloured by its error [mm] (pixel distance times ``pitch_mm`` [mm / px]).
    Rows of ``measured_px`` (k, 2) that are NaN (misses) are marked at the predicted pixel."""
    plt = _pyplot()
    from matplotlib.colors import Normalize

    meas = np.asarray(measured_px, float)
    preds = {"before": np.asarray(before_px, float), "after": np.asarray(after_px, float)}
    err = {k: np.linalg.norm(p - meas, axis=1) * pitch_mm for k, p in preds.items()}
    finite = np.concatenate([e[np.isfinite(e)] for e in err.values()])
    norm = Normalize(0.0, float(finite.max()) if len(finite) and finite.max() > 0 else 1.0)
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6), layout="constrained")
    arrows = None
    for ax, (stage, pred) in zip(axes, preds.items()):
        e = err[stage]
        ok = np.isfinite(e)
        miss = ~np.all(np.isfinite(meas), axis=1) & np.all(np.isfinite(pred), axis=1)
        mean = f"{np.mean(e[ok]):.2f} mm" if ok.any() else "n/a"
        _screen_axes(
            ax, resolution_px, f"{stage} refinement: mean error {mean} ({ok.sum()} touches)"
        )
        d = pred[ok] - meas[ok]
        arrows = ax.quiver(
            *meas[ok].T,
            *d.T,
            e[ok],
            cmap="viridis",
            norm=norm,
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.003,
        )
        ax.scatter(
            *meas[ok].T,
            s=12,
            c=e[ok],
            cmap="viridis",
            norm=norm,
            edgecolors="k",
            lw=0.3,
            label="measured touch",
        )
        if miss.any():
            ax.scatter(*pred[miss].T, s=30, marker="x", c="tab:red", label="miss (predicted)")
        ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(arrows, ax=axes, label="touch error [mm]", shrink=0.85)
    return _save(fig, path)


def error_map_figure(path, grid_x, grid_y, mean_mm, p95_mm, touches_px, resolution_px) -> Path:
    """The predicted touch error over the screen, mean and 95 % point [mm] (gy, gx) at the pixel
    grid ``grid_x`` (gx,), ``grid_y`` (gy,), with the calibration touches (k, 2) on top; NaN cells
    (unreachable) are left blank."""
    plt = _pyplot()
    from matplotlib.ticker import MaxNLocator

    gx, gy = np.asarray(grid_x, float), np.asarray(grid_y, float)
    touches = np.asarray(touches_px, float).reshape(-1, 2)
    touches = touches[np.all(np.isfinite(touches), axis=1)]
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6), layout="constrained")
    for ax, values, what in zip(axes, (mean_mm, p95_mm), ("mean", "95 %")):
        z = np.ma.masked_invalid(np.asarray(values, float).reshape(len(gy), len(gx)))
        _screen_axes(ax, resolution_px, f"predicted touch error, {what}")
        if z.count() and np.ptp(z.compressed()) > 0:
            levels = MaxNLocator(10).tick_values(0.0, float(z.max()))
            filled = ax.contourf(gx, gy, z, levels=levels, cmap="viridis")
            fig.colorbar(filled, ax=ax, label=f"predicted touch error, {what} [mm]", shrink=0.85)
        elif z.count():  # a constant map: one colour, no contours
            mesh = ax.pcolormesh(gx, gy, z, cmap="viridis", shading="nearest")
            fig.colorbar(mesh, ax=ax, label=f"predicted touch error, {what} [mm]", shrink=0.85)
        else:
            ax.text(0.5, 0.5, "no reachable cell", transform=ax.transAxes, ha="center")
        if len(touches):
            ax.scatter(*touches.T, s=5, c="w", edgecolors="k", lw=0.3, label="calibration touch")
            ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def spectrum_figure(path, singular_values, threshold: float = 1.0) -> Path:
    """Singular values of the column-scaled identification Jacobian (each direction's data
    information over its prior information, square-rooted), descending on a log axis; the
    directions below ``threshold`` are left to the prior, zeros are drawn at
    :data:`SPECTRUM_FLOOR`."""
    plt = _pyplot()
    s = np.sort(np.abs(np.asarray(singular_values, float).reshape(-1)))[::-1]
    x = np.arange(1, len(s) + 1)
    zero = s <= SPECTRUM_FLOOR
    fig, ax = plt.subplots(figsize=(7, 4.4), layout="constrained")
    ax.semilogy(x[~zero], s[~zero], "o-", ms=4, color="tab:blue", label="singular value")
    if zero.any():
        ax.semilogy(
            x[zero],
            np.full(zero.sum(), SPECTRUM_FLOOR),
            "v",
            ms=7,
            color="tab:red",
            label=f"zero ({zero.sum()}, drawn at {SPECTRUM_FLOOR:g}): not seen by the data",
        )
    ax.axhline(
        threshold, color="0.4", ls="--", label="prior's information: below it, left to the prior"
    )
    below = int(np.sum(s < threshold))
    ax.set_title(f"identification spectrum: {below} of {len(s)} directions below the prior")
    ax.set_xlabel("direction (sorted by singular value)")
    ax.set_ylabel("singular value\n(data information / prior information)$^{1/2}$ [-]")
    ax.legend(loc="lower left", fontsize=8)
    return _save(fig, path)

"""The experiments' numbers: 2-D errors on the screen, their statistics per quadrant, the paper's
Table 1 (for comparison, quoted from the paper, not measured here) and its layout, joint
deviations, the real NICO sessions' quadrants."""

from __future__ import annotations

import numpy as np

from jaxcal.calib.targets import QUADRANTS, quadrant_of
from jaxcal.robot.constants import rad_to_nico_deg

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


def screen_error_mm(ds, frame) -> np.ndarray:
    """|touch - target| per row in the located screen's metric [mm]; NaN for misses."""
    return np.linalg.norm(frame.to_sim(ds.c_r) - frame.to_sim(ds.target_px), axis=1) * 1e3


def quadrants_of(ds, frame) -> np.ndarray:
    """Each row's target quadrant around the split its session recorded."""
    return quadrant_of(frame.to_sim(ds.target_px)[:, :2], np.asarray(ds.meta["quadrant_split_xy"]))


def joint_diffs_deg(ds) -> np.ndarray:
    """Goal - read-back per row and joint [NICO deg]."""
    return rad_to_nico_deg(ds.j_s) - rad_to_nico_deg(ds.j_r)


def nico_quadrants(ds) -> np.ndarray:
    """Quadrant of each real row: the random sessions by name; others by position, split at the
    middle of the random sessions' targets."""
    rnd = np.isin(ds.set, list(NICO_QUADRANT))
    xy = ds.c_s[:, :2]
    lo, hi = xy[rnd].min(0), xy[rnd].max(0)
    by_pos = quadrant_of(xy, (lo + hi) / 2)
    return np.array([NICO_QUADRANT.get(s, q) for s, q in zip(ds.set, by_pos)])

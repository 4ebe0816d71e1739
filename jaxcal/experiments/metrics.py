"""The experiments' numbers: 2-D errors on the screen, their statistics per quadrant, the paper's
Table 1 (for comparison, quoted from the paper, not measured here) and its layout, joint
deviations, the real NICO sessions' quadrants.

Every length the experiments report (results.json, the printed tables, the figures) is in
millimetres; the paper's Table 1, quoted in centimetres, is converted."""

from __future__ import annotations

import numpy as np

from jaxcal.calib.targets import QUADRANTS, quadrant_of

PAPER_TABLE1_CM = {  # Gavura et al., Table 1: mean +- std [cm], 2-s moves, per quadrant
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
#: the same in millimetres, the unit of every number the experiments report
PAPER_TABLE1 = {
    m: {k: (round(a * 10, 2), round(b * 10, 2)) for k, (a, b) in t.items()}
    for m, t in PAPER_TABLE1_CM.items()
}
#: the real NICO sessions' quadrants (our convention, jaxcal.calib.targets: Q1 near-left,
#: Q2 near-right, Q3 far-right, Q4 far-left; the data's "n" is near, "e" is +y)
NICO_QUADRANT = {"random_ne": "Q1", "random_nw": "Q2", "random_sw": "Q3", "random_se": "Q4"}


def error_stats(err_mm: np.ndarray, quadrant: np.ndarray) -> dict:
    """Mean, standard deviation, median, 95 % point and maximum of 2-D errors [mm], overall and
    per quadrant (mean, standard deviation, count)."""
    e = np.asarray(err_mm, float)
    out = {
        "mean_mm": float(e.mean()),
        "std_mm": float(e.std()),
        "median_mm": float(np.median(e)),
        "p95_mm": float(np.percentile(e, 95)),
        "max_mm": float(e.max()),
        "per_quadrant": {},
    }
    for q in QUADRANTS:
        k = quadrant == q
        out["per_quadrant"][q] = {
            "mean_mm": float(e[k].mean()) if k.any() else None,
            "std_mm": float(e[k].std()) if k.any() else None,
            "n": int(k.sum()),
        }
    return out


def table1(rows: dict[str, dict], paper: bool = True) -> str:
    """The paper's Table 1 layout: 2-D error per quadrant, mean +- std [mm], and overall; with
    ``paper``, each model's row is followed by the paper's for it on the real NICO (Gavura et
    al., Table 1, converted from cm)."""
    width = 16
    head = f"{'[mm]':<18}" + "".join(f"{q:>{width}}" for q in (*QUADRANTS, "all")) + f"{'n':>6}"
    lines = [head, "-" * len(head)]

    def cell(m, s):
        return "-" if m is None else f"{m:.1f} +- {s:.1f}"

    for name, r in rows.items():
        cells = [
            cell(r["per_quadrant"][q]["mean_mm"], r["per_quadrant"][q]["std_mm"]) for q in QUADRANTS
        ]
        cells.append(cell(r["mean_mm"], r["std_mm"]))
        n = r.get("n_eval", "")
        lines.append(f"{name:<18}" + "".join(f"{c:>{width}}" for c in cells) + f"{n:>6}")
        ref = PAPER_TABLE1.get(str(name).lower()) if paper else None
        if ref:
            cells = [cell(*ref[q]) for q in (*QUADRANTS, "mean")]
            label = f"{name} paper, real"
            lines.append(f"{label:<18}" + "".join(f"{c:>{width}}" for c in cells) + f"{'':>6}")
    return "\n".join(lines)


def screen_error_mm(ds, frame) -> np.ndarray:
    """|touch - target| per row in the located screen's metric [mm]; NaN for misses."""
    return np.linalg.norm(frame.to_sim(ds.c_r) - frame.to_sim(ds.target_px), axis=1) * 1e3


def quadrants_of(ds, frame) -> np.ndarray:
    """Each row's target quadrant around the split its session recorded."""
    return quadrant_of(frame.to_sim(ds.target_px)[:, :2], np.asarray(ds.meta["quadrant_split_xy"]))


def joint_diffs_deg(ds) -> np.ndarray:
    """Goal - read-back per row and joint [deg of the joint, not NICO's motor degrees]."""
    return np.degrees(np.asarray(ds.j_s, float) - np.asarray(ds.j_r, float))


def nico_quadrants(ds) -> np.ndarray:
    """Quadrant of each real row: the random sessions by name; others by position, split at the
    middle of the random sessions' targets."""
    rnd = np.isin(ds.set, list(NICO_QUADRANT))
    xy = ds.c_s[:, :2]
    lo, hi = xy[rnd].min(0), xy[rnd].max(0)
    by_pos = quadrant_of(xy, (lo + hi) / 2)
    return np.array([NICO_QUADRANT.get(s, q) for s, q in zip(ds.set, by_pos)])

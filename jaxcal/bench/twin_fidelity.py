"""``python -m jaxcal.bench twin_fidelity``: how close the default twin is to the real NICO.

Figures, each next to the real data's (nico-2d-calibration):
- replay of the recorded 2-s joint goals through the twin (each move from ``home``): distance
  between the twin's touch and the real touch [mm, with the profile's pixel pitch] on the fitted
  sessions (grid + lines, 125 rows) and the held-out ones (random quadrants, 120 rows); misses;
- per-joint median |goal - read-back| [NICO degrees] at 2 s (twin on the replayed goals);
- 1-s and 3-s moves: the twin moves (as in the replay, from above) to IK solutions of the recorded
  targets and its goal - read-back per joint is compared with the recorded
  ``*_joint_diffs.txt`` as distributions (medians of |d| and the two-sample KS statistic). The
  data keep only x, y of those targets ("z from the height grid"); z is taken from the plane
  through the 2-s sessions' commanded targets (the baseline's height compensation of that time,
  1.9 mm from every 2-s target), and, for comparison, from the shared 4x9 height table (a later
  table, about 1 cm higher there, interpolated bilinearly).
- the real NICO's own repeatability: pairs of 2-s rows with the same joint goals, the distance
  between their real touches and how far their read-backs lie apart per joint;
- the twin's on the path a calibration takes (``driver_repeat``): ``--driver-goals`` 2-s goals
  driven through ``make_twin``'s arm (speeds from its read-back, as a driver computes them) with
  noise seeds 1 and 2, as fitted and with the read-back noise off;
- the paper's M1 rebuilt from the 2-s rows (screen located from three edge rows by FK of their
  read-backs) and its mean distance from the commanded targets, on the real rows and on the
  twin's replay of them, beside the paper's M1 (11.5 mm at 2 s);
- both again over ``--seeds`` read-back noise seeds (``noise_seeds``: min, mean, max): the noise
  is drawn per time step, and the paper-style M1 rests on three read-backs, so one seed's figure
  can lie millimetres from another's;
- what the held-out error is made of: the same distances after the twin's touches of each
  session are moved rigidly in the screen plane onto that session's real touches (least squares:
  the screen re-located per session), the correlation per joint between the twin's and the
  real per-row goal - read-back differences, and the profile's own kinematics (FK and pixel
  frame, no physics) at the real read-backs and at the twin's touch-down joints: the profile is
  fitted to the latter, the real read-backs are taken after the arm has pushed on.
Bands (issue 3): held-out mean distance <= 4 mm; 2-s medians within +-0.3 NICO degrees.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import ks_2samp

from jaxcal.backends.twin import default_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.bench._common import add_real_data_robot, check_real_data_robot, emit
from jaxcal.cli.options import add_profile
from jaxcal.data.nico2d import ROBOT, load_2s_runs, load_xy_runs, rad_to_nico_deg
from jaxcal.experiments.twin_fit import profile_kinematics_mm
from jaxcal.experiments.twin_replay import (
    driver_replay,
    near_pairs,
    readback_spread_deg,
    replay,
    replay_goals,
    train_mask,
)
from jaxcal.geometry.heights import HeightGrid
from jaxcal.geometry.screen import locate_screen
from jaxcal.geometry.workspace import largest_triangle_of
from jaxcal.kinematics import ForwardKinematics, IKOptions, IKSolver
from jaxcal.paths import nico_dataset, shared_path
from jaxcal.robot import load_nico, load_robot


def _diffs(duration: str) -> np.ndarray:
    files = sorted((nico_dataset() / "model1" / duration).rglob("*_joint_diffs.txt"))
    rows = []
    for f in files:
        text = f.read_text().replace(",", " ")
        rows.append(np.loadtxt(text.splitlines(), ndmin=2))
    return np.vstack(rows)


def _targets(duration: str, z_from: str, runs_2s) -> np.ndarray:
    """The recorded x, y of a 1-s / 3-s run's targets and a z: ``"2s"``, the least-squares plane
    through the 2-s commanded targets; ``"table"``, the shared 4x9 height table."""
    _, xy, _ = load_xy_runs(nico_dataset() / "model1" / duration)
    if z_from == "2s":
        t = runs_2s.target_m
        coef, *_ = np.linalg.lstsq(np.c_[np.ones(len(t)), t[:, :2]], t[:, 2], rcond=None)
        return np.c_[xy, np.c_[np.ones(len(xy)), xy] @ coef]
    table = np.loadtxt(shared_path("nico", "z_grid_right_arm.csv"), delimiter=",", skiprows=1)
    grid = HeightGrid.from_points(table)  # bilinear, clamped at the edges
    return np.c_[xy, np.asarray(grid(xy))]


def _repeatability(runs, pitch, twin_read) -> dict:
    """The real NICO against itself: pairs of 2-s rows whose joint goals agree within 0.5 deg on
    every joint, and how far apart their real touches are [mm] (a floor for any twin); how far
    their read-backs lie apart, the real ones and the twin's (``twin_read``, its replay)."""
    pairs = near_pairs(runs.q_goal)
    d = np.array([np.linalg.norm((runs.touch_px[i] - runs.touch_px[j]) * pitch) for i, j in pairs])

    def spread(q_read):
        return _per_joint(np.median(readback_spread_deg(runs.q_goal, q_read, pairs), 0))

    return {
        "pairs": len(pairs),
        "mean_mm": float(d.mean()) if len(d) else None,
        "median_mm": float(np.median(d)) if len(d) else None,
        "max_mm": float(d.max()) if len(d) else None,
        "pairs_within_one_session": int(sum(runs.session[i] == runs.session[j] for i, j in pairs)),
        # how differently the encoders read at (nearly) the same goals, their goals' difference
        # taken out: what the driver, which plans each move from a read-back, really sees
        "readback_spread_median_deg": spread(runs.q_read) if pairs else None,
        "twin_readback_spread_median_deg": spread(twin_read) if pairs else None,
    }


def _driver_repeat(profile, runs, pitch, n: int) -> dict:
    """The twin against itself on the path a calibration takes (:func:`driver_replay`): ``n``
    of the 2-s goals, noise seeds 1 and 2, how far the same goal's touches land apart [mm]; as
    fitted, and with the read-back noise off (the touch noise alone then parts them)."""
    rows = np.linspace(0, len(runs.q_goal) - 1, n).astype(int)
    quiet = profile.replace(joints={"readback_noise_rad": [0.0] * len(runs.q_goal[0])})
    out = {"goals": n, "seeds": [1, 2]}
    for key, p in (("as_fitted", profile), ("readback_noise_off", quiet)):
        a, b = (driver_replay(p, runs.q_goal[rows], seed) for seed in (1, 2))
        d = np.linalg.norm((a - b) * pitch, axis=1)
        d = d[np.isfinite(d)]
        out[key] = {
            "mean_mm": float(d.mean()),
            "median_mm": float(np.median(d)),
            "max_mm": float(d.max()),
            "share_over_1mm": float(np.mean(d > 1.0)),
            "pairs": len(d),
        }
    return out


def _per_joint(values) -> dict:
    return dict(zip(load_robot(ROBOT).joint_names, [round(float(v), 3) for v in values]))


def _rigid_2d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` (n, 2) moved by the rotation + translation that brings it closest to ``b``."""
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(u @ vt))
    rot = u @ np.diag([1.0, d]) @ vt  # a @ rot: the proper rotation of the Procrustes fit
    return (a - ca) @ rot + cb


def _per_session_screen(runs, touches, pitch, rows) -> float:
    """Mean twin-real touch distance [mm] over ``rows`` once each session's twin touches are
    re-located rigidly in the screen plane onto its real touches."""
    d = []
    for s in np.unique(runs.session[rows]):
        m = rows & (runs.session == s) & np.isfinite(touches[:, 0])
        moved = _rigid_2d(touches[m] * pitch, runs.touch_px[m] * pitch)
        d.append(np.linalg.norm(moved - runs.touch_px[m] * pitch, axis=1))
    return float(np.concatenate(d).mean())


def _profile_kinematics(profile, runs, train, contact) -> dict:
    """Mean distance [mm] between the real touches and the profile's kinematic prediction (FK
    and pixel frame of the profile, no physics) at the real read-backs, and at the joints where
    the twin's finger met the glass in the replay (rows it touched)."""
    hit = np.isfinite(contact[:, 0])
    real = profile_kinematics_mm(profile, runs, runs.q_read)
    twin = profile_kinematics_mm(profile, runs, np.where(hit[:, None], contact, runs.q_read))
    out = {}
    for name, rows in (("fitted", train), ("heldout", ~train)):
        out[f"real_readbacks_{name}"] = float(real[rows].mean())
        out[f"twin_contacts_{name}"] = float(twin[rows & hit].mean())
    return out


def _paper_m1_mm(touch_px: np.ndarray, q_read: np.ndarray, target_xy: np.ndarray) -> float:
    """The paper's M1 rebuilt from a set of 2-s rows: the screen located from the three rows whose
    touches span the largest triangle (the paper's "three reachable edge points"; nominal FK of
    their read-backs), each touch mapped through it to simulator x, y, and the mean distance
    [mm] from the row's commanded target x, y: how far M1's map is from where the arm went."""
    rows = np.flatnonzero(np.isfinite(touch_px[:, 0]))
    ref = rows[largest_triangle_of(touch_px[rows])]
    fk = ForwardKinematics(load_nico())
    frame = locate_screen(touch_px[ref], np.asarray(fk.position(q_read[ref])), (1920, 1080))
    xy = frame.to_sim(touch_px[rows])[:, :2]
    return float(np.linalg.norm(xy - target_xy[rows], axis=1).mean() * 1e3)


def _over_seeds(profile, runs, train, n_seeds: int, seed0) -> dict:
    """The held-out replay and the twin's paper-style M1 over read-back noise seeds 0..n-1
    (``seed0``: seed 0's replay, already made): min, mean and max of each."""
    pitch = profile.get("screen", "pixel_pitch_mm")
    heldout, m1 = [], []
    for seed in range(n_seeds):
        touches, q_read = seed0 if seed == 0 else replay(profile, runs, seed=seed)[:2]
        dist = np.linalg.norm((touches - runs.touch_px) * pitch, axis=1)
        heldout.append(float(np.nanmean(dist[~train])))
        m1.append(_paper_m1_mm(touches, q_read, runs.target_m[:, :2]))

    def spread(v):
        return {"min": min(v), "mean": float(np.mean(v)), "max": max(v)}

    return {"seeds": n_seeds, "heldout_mean_mm": spread(heldout), "m1_paper_style_mm": spread(m1)}


def _ik(targets: np.ndarray) -> np.ndarray:
    robot = load_nico()
    home = robot.keyframe("home")
    solver = IKSolver(ForwardKinematics(robot), IKOptions(rest_gain=0.2), rest_q=home)
    return np.asarray(
        solver.solve(targets, q_init=np.broadcast_to(home, (len(targets), 6))).q, dtype=float
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench twin_fidelity")
    add_profile(ap)
    ap.add_argument(
        "--seeds", type=int, default=6, help="read-back noise seeds for noise_seeds (default 6)"
    )
    ap.add_argument(
        "--driver-goals",
        type=int,
        default=60,
        help="2-s goals for driver_repeat, the twin against itself (default 60)",
    )
    add_real_data_robot(ap)
    args = ap.parse_args(argv)
    check_real_data_robot(ap, args.robot)
    if args.seeds < 1:
        ap.error(f"--seeds must be >= 1, got {args.seeds}")
    profile = TwinProfile.load(args.profile) if args.profile else default_profile()
    runs = load_2s_runs()
    t0 = time.perf_counter()
    touches, q_read, contact = replay(profile, runs)
    pitch = profile.get("screen", "pixel_pitch_mm")
    dist = np.linalg.norm((touches - runs.touch_px) * pitch, axis=1)
    train = train_mask(runs)
    real_d = rad_to_nico_deg(runs.q_goal) - rad_to_nico_deg(runs.q_read)
    twin_d = rad_to_nico_deg(runs.q_goal) - rad_to_nico_deg(q_read)
    real_med, twin_med = np.median(np.abs(real_d), 0), np.median(np.abs(twin_d), 0)
    figures = {
        "profile_id": profile.id,
        "replay_2s": {
            "fitted_mean_mm": float(np.nanmean(dist[train])),
            "heldout_mean_mm": float(np.nanmean(dist[~train])),
            "heldout_median_mm": float(np.nanmedian(dist[~train])),
            "misses_fitted": int(np.isnan(dist[train]).sum()),
            "misses_heldout": int(np.isnan(dist[~train]).sum()),
            "band_heldout_mean_mm": 4.0,
        },
        "real_repeatability_2s": _repeatability(runs, pitch, q_read),
        "heldout_mean_mm_screen_relocated_per_session": _per_session_screen(
            runs, touches, pitch, ~train
        ),
        "m1_paper_style_mm": {
            "real": _paper_m1_mm(runs.touch_px, runs.q_read, runs.target_m[:, :2]),
            "twin_replay": _paper_m1_mm(touches, q_read, runs.target_m[:, :2]),
            "paper_m1_mm": 11.5,
        },
        "noise_seeds": _over_seeds(profile, runs, train, args.seeds, (touches, q_read)),
        "driver_repeat": _driver_repeat(profile, runs, pitch, args.driver_goals),
        "per_row_diff_correlation_2s": _per_joint(
            [np.corrcoef(real_d[:, j], twin_d[:, j])[0, 1] for j in range(6)]
        ),
        "joint_median_abs_diff_2s_nico_deg": {
            "twin": _per_joint(twin_med),
            "real": _per_joint(real_med),
            "within_0.3": bool(np.all(np.abs(twin_med - real_med) <= 0.3)),
        },
    }
    for name, seconds in (("1second", 1.0), ("3seconds", 3.0)):
        real = _diffs(name)
        out = {"real_median_abs": _per_joint(np.median(np.abs(real), 0))}
        for z_from in ("2s", "table"):
            goals = _ik(_targets(name, z_from, runs))
            read = replay_goals(profile, goals, seconds).q_read
            twin = rad_to_nico_deg(goals) - rad_to_nico_deg(read)
            ks = [ks_2samp(twin[:, j], real[:, j]).statistic for j in range(6)]
            key = "" if z_from == "2s" else "_z_from_table"
            out[f"twin_median_abs{key}"] = _per_joint(np.median(np.abs(twin), 0))
            out[f"ks_statistic{key}"] = _per_joint(ks)
            out[f"ks_mean{key}"] = round(float(np.mean(ks)), 3)
        figures[f"joint_diffs_{name}"] = out
    # last: the refinement's touch model switches JAX to float64, which the IK above does not use
    figures["profile_kinematics_mm"] = _profile_kinematics(profile, runs, train, contact)
    figures["wall_s"] = time.perf_counter() - t0
    r = figures["replay_2s"]
    print(
        f"2-s replay: twin vs real touch {r['fitted_mean_mm']:.2f} mm fitted, "
        f"{r['heldout_mean_mm']:.2f} mm held out (band <= 4), misses "
        f"{r['misses_fitted']}+{r['misses_heldout']}"
    )
    for j, n in enumerate(load_robot(ROBOT).joint_names):
        print(f"  {n:13s} median |goal-read| 2 s: twin {twin_med[j]:.2f}  real {real_med[j]:.2f}")
    emit("twin_fidelity", figures)
    return 0

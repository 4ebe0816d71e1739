"""``collect_active``: a calibration whose touches are chosen online. The screen is located with
the reference touches, ``seed_touches`` targets are spread over the reachable screen, and then,
touch after touch: refine on the touches so far, score the candidate points
(:mod:`jaxcal.refine.selection`: D-optimal by default), touch the best; until the ``budget``
or until the predicted 95 % touch error falls under ``stop_mm`` at the *worst* reachable
candidate (not the median: a calibration is trusted over the whole screen, and the edges are
where it is weakest).

Measured (``python -m jaxcal.experiments.active``, default twin, seed 0, 50 evaluation
targets; 2026-12-17): spread touches reach the twin's floor of about 3 mm mean from 10 touches
(3.2 mm at 10 and at 40), while the chosen ones did worse, 4.5-5.2 mm at 10-40 touches with the
D-optimal criterion and 3.6-4.9 mm with ``mean_error``. The criterion trusts the model: it
picks rim points and postures with large servo shortfalls, and the refits they feed drift to
implausible parameters (the shoulder's offset 4 prior sd out) that spread touches do not reach.
Prefer ``collect_spread`` on an arm like the twin, whose touches the model explains only to
about 2.5 mm; choosing pays where the model explains its touches to about their noise.

The run folder is the procedure's (:mod:`jaxcal.runs.collect`). Every choice is a journal
record (``choice``: the step, the candidate and its pixel, the criterion's value, the predicted
error map and its median and worst 95 % before and after the touch, the fit's noise; ``stop``
where the rule ended the run).
A resumed run replays the journaled choices instead of refitting (checking that its candidate
grid is the journal's) and only refits from where the journal ends, so it makes the same
choices; each step refits from the prior means on its touches alone, so that a step computed
after a resume is the one an uninterrupted run computes.

The recording adds, on the ``touch`` timeline at the chosen touch: ``px/PHASE/active/candidates``
(the candidate map coloured by its predicted 95 % error, the scale of
:data:`jaxcal.recording.refine_views.ERROR_SCALE_MM`), ``px/PHASE/active/chosen`` and
``errors/predicted_p95_mm/{worst,median}_{before,after}``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

from jaxcal.backends.open import BackendSpec
from jaxcal.calib import targets as T
from jaxcal.calib.journal import JournalError
from jaxcal.calib.procedure import Calibration, CalibrationConfig
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.errors import InvalidValueError, check_choice
from jaxcal.kinematics.reach import WORKSPACE_TOL_M
from jaxcal.recording.refine_views import error_colors
from jaxcal.recording.run_recording import TIMELINE
from jaxcal.refine.data import screen_guess_of, touches_of
from jaxcal.refine.groups import check_groups
from jaxcal.refine.selection import CRITERIA, ActiveSelector, candidate_grid, fingerprint
from jaxcal.refine.selection import score_candidates as score_candidates
from jaxcal.runs.folder import RunFolder
from jaxcal.runs.session import prepare_run, run_session

SEED_TARGETS = ("spread", "random")
#: candidates nearer than this to an earlier touch are left out [mm] (see
#: :mod:`jaxcal.refine.selection`): less than the 24 x 15 grid's spacing (17-19 mm on
#: NICO's panel), so that only a touched point itself and its close surroundings go
MIN_GAP_MM = 15.0
#: candidates nearer to the earlier touches than this fraction of the farthest candidate's
#: distance are left out (see :func:`_apart`)
SPREAD = 0.5


def random_targets(ws, frame, n: int, margin_px: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` pixels uniform over the reachable screen (``margin_px`` inside the workspace's
    and the panel's edge), by rejection."""
    w, h = frame.resolution_px
    picked = np.zeros((0, 2))
    for _ in range(1000):
        cand = rng.uniform([margin_px, margin_px], [w - margin_px, h - margin_px], (256, 2))
        picked = np.r_[picked, cand[ws.contains(cand, margin_px)]][:n]
        if len(picked) == n:
            return picked
    raise InvalidValueError(f"the workspace has no room {margin_px:g} px inside its edge")


@dataclasses.dataclass(frozen=True)
class ActiveSettings:
    """How an active collection chooses its touches. ``budget`` touches (the seed touches
    included; the reference touches that locate the screen are not in the dataset), each after
    the first ``seed_touches`` chosen by ``criterion`` among a ``candidates`` = (gx, gy) grid
    over the reachable screen; stop early once the predicted 95 % error is under ``stop_mm``
    [mm] at every reachable candidate. ``seed_targets``: ``'spread'``
    (:func:`jaxcal.calib.targets.spread_targets`) or ``'random'`` (uniform over the reachable
    screen); with ``budget == seed_touches`` nothing is chosen (a plain spread or random
    collection). ``min_gap_mm``: candidates nearer than this to an earlier touch are left out,
    and so are those nearer than ``spread`` times the farthest candidate's distance to its
    nearest touch (:func:`_apart`). ``groups``: what the refits fit (default: the
    refinement's)."""

    budget: int
    seed_touches: int = 8
    stop_mm: float | None = None
    candidates: tuple[int, int] = (24, 15)
    criterion: str = "d_optimal"
    seed_targets: str = "spread"
    min_gap_mm: float = MIN_GAP_MM
    spread: float = SPREAD
    groups: tuple[str, ...] | None = None

    def to_task(self) -> dict:
        """The settings, validated (before a run folder is made), as ``run.json`` keeps them."""
        budget, seed_touches = int(self.budget), int(self.seed_touches)
        stop_mm, candidates = self.stop_mm, self.candidates
        min_gap_mm, spread = self.min_gap_mm, self.spread
        if seed_touches < 1:
            raise InvalidValueError(
                f"seed_touches must be >= 1 (a fit needs touches), got {seed_touches}"
            )
        if budget < seed_touches:
            raise InvalidValueError(
                f"the budget ({budget} touches) is smaller than the seed touches "
                f"({seed_touches}): the budget counts them too; give budget >= seed_touches"
            )
        if stop_mm is not None and not (np.isfinite(stop_mm) and stop_mm > 0):
            raise InvalidValueError(f"stop_mm must be > 0 [mm] or None, got {stop_mm}")
        check_choice("selection criterion", self.criterion, CRITERIA)
        check_choice("seed targets", self.seed_targets, SEED_TARGETS)
        if not (np.isfinite(min_gap_mm) and min_gap_mm >= 0):
            raise InvalidValueError(f"min_gap_mm must be >= 0 [mm], got {min_gap_mm}")
        if not (np.isfinite(spread) and 0 <= spread <= 1):
            raise InvalidValueError(f"spread must be in [0, 1] (0: no spacing rule), got {spread}")
        shape = [int(n) for n in candidates]
        if len(shape) != 2 or min(shape) < 2:
            raise InvalidValueError(
                f"candidates is a grid shape (gx, gy), each >= 2; got {candidates}"
            )
        return {
            "kind": "collect_active",
            "budget": budget,
            "seed_touches": seed_touches,
            "stop_mm": None if stop_mm is None else float(stop_mm),
            "candidates": shape,
            "criterion": self.criterion,
            "seed_targets": self.seed_targets,
            "min_gap_mm": float(min_gap_mm),
            "spread": float(spread),
            "groups": None if self.groups is None else list(check_groups(self.groups)),
        }


def collect_active(
    out: Path,
    backend: BackendSpec | str = "twin",
    config: CalibrationConfig | None = None,
    settings: ActiveSettings | None = None,
    *,
    resume: bool = False,
    record: bool = True,
    progress: Callable[[str, int, int], None] | None = None,
    confirm: Callable[[str], None] | None = None,
) -> CalibrationDataset:
    """Collect touches chosen online as ``settings`` say (:class:`ActiveSettings`; a resumed
    run takes its settings from the run folder). ``backend``: a
    :class:`~jaxcal.backends.open.BackendSpec` or a backend's name. Journaled and resumable
    like :func:`jaxcal.runs.collect.calibrate`; returns the dataset (also the run folder's
    dataset file)."""
    out = Path(out)
    task = None
    if not resume:
        if not isinstance(settings, ActiveSettings):
            raise InvalidValueError(
                "collect_active needs settings=ActiveSettings(budget=N, ...) (at least the "
                f"number of touches); got {settings!r}"
            )
        task = settings.to_task()
    spec, config, task = prepare_run(out, resume, backend, config, task)
    if task.get("kind") != "collect_active":
        raise InvalidValueError(
            f"{out} holds a {task.get('kind') or 'calibrate'} run, not an active collection: "
            "resume it with the strategy it was started with"
        )
    ds = run_session(out, spec, config, record, progress, confirm, lambda c: _run(c, config, task))
    ds.save(RunFolder(out).dataset)
    return ds


def _run(cal: Calibration, cfg: CalibrationConfig, task: dict) -> CalibrationDataset:
    frame = cal.frame = cal.locate()
    ws = cal.workspace(frame, cfg.hover_m)
    n_seed, name = task["seed_touches"], task["seed_targets"]
    if name == "spread":
        seeds = T.spread_targets(ws, frame, n_seed, cfg.margin_px)
    else:
        seeds = random_targets(ws, frame, n_seed, cfg.margin_px, np.random.default_rng(cfg.seed))
    if cal.rec:
        cal.rec.workspace(ws, frame)
        cal.rec.targets([(name, seeds)], frame)
    press = np.array([0.0, 0.0, cfg.press_m])

    def aim(px):
        return frame.to_sim(px) - press

    meta = dict(
        cal.meta,
        screen=frame.to_dict(),
        config=cfg.to_dict(),
        workspace_polygon_px=ws.polygon_px.tolist(),
        reference_touches=len(cal.reference_pixels()),
        active=task,
    )
    records = cal.touch_all(aim, [(name, seeds)])
    if len(records) < task["budget"]:
        records += _choose_and_touch(cal, task, meta, records, ws, frame, aim)
    return CalibrationDataset.from_records(meta, records)


def _choose_and_touch(cal: Calibration, task, meta, seed_records, ws, frame, aim) -> list[dict]:
    """The active part of the run: replay the journaled choices, then choose live."""
    px, valid = candidate_grid(ws, frame, task["candidates"], cal.cfg.margin_px)
    sha = fingerprint(px)
    # the goals every candidate is touched with, solved together once: the rows a touch adds
    # are predicted at them (the IK's answer for a point can differ between batches)
    c_s = aim(px)
    q_touch, res = cal.aim.solve_glass(c_s)
    valid = valid & (res < WORKSPACE_TOL_M)
    logged = [r for r in cal.io.journal.records if r.get("kind") in ("choice", "stop")]
    records, selector = list(seed_records), None
    budget, stop_mm = task["budget"], task["stop_mm"]
    step = 0
    while len(records) < budget:
        if step < len(logged):
            kind, entry = _replayed(logged[step], step, px, sha)
        else:
            ds = CalibrationDataset.from_records(meta, records)
            if selector is None:  # built on the first live step: a replayed one needs no fit
                selector = ActiveSelector(
                    cal.robot,
                    screen_guess_of(ds),
                    task["groups"],
                    budget,
                    px,
                    valid,
                    q_touch,
                    task["criterion"],
                )
            entry = {"step": step, "touch": len(records), "candidates_sha256": sha}
            allowed = _apart(
                frame, px, valid, records, task.get("min_gap_mm", 0.0), task.get("spread", 0.0)
            )
            entry.update(selector.step(touches_of(ds, robot=cal.robot), allowed))
            worst = entry["p95_before_mm"]["worst"]
            kind = "stop" if stop_mm is not None and worst < stop_mm else "choice"
        cal.io.log(kind, durable=True, **entry)
        record_choice(cal.rec, kind, entry, px, valid)
        if kind == "stop":
            break
        i = entry["candidate"]
        records.append(_touch(cal, px[i], c_s[i], q_touch[i], res[i], len(records)))
        cal.progress("active", len(records) - len(seed_records), budget - len(seed_records))
        step += 1
    return records[len(seed_records) :]


def _apart(frame, px, valid, records, gap_mm: float, spread: float = 0.0) -> np.ndarray:
    """The valid candidates at least ``gap_mm`` from every target touched so far (on the
    located screen), and at least ``spread`` times as far from them as the farthest valid
    candidate is; all valid ones where that leaves none.

    The ``spread`` rule keeps the chosen touches spread over the screen while they pick the
    most informative point among the far ones. Information criteria assume that the model is
    right; where it is not (on the twin, what the refinement cannot explain is as large as the
    touch noise), their choices go to the few points of most leverage, and the fit follows
    the model's error there: spread designs bound that bias (Box and Draper, "A basis for the
    selection of a response surface design", JASA 1959)."""
    done = frame.to_sim(np.array([r["target_px"] for r in records], float))
    d = np.linalg.norm(frame.to_sim(px)[:, None] - done[None], axis=2).min(axis=1)
    far = spread * d[valid].max() if valid.any() else 0.0
    apart = valid & (d * 1e3 >= gap_mm) & (d >= far)
    return apart if apart.any() else valid


def _replayed(logged: dict, step: int, px: np.ndarray, sha: str) -> tuple[str, dict]:
    """A journaled choice (or stop) as this run's, after checking that it is this step's and
    was made among the same candidates."""
    entry = {k: v for k, v in logged.items() if k not in ("kind", "seq")}
    i = entry.get("candidate", -1)
    same = (
        entry.get("step") == step
        and entry.get("candidates_sha256") == sha
        and 0 <= i < len(px)
        and np.array_equal(px[i], np.asarray(entry.get("px"), float))
    )
    if not same:
        raise JournalError(
            f"journal choice #{step} (step {entry.get('step')}, pixel {entry.get('px')}, "
            f"candidates {entry.get('candidates_sha256')}) is not this run's step {step} among "
            f"candidates {sha}: the run's configuration or code changed"
        )
    return logged["kind"], entry


def _touch(cal: Calibration, px, c_s, j_s, ik_res, index: int) -> dict:
    """One touch at pixel ``px``: its simulator target ``c_s`` (the located plane pressed in,
    as the seed touches aim) and joint goals ``j_s``; row ``index`` of the run."""
    hover = c_s + np.array([0.0, 0.0, cal.cfg.hover_m])
    q_above, _ = cal.aim.solve(hover[None], q_init=j_s[None])
    return cal.touch_one(index, "active", px, c_s, j_s, q_above[0], ik_res)


def record_choice(recorder, kind: str, entry: dict, px, valid) -> None:
    """Log a choice to the run's recording (a :class:`jaxcal.recording.run_recording.Recorder`, or
    None): the candidate map, the chosen point, the predicted error before and after."""
    if recorder is None:
        return
    rr, rec = recorder.rr, recorder.rec
    rec.set_time(TIMELINE, sequence=recorder.step(entry["touch"]))
    p95 = np.array([np.nan if v is None else v for v in entry["map_p95_mm"]], float)
    ok = np.isfinite(p95) & np.asarray(valid, bool)
    rec.log(
        recorder.entity("px", "active/candidates"),
        rr.Points2D(
            np.asarray(px, float)[ok],
            radii=6,
            colors=error_colors(p95[ok]),
            labels=[f"95 % {v:.2f} mm" for v in p95[ok]],
            show_labels=False,
            draw_order=-1.0,
        ),
    )
    label = "stop" if kind == "stop" else f"{entry['criterion']} {entry['value']:.3g}"
    rec.log(
        recorder.entity("px", "active/chosen"),
        rr.Points2D([entry["px"]], radii=12, colors=[255, 255, 255], labels=[label]),
    )
    for when in ("before", "after"):
        for stat in ("worst", "median"):
            value = entry[f"p95_{when}_mm"][stat]
            rec.log(f"errors/predicted_p95_mm/{stat}_{when}", rr.Scalars(value))

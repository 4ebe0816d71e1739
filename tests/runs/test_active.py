"""Touches chosen online: the selection step on synthetic cases (the known best, the log det
computed the long way, the posterior after a touch), the touch rows against the fit's own, and
one collection on the twin (budget, journal, recording), resumed from where kills leave it (the
same choices; the stop rule), a tampered choice refused, bad settings refused."""

import functools
import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.backends.open import BackendSpec
from jaxcal.calib import journal as J
from jaxcal.cli import main as cli
from jaxcal.errors import InvalidValueError
from jaxcal.experiments.active import run as run_experiment
from jaxcal.refine import Refinement, TouchData, TouchModel
from jaxcal.refine import selection as S
from jaxcal.refine.errormap import predicted_error, touch_jacobian
from jaxcal.robot.nominal_scene import nominal_screen_frame
from jaxcal.runs import active as A
from jaxcal.runs.active import ActiveSettings, collect_active

BUDGET, SEEDS, GRID = 6, 4, (8, 5)


def _choices(out, kinds=("choice",)):
    return [r for r in J.read_journal(out / "journal.jsonl")[0] if r.get("kind") in kinds]


def test_d_optimal_score_is_the_log_det_gain_of_the_information():
    """log det(I + g C g' / s^2) against log det(I + g'g / s^2) - log det(I) computed on the
    full p x p information; the map after the touch against the posterior recomputed."""
    rng = np.random.default_rng(0)
    p, k, s, scatter = 5, 7, 0.7, 0.3
    Jd = rng.normal(size=(12, p))
    info = Jd.T @ Jd
    C = np.linalg.inv(info)
    G = rng.normal(size=(k, 2, p))
    ones = np.ones(k, bool)
    best, score, before, after = S.score_candidates(G, G, ones, ones, C, s, scatter)
    brute = [
        np.linalg.slogdet(info + G[i].T @ G[i] / s**2)[1] - np.linalg.slogdet(info)[1]
        for i in range(k)
    ]
    np.testing.assert_allclose(score, brute, rtol=1e-10)
    assert int(best) == int(np.argmax(brute))
    C_after = np.linalg.inv(info + G[best].T @ G[best] / s**2)
    np.testing.assert_allclose(after, predicted_error(G, C_after, scatter)[1], rtol=1e-9)
    np.testing.assert_allclose(before, predicted_error(G, C, scatter)[1], rtol=1e-12)
    assert np.all(after <= before + 1e-12)  # a touch never makes the map worse
    # mean_error: the drop of the map's mean tr(G C G') the touch's rows bring
    _, drop, _, _ = S.score_candidates(G, G, ones, ones, C, s, scatter, "mean_error")

    def mean_var(cov):
        return np.mean([np.trace(g @ cov @ g.T) for g in G])

    brute = [mean_var(C) - mean_var(np.linalg.inv(info + g.T @ g / s**2)) for g in G]
    np.testing.assert_allclose(drop, brute, rtol=1e-9)
    valid = np.ones(k, bool)
    valid[best] = False
    best2, score2, _, _ = S.score_candidates(G, G, ones, valid, C, s, scatter)
    assert int(best2) != int(best) and score2[best] == -np.inf


@pytest.mark.parametrize("criterion", S.CRITERIA)
def test_the_choice_lands_where_the_uncertain_parameter_shows(criterion):
    """Two parameters over 11 candidates along the screen: the first well known and seen most
    on the left, the second poorly known and seen only on the right half, most at the edge.
    Every criterion touches the right edge."""
    x = np.linspace(0.0, 1.0, 11)
    G = np.zeros((11, 2, 2))
    G[:, 0, 0] = 10 * (1 - x)  # [mm per unit], sd 0.01: 0.1 mm at most
    G[:, 1, 1] = 4 * np.clip(x - 0.5, 0, None)  # sd 1: up to 2 mm
    C = np.diag([1e-4, 1.0])
    ones = np.ones(11, bool)
    best, score, _, _ = S.score_candidates(G, G, ones, ones, C, 0.5, 0.2, criterion)
    assert int(best) == 10
    assert np.all(np.diff(score[5:]) > 0)  # more where the parameter shows more


def test_candidates_near_earlier_touches_are_left_out():
    frame = nominal_screen_frame()
    px = S.candidate_pixels(frame.resolution_px, (5, 3), 60.0)
    valid = np.ones(len(px), bool)
    valid[0] = False
    touched = [{"target_px": (px[7] + [10.0, 0.0]).tolist()}]  # 2.5 mm from candidate 7
    apart = A._apart(frame, px, valid, touched, 15.0)
    assert not apart[7] and not apart[0] and apart.sum() == len(px) - 2
    assert A._apart(frame, px, valid, touched, 0.0).sum() == len(px) - 1
    everywhere = A._apart(frame, px, valid, touched, 1e4)  # nothing left: the gap is dropped
    np.testing.assert_array_equal(everywhere, valid)


def test_the_spread_rule_keeps_only_candidates_far_from_the_touches():
    """``spread``: a candidate stays only if its distance to the nearest touch is at least that
    fraction of the farthest valid candidate's; 0 keeps all (no gap given), 1 only the
    farthest."""
    frame = nominal_screen_frame()
    px = S.candidate_pixels(frame.resolution_px, (7, 4), 60.0)
    valid = np.ones(len(px), bool)
    touched = [{"target_px": px[0].tolist()}, {"target_px": px[9].tolist()}]
    done = frame.to_sim(np.array([t["target_px"] for t in touched]))
    d = np.linalg.norm(frame.to_sim(px)[:, None] - done[None], axis=2).min(axis=1)
    half = A._apart(frame, px, valid, touched, 0.0, 0.5)
    np.testing.assert_array_equal(half, d >= 0.5 * d.max())
    assert 1 < half.sum() < len(px) - 2
    np.testing.assert_array_equal(A._apart(frame, px, valid, touched, 0.0, 1.0), d == d.max())
    np.testing.assert_array_equal(A._apart(frame, px, valid, touched, 0.0, 0.0), valid)
    # the farthest counts among the valid candidates only
    valid[np.argmax(d)] = False
    far = A._apart(frame, px, valid, touched, 0.0, 1.0)
    assert far.sum() >= 1 and not far[np.argmax(d)]


def _rows(robot, q, px, goal_shift):
    q = np.asarray(q, float)
    return TouchData.from_arrays(q, px, q_goal=q + goal_shift, robot=robot)


def test_touch_rows_are_the_fits_rows(nico):
    """What the selection predicts a touch adds (touch_jacobian at the touch's read-backs,
    goals and torques) is the fit's own glass rows there, times the noise: pitch, servo blend
    and all (a touch on its own predicted pixel, so the residual is zero)."""
    model = TouchModel(nico, nominal_screen_frame())
    ref = Refinement(model)
    theta = ref.initial()
    theta["pixel_pitch"] = jnp.array([0.004, -0.003])
    theta["servo_blend"] = jnp.full(6, 0.3)
    rng = np.random.default_rng(1)
    q = nico.keyframe("home") + rng.normal(0, 0.15, (3, 6))
    shift = rng.normal(0, 0.02, (3, 6))
    probe = _rows(nico, q, np.zeros((3, 2)), shift)
    px, _ = model.predict(theta, model.joint_angles(theta, probe))
    data = _rows(nico, q, np.asarray(px), shift)
    G = np.asarray(jax.jit(functools.partial(touch_jacobian, ref))(theta, data))
    fixed = {g: theta[g] for g in theta if g not in model.groups}
    prior = ref.prior_arrays()

    def glass(x):  # the fit's residual vector starts with the touches' glass rows
        return model.residuals(ref.unflatten(x), data, prior, fixed)[: 2 * data.n_rows]

    rows = np.asarray(jax.jit(jax.jacfwd(glass))(ref.flatten(theta))).reshape(3, 2, -1)
    np.testing.assert_allclose(G, rows * float(prior["noise_mm"]), atol=1e-9)
    i = model.groups.index("pixel_pitch")
    col = sum(int(np.prod(model.shapes[g])) for g in model.groups[:i])
    assert np.abs(G[:, :, col : col + 2]).max() > 10  # the pitch shows (mm per unit)


def test_padding_adds_nothing_to_the_fit(nico):
    model = TouchModel(nico, nominal_screen_frame())
    ref = Refinement(model)
    theta = ref.initial()
    q = nico.keyframe("home") + np.random.default_rng(2).normal(0, 0.1, (3, 6))
    data = _rows(nico, q, np.array([[500.0, 400.0], [900.0, 300.0], [np.nan, np.nan]]), 0.01)
    big = S.padded(data, 7)
    assert big.n_rows == 7 and np.all(np.asarray(big.weight)[3:] == 0)
    fixed = {g: theta[g] for g in theta if g not in model.groups}
    free = {g: theta[g] for g in model.groups}
    cost = jax.jit(lambda d: jnp.sum(model.residuals(free, d, ref.prior_arrays(), fixed) ** 2))
    r = [cost(d) for d in (data, big)]
    assert float(r[0]) == pytest.approx(float(r[1]), rel=1e-12)
    with pytest.raises(InvalidValueError, match="do not fit"):
        S.padded(big, 3)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("active") / "run"
    settings = ActiveSettings(BUDGET, SEEDS, candidates=GRID)
    ds = collect_active(out, BackendSpec("twin", seed=0), settings=settings)
    return out, ds


def test_the_budget_is_spent_on_chosen_targets_journaled_and_recorded(reference):
    import rerun as rr

    out, ds = reference
    assert len(ds) == BUDGET
    assert list(ds.set) == ["spread"] * SEEDS + ["active"] * (BUDGET - SEEDS)
    choices = _choices(out, ("choice", "stop"))
    assert [c["kind"] for c in choices] == ["choice"] * (BUDGET - SEEDS)
    assert [c["step"] for c in choices] == list(range(BUDGET - SEEDS))
    np.testing.assert_array_equal([c["px"] for c in choices], ds.target_px[SEEDS:])
    for c in choices:
        assert np.isfinite(c["value"]) and c["criterion"] == "d_optimal"
        assert c["p95_after_mm"]["worst"] <= c["p95_before_mm"]["worst"]
        assert len(c["map_p95_mm"]) == GRID[0] * GRID[1]
    # no target twice (the gap rule; the criterion alone replicates points, see selection)
    assert len(np.unique(ds.target_px, axis=0)) == BUDGET
    assert json.loads((out / "run.json").read_text())["task"]["budget"] == BUDGET
    # one compiled fit for every touch count (the data are padded to the budget)
    ref = next(iter(S._REFINEMENTS.values()))
    assert ref.pure._cache_size() == 1
    found = {}
    for chunk in rr.chunk.RrdReader(str(out / "recording.rrd")).stream().to_chunks():
        found.setdefault(chunk.entity_path, []).append(chunk)
    for entity in (
        "/px/collection/active/candidates",
        "/px/collection/active/chosen",
        "/errors/predicted_p95_mm/worst_before",
        "/errors/predicted_p95_mm/worst_after",
    ):
        assert entity in found, sorted(found)


def _killed_copy(src, dst, before):
    """A copy of the run folder ``src`` as a kill leaves it: its journal's records before the
    first for which ``before(record)`` holds, and a torn line."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("dataset.*", "recording.rrd"))
    lines = (dst / "journal.jsonl").read_bytes().splitlines(keepends=True)
    k = next(i for i, line in enumerate(lines) if before(json.loads(line)))
    (dst / "journal.jsonl").write_bytes(b"".join(lines[:k]) + lines[k][:9])
    return dst


def test_killed_and_resumed_makes_the_same_choices(reference, tmp_path):
    """Killed during the first chosen touch: the resumed run replays that choice from the
    journal (no refit), finishes the touch, and makes the next choice itself: the same as the
    uninterrupted run's."""
    ref_out, ref_ds = reference
    out = _killed_copy(
        ref_out,
        tmp_path / "killed",
        lambda r: r.get("kind") == "touch" and r["record"]["index"] == SEEDS,
    )
    assert len(_choices(out)) == 1
    ds = collect_active(out, resume=True, record=False)
    assert ds.equals(ref_ds)
    mine, theirs = _choices(out), _choices(ref_out)
    assert [c["px"] for c in mine] == [c["px"] for c in theirs]
    assert [c["value"] for c in mine] == pytest.approx([c["value"] for c in theirs], rel=1e-9)


def test_the_stop_rule_ends_the_run_once_the_map_is_under_it(reference, tmp_path):
    """The run killed before its second choice, resumed with ``stop_mm`` just above the worst
    95 % error that choice saw: the resumed step predicts the same and stops, one touch short
    of the budget."""
    ref_out, ref_ds = reference
    worst = _choices(ref_out)[1]["p95_before_mm"]["worst"]
    out = _killed_copy(ref_out, tmp_path / "stop", lambda r: r.get("step") == 1)
    run = json.loads((out / "run.json").read_text())
    run["task"]["stop_mm"] = worst * (1 + 1e-9)
    (out / "run.json").write_text(json.dumps(run))
    ds = collect_active(out, resume=True, record=False)
    assert len(ds) == SEEDS + 1
    np.testing.assert_array_equal(ds.target_px, ref_ds.target_px[: SEEDS + 1])
    last = _choices(out, ("choice", "stop"))[-1]
    assert last["kind"] == "stop" and last["step"] == 1
    assert last["p95_before_mm"]["worst"] == pytest.approx(worst, rel=1e-9)


def test_a_journaled_choice_is_checked_before_it_is_replayed(reference):
    """A resumed run replays a choice only if it is this step's, made among the same
    candidates, at the pixel of its candidate."""
    out, ds = reference
    choice = _choices(out)[0]
    px = S.candidate_pixels(ds.meta["resolution_px"], GRID, ds.meta["config"]["margin_px"])
    sha = S.fingerprint(px)
    assert choice["candidates_sha256"] == sha
    kind, entry = A._replayed(choice, 0, px, sha)
    assert kind == "choice" and entry["px"] == choice["px"] and "seq" not in entry
    moved = {**choice, "px": [choice["px"][0] + 1.0, choice["px"][1]]}
    for bad, step, grid in ((moved, 0, sha), (choice, 1, sha), (choice, 0, "0" * 16)):
        with pytest.raises(J.JournalError, match="journal choice #"):
            A._replayed(bad, step, px, grid)


def test_bad_settings_are_refused_with_the_valid_choices(tmp_path, capsys):
    with pytest.raises(InvalidValueError, match=r"budget \(3 touches\) is smaller than the seed"):
        collect_active(tmp_path / "a", settings=ActiveSettings(3, seed_touches=4))
    assert not (tmp_path / "a").exists()  # refused before anything was made
    with pytest.raises(InvalidValueError, match="valid choices.*d_optimal"):
        collect_active(tmp_path / "b", settings=ActiveSettings(10, criterion="biggest"))
    with pytest.raises(InvalidValueError, match="valid choices.*random"):
        collect_active(tmp_path / "b", settings=ActiveSettings(10, seed_targets="corners"))
    with pytest.raises(InvalidValueError, match="stop_mm"):
        collect_active(tmp_path / "b", settings=ActiveSettings(10, stop_mm=-1.0))
    with pytest.raises(InvalidValueError, match="candidates"):
        collect_active(tmp_path / "b", settings=ActiveSettings(10, candidates=(1, 5)))
    with pytest.raises(InvalidValueError, match="min_gap_mm"):
        collect_active(tmp_path / "b", settings=ActiveSettings(10, min_gap_mm=-2.0))
    with pytest.raises(InvalidValueError, match=r"spread must be in \[0, 1\]"):
        collect_active(tmp_path / "b", settings=ActiveSettings(10, spread=1.5))
    with pytest.raises(InvalidValueError, match=r"needs settings=ActiveSettings\(budget=N"):
        collect_active(tmp_path / "b")
    spread = tmp_path / "spread"
    spread.mkdir()
    (spread / "run.json").write_text(
        json.dumps(
            {"backend": {"backend": "twin"}, "procedure": {}, "task": {"kind": "collect_spread"}}
        )
    )
    with pytest.raises(InvalidValueError, match="not an active collection"):
        collect_active(spread, resume=True)
    with pytest.raises(InvalidValueError, match="valid choices.*grid"):
        run_experiment(tmp_path / "e", strategies=["active", "corners"])
    with pytest.raises(SystemExit):
        cli(["calibrate", "--out", str(tmp_path / "c"), "--strategy", "corners"])
    assert "invalid choice: 'corners'" in capsys.readouterr().err
    for args, msg in (
        (["--strategy", "active"], "needs --budget"),
        (["--budget", "5"], "apply to --strategy spread or active"),
        (["--strategy", "spread", "--budget", "5", "--stop-mm", "3"], "active only"),
    ):
        assert cli(["calibrate", "--out", str(tmp_path / "c"), *args]) == 2
        assert msg in capsys.readouterr().err


@pytest.mark.slow
def test_the_active_experiment_writes_one_recording_of_every_strategy_phase(tmp_path):
    """``python -m jaxcal.experiments.active --record`` in small: one strategy, one touch
    count. One recording holds its collection and its evaluation under the strategy's names,
    the evaluation's touches after the collection's, nothing empty."""
    from jaxcal.recording.read import read_recording

    out = tmp_path / "active"
    r = run_experiment(
        out, strategies=("random",), counts=(6,), n_random=4, n_edge=0, record=True,
        log=lambda *_: None, progress=False,
    )  # fmt: skip
    row = r["results"]["random"]["6"]
    assert row["touches"] == 6 and "export_refused" not in row, row
    assert not [p for p in out.rglob("*.rrd") if p.name != "recording.rrd" or p.parent != out]
    got = read_recording(out / "recording.rrd")
    assert got["id"].startswith("active-")
    found = got["entities"]
    for entity, columns in found.items():
        assert any(v for k, v in columns.items() if ":" in k), f"{entity} is empty"
    steps = {
        p: found[f"/errors/{p}"]["@touch"] for p in ("collection/random", "evaluation/random-6")
    }
    assert len(steps["collection/random"]) == 6
    assert len(steps["evaluation/random-6"]) == row["n_eval"] - row["misses"]
    assert max(steps["collection/random"]) < min(steps["evaluation/random-6"])
    assert "/px/evaluation/random-6/all/errors" in found

"""Re-locating a moved screen: a known rigid pixel move recovered from three touches (exact, and
with noise as least squares predicts), the algebra of composed relocations and their round trip
through files, the relocated predictor inside the caller's jit / vmap / grad, its input domain,
the choice rule, the command line's wrong inputs, and the benchmark's core on the real data."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.cli import main
from jaxcal.errors import InvalidValueError
from jaxcal.geometry.heights import HeightGrid
from jaxcal.models import M1
from jaxcal.models.inputs import InputDomain
from jaxcal.models.io import load_predictor, save_model
from jaxcal.models.relocate import Relocation, relocated
from jaxcal.models.relocate_fit import fit_relocation, spanning_touches
from jaxcal.runs.relocation import read_session, relocate_model

RES = (1920, 1080)
# flat, of the real grid session's shape (4 x 9), so that one compiled fit serves both M1s here
GRID = HeightGrid(np.linspace(0.28, 0.45, 4), np.linspace(-0.2, 0.2, 9), np.full((4, 9), 0.07))
# the screen after the move: its pixel px saw what the trained screen saw at TRUE.apply_px(px)
TRUE = Relocation(0.12, np.array([140.0, -85.0]), np.array([960.0, 540.0]), 0.0)


def _touches(n=40, seed=0):
    return np.random.default_rng(seed).uniform([400, 250], [1500, 850], (n, 2))


def _m1():
    """M1 of a NICO-like screen: px_x along -y, px_y along -x, 0.25 mm pixels."""
    px = _touches(60, 1)
    xy = np.c_[0.53 - px[:, 1] * 2.5e-4, 0.22 - px[:, 0] * 2.5e-4]
    return M1.fit(px, xy, GRID), px


@jax.jit
def curved(px):
    """A nonlinear predictor (any model kind is a function px -> C_S) [m]."""
    x, y = px[..., 0], px[..., 1]
    out = [0.53 - y * 2.5e-4 + 2e-8 * (x - 900) ** 2, 0.22 - x * 2.5e-4 + 1e-8 * x * y / 50]
    return jnp.stack([*out, 0.06 + 1e-5 * x], axis=-1)


@pytest.fixture(scope="module")
def m1_file(tmp_path_factory):
    model, px = _m1()
    path = tmp_path_factory.mktemp("relocate") / "m1.eqx"
    return save_model(path, model, domain=InputDomain.from_touches(px, RES))


def _same_map(a: Relocation, b: Relocation, atol=1e-7):
    q = jnp.asarray(_touches(7, 9))
    np.testing.assert_allclose(np.asarray(a.apply_px(q)), np.asarray(b.apply_px(q)), atol=atol)
    assert abs(a.dz_m - b.dz_m) < 1e-12


@pytest.mark.parametrize("predict", [curved, "m1"], ids=["curved", "m1-file"])
def test_three_touches_recover_a_known_rigid_move_exactly(predict, m1_file):
    predict = load_predictor(m1_file) if predict == "m1" else predict
    px = _touches(3, 2)
    targets = np.asarray(predict(TRUE.apply_px(px)))
    fit, report = fit_relocation(predict, px, targets)
    assert report["converged"] and max(report["residual_mm"]) < 1e-6
    assert abs(fit.angle_rad - TRUE.angle_rad) < 1e-9
    _same_map(fit, TRUE, atol=1e-6)
    assert min(report["before_mm"]) > 10  # the move was real: 140 px is 35 mm


def test_with_noise_the_error_is_what_least_squares_expects():
    """Targets with 1 mm noise: over 24 draws, the parameter errors weighted by J'J / sigma^2
    average the chi-square mean of 3 (3 parameters), and the residuals' mean square that of
    6 - 3 = 3 degrees of freedom."""
    px = _touches(3, 3)
    clean = np.asarray(curved(TRUE.apply_px(px)))
    centre = px.mean(0)
    true_shift = np.asarray(TRUE.apply_px(centre)) - centre  # the same move about the fit's centre

    def f(y):  # the fit's parameters: the angle and the shift about the touches' mean
        c, s = jnp.cos(y[0]), jnp.sin(y[0])
        d = px - centre
        moved = jnp.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], -1)
        return (curved(moved + centre + y[1:])[:, :2] * 1e3).ravel()

    y_true = np.r_[TRUE.angle_rad, true_shift]
    J = np.asarray(jax.jacfwd(lambda y: f(y))(jnp.asarray(y_true)))
    sigma, rng = 1.0, np.random.default_rng(7)
    chi_param, chi_resid = [], []
    for _ in range(24):
        noisy = clean.copy()
        noisy[:, :2] += rng.normal(0, sigma * 1e-3, (3, 2))
        fit, report = fit_relocation(curved, px, noisy)
        d = np.r_[fit.angle_rad, fit.shift_px] - y_true
        chi_param.append(d @ J.T @ J @ d / sigma**2)
        chi_resid.append(np.sum(np.square(report["residual_mm"])) / sigma**2)
    assert 1.6 < np.mean(chi_param) < 4.6, np.mean(chi_param)
    assert 1.6 < np.mean(chi_resid) < 4.6, np.mean(chi_resid)


def test_a_touch_of_weight_zero_does_not_count():
    px = _touches(4, 18)
    targets = np.array(curved(TRUE.apply_px(px)))
    targets[2, 0] += 0.02  # a 2-cm outlier
    fit, report = fit_relocation(curved, px, targets, weights=[1.0, 1.0, 0.0, 1.0])
    _same_map(fit, TRUE, atol=1e-6)
    assert abs(report["residual_mm"][2] - 20.0) < 1e-6
    with pytest.raises(InvalidValueError, match="weights"):
        fit_relocation(curved, px, targets, weights=[1.0, 0.0, 0.0, 1.0])


def test_height_fits_dz_from_targets_with_z(m1_file):
    predict = load_predictor(m1_file)
    px = _touches(4, 4)
    moved = Relocation(TRUE.angle_rad, TRUE.shift_px, TRUE.centre_px, 0.012)
    targets = np.asarray(moved.apply_out(predict(moved.apply_px(px))))
    fit, report = fit_relocation(predict, px, targets, height=True)
    _same_map(fit, moved, atol=1e-6)
    assert abs(report["dz_mm"] - 12.0) < 1e-6
    with pytest.raises(InvalidValueError, match="z"):
        fit_relocation(predict, px, np.c_[targets[:, :2], np.full(4, np.nan)], height=True)


def test_too_few_or_bad_touches_are_clear_errors():
    px = _touches(3, 5)
    t = np.asarray(curved(px))
    with pytest.raises(InvalidValueError, match="at least 3"):
        fit_relocation(curved, px[:2], t[:2])
    bad = px.copy()
    bad[1, 0] = np.nan
    with pytest.raises(InvalidValueError, match=r"touches \[1\]"):
        fit_relocation(curved, bad, t)


# an affine move: turned, stretched 12 % along one direction and shrunk 5 % across it
STRETCH = np.array([[1.09, 0.06], [0.06, 0.98]])
AFFINE = Relocation(0.12, np.array([140.0, -85.0]), np.array([960.0, 540.0]), 0.0, STRETCH)


@pytest.mark.parametrize("n", [3, 5])
def test_an_affine_move_is_recovered_exactly_without_a_prior(n):
    px = _touches(n, 21)
    targets = np.asarray(curved(AFFINE.apply_px(px)))
    fit, report = fit_relocation(curved, px, targets, transform="affine", stretch_sd=None)
    assert report["converged"] and max(report["residual_mm"]) < 1e-6
    _same_map(fit, AFFINE, atol=1e-5)
    np.testing.assert_allclose(fit.stretch, STRETCH, atol=1e-8)
    assert abs(report["scale"] - np.sqrt(np.linalg.det(STRETCH))) < 1e-9
    # a similarity takes a uniform scale exactly, and only that
    similar = Relocation(0.12, [140.0, -85.0], [960.0, 540.0], 0.0, 1.07 * np.eye(2))
    fit, report = fit_relocation(
        curved,
        px,
        np.asarray(curved(similar.apply_px(px))),
        transform="similarity",
        stretch_sd=None,
    )
    assert max(report["residual_mm"]) < 1e-6 and abs(fit.scale - 1.07) < 1e-8


def test_the_stretch_prior_is_the_map_estimate_of_an_independent_least_squares():
    """The fit with a prior against scipy's least squares of the same objective written here
    from its definition (misses in mm, each entry of S - I weighed by miss_sd / stretch_sd);
    a very tight prior gives the rigid fit, none gives the exact one."""
    from scipy.optimize import least_squares

    px = _touches(4, 22)
    targets = np.asarray(curved(AFFINE.apply_px(px)))
    centre = px.mean(0)

    def objective(y, sd, miss):
        c, s = np.cos(y[0]), np.sin(y[0])
        L = np.array([[c, -s], [s, c]]) @ (np.eye(2) + [[y[3], y[4]], [y[4], y[5]]])
        out = np.asarray(curved((px - centre) @ L.T + centre + y[1:3]))
        misses = ((out[:, :2] - targets[:, :2]) * 1e3).ravel()
        return np.r_[misses, np.array([y[3], y[4], y[4], y[5]]) * miss / sd]

    for sd, miss in ((0.05, 5.0), (0.3, 2.0)):
        want = least_squares(objective, np.zeros(6), args=(sd, miss), xtol=1e-14, ftol=1e-14).x
        fit, _ = fit_relocation(
            curved, px, targets, transform="affine", stretch_sd=sd, miss_sd_mm=miss
        )
        np.testing.assert_allclose(
            fit.stretch, np.eye(2) + [[want[3], want[4]], [want[4], want[5]]], atol=1e-6
        )
        assert abs(fit.angle_rad - want[0]) < 1e-7
    tight, _ = fit_relocation(curved, px, targets, transform="affine", stretch_sd=1e-9)
    rigid, _ = fit_relocation(curved, px, targets)
    _same_map(tight, rigid, atol=1e-4)


def test_an_affine_fit_that_would_mirror_the_screen_is_a_clear_error():
    px = _touches(3, 23)
    mirrored = np.asarray(curved(px * np.array([-1.0, 1.0]) + [1900.0, 0.0]))
    with pytest.raises(InvalidValueError, match="folds or mirrors the screen.*rigid"):
        fit_relocation(curved, px, mirrored, transform="affine", stretch_sd=None)
    with pytest.raises(
        InvalidValueError, match="transform 'projective'.*'rigid', 'similarity', 'affine'"
    ):
        fit_relocation(curved, px, mirrored, transform="projective")
    with pytest.raises(InvalidValueError, match="stretch_sd must be a positive"):
        fit_relocation(curved, px, mirrored, transform="affine", stretch_sd=-1.0)


def test_affine_relocations_compose_invert_and_split_into_turn_and_stretch():
    a = Relocation(0.3, [10.0, -4.0], [100.0, 50.0], 0.002, [[1.2, 0.1], [0.1, 0.9]])
    b = Relocation(-0.7, [-30.0, 8.0], [900.0, 600.0], -0.005, 1.1 * np.eye(2))
    q = jnp.asarray(_touches(5, 24))
    np.testing.assert_allclose(
        np.asarray(a.then(b).apply_px(q)), np.asarray(b.apply_px(a.apply_px(q))), atol=1e-9
    )
    np.testing.assert_allclose(np.asarray(a.inverse_px(a.apply_px(q))), np.asarray(q), atol=1e-9)
    split = Relocation.from_linear(a.linear, a.shift_px, a.centre_px)
    assert abs(split.angle_rad - 0.3) < 1e-12 and np.allclose(split.stretch, a.stretch)
    _same_map(Relocation.from_dict(a.to_dict()), a, atol=0)
    old_file = {k: v for k, v in a.to_dict().items() if k != "stretch"}  # written before it
    assert np.array_equal(Relocation.from_dict(old_file).stretch, np.eye(2))
    with pytest.raises(InvalidValueError, match="positive definite"):
        Relocation(0.0, [0, 0], [0, 0], 0.0, [[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(InvalidValueError, match="positive determinant"):
        Relocation.from_linear([[-1.0, 0.0], [0.0, 1.0]], [0, 0], [0, 0])


def test_composition_is_the_maps_applied_in_turn_and_inverse_undoes():
    a = Relocation(0.3, [10.0, -4.0], [100.0, 50.0], 0.002)
    b = Relocation(-0.7, [-30.0, 8.0], [900.0, 600.0], -0.005)
    q = jnp.asarray(_touches(5, 6))
    np.testing.assert_allclose(
        np.asarray(a.then(b).apply_px(q)), np.asarray(b.apply_px(a.apply_px(q))), atol=1e-9
    )
    assert abs(a.then(b).dz_m + 0.003) < 1e-15
    np.testing.assert_allclose(np.asarray(a.inverse_px(a.apply_px(q))), np.asarray(q), atol=1e-9)
    _same_map(Relocation.from_dict(a.to_dict()), a, atol=0)
    _same_map(Relocation.identity(), Relocation(0.0, [0, 0], [500.0, 500.0]), atol=1e-9)


def test_relocating_twice_through_files_equals_the_composed_move(m1_file, tmp_path):
    base = load_predictor(m1_file)
    second = Relocation(-0.05, np.array([-60.0, 30.0]), np.array([700.0, 400.0]))
    px = _touches(30, 8)
    once = relocate_model(m1_file, px, np.asarray(base(TRUE.apply_px(px))), tmp_path / "a.eqx")
    first = load_predictor(tmp_path / "a.eqx")
    _same_map(first.relocation, TRUE, atol=1e-6)
    assert once["rows"] == spanning_touches(px).tolist()
    targets = np.asarray(base(TRUE.apply_px(second.apply_px(px))))
    twice = relocate_model(tmp_path / "a.eqx", px, targets, tmp_path / "b.eqx", touches=[1, 5, 9])
    both = load_predictor(tmp_path / "b.eqx")
    _same_map(both.relocation, second.then(TRUE), atol=1e-5)
    q = _touches(6, 10)
    np.testing.assert_allclose(
        np.asarray(both(q)), np.asarray(base(TRUE.apply_px(second.apply_px(q)))), atol=1e-9
    )
    assert twice["rows"] == [1, 5, 9] and len(both.header["relocation_fits"]) == 2
    with pytest.raises(InvalidValueError, match="overwrite"):
        relocate_model(tmp_path / "b.eqx", px, targets, tmp_path / "b.eqx")


def test_a_relocated_predictor_composes_with_the_users_jit_vmap_and_grad(m1_file, tmp_path):
    base = load_predictor(m1_file)
    px = _touches(3, 11)
    relocate_model(m1_file, px, np.asarray(base(TRUE.apply_px(px))), tmp_path / "r.eqx")
    predict = load_predictor(tmp_path / "r.eqx")
    q = jnp.asarray(_touches(8, 12))
    want = np.asarray(base(TRUE.apply_px(q)))
    np.testing.assert_allclose(np.asarray(jax.jit(predict)(q)), want, atol=1e-9)
    np.testing.assert_allclose(np.asarray(jax.vmap(predict)(q)), want, atol=1e-9)
    same = relocated(base, predict.relocation)
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(same))(q)), want, atol=1e-9)
    g = jax.grad(lambda p: predict(p)[0])(q[0])  # d x / d px [m/px]
    h = 1e-3
    fd = [(predict(q[0] + h * e)[0] - predict(q[0] - h * e)[0]) / (2 * h) for e in jnp.eye(2)]
    np.testing.assert_allclose(np.asarray(g), np.asarray(fd), rtol=1e-6)
    # M1 turned by the move: the gradient of x is M1's turned by the angle
    a = -TRUE.angle_rad
    turn = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    np.testing.assert_allclose(
        np.asarray(g), turn @ np.asarray(base.model.affine[1:, 0]), rtol=1e-8
    )


def test_the_checked_domain_is_the_screen_on_raw_pixels_and_the_area_on_moved_ones(
    m1_file, tmp_path
):
    base = load_predictor(m1_file)
    move = Relocation(0.05, np.array([500.0, 0.0]), np.array([960.0, 540.0]))
    px = _touches(3, 13)
    relocate_model(m1_file, px, np.asarray(base(move.apply_px(px))), tmp_path / "d.eqx")
    predict = load_predictor(tmp_path / "d.eqx", checked=True)
    q = np.random.default_rng(14).uniform([-50, -50], [1970, 1130], (4000, 2))
    moved = np.asarray(move.apply_px(q))
    want = np.asarray(base.domain.contains(moved)) & np.asarray(base.domain.on_screen(q))
    got = np.asarray(predict.domain.contains(q))
    assert np.array_equal(got, want) and 0.1 < got.mean() < 0.9
    # a pixel inside the original area whose moved image is not: refused
    out = q[np.asarray(base.domain.contains(q)) & ~np.asarray(base.domain.contains(moved))][0]
    with pytest.raises(InvalidValueError, match="outside the calibrated area"):
        predict(out[None])
    inside = q[got][:3]
    np.testing.assert_allclose(predict(inside), base(np.asarray(move.apply_px(inside))), atol=1e-9)
    # off the screen, though T(px) lies inside the area (the screen stands elsewhere now)
    edge = np.array([[-2.0, 600.0]])
    assert bool(base.domain.contains(np.asarray(move.apply_px(edge)))[0])
    with pytest.raises(InvalidValueError, match="off the 1920 x 1080 screen"):
        predict(edge)


def test_the_choice_rule_is_the_largest_triangle_and_spreads_more():
    px = _touches(25, 15)
    px[3] = np.nan

    def area(t):
        (ux, uy), (vx, vy) = px[t[1]] - px[t[0]], px[t[2]] - px[t[0]]
        return abs(ux * vy - uy * vx)

    best = max(itertools.combinations([i for i in range(25) if i != 3], 3), key=area)
    assert spanning_touches(px).tolist() == sorted(best)
    five = spanning_touches(px, 5)
    assert len(set(five.tolist())) == 5 and set(best) <= set(five.tolist()) and 3 not in five
    with pytest.raises(InvalidValueError, match="one line"):
        spanning_touches(np.c_[np.arange(5.0), np.arange(5.0)])
    with pytest.raises(InvalidValueError, match="k must be >= 3"):
        spanning_touches(px, 2)


def _nico_1s_session(folder, px, xy):
    folder.mkdir(parents=True)
    np.savetxt(folder / "random_position_target.txt", xy, delimiter=",")
    np.savetxt(folder / "random_position_result.txt", px, delimiter=",")
    return folder


def test_cli_relocates_a_session_folder(m1_file, tmp_path, capsys):
    base = load_predictor(m1_file)
    px = np.round(_touches(12, 16))
    session = _nico_1s_session(tmp_path / "ne", px, np.asarray(base(TRUE.apply_px(px)))[:, :2])
    out = tmp_path / "moved.eqx"
    args = ["relocate", "--model", str(m1_file), "--data", str(session), "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    rows = spanning_touches(px).tolist()
    assert f"touches rows {rows}" in text and "angle +6.88 deg" in text and "wrote" in text
    assert read_session(session).name == "random_ne"
    _same_map(load_predictor(out).relocation, TRUE, atol=1e-5)
    # an affine move from six spread touches: the default prior barely pulls (0.1 mm misses)
    xy = np.asarray(base(AFFINE.apply_px(px)))[:, :2]
    session = _nico_1s_session(tmp_path / "se", px, xy)
    args = ["relocate", "--model", str(m1_file), "--data", str(session), "--out", str(out)]
    assert main([*args, "--transform", "affine", "--count", "6"]) == 0
    text = capsys.readouterr().out
    assert f"touches rows {spanning_touches(px, 6).tolist()}" in text and "affine:" in text
    assert "stretch 1.116 and 0.954" in text, text  # eigenvalues 1.1164, 0.9536


def test_cli_wrong_inputs_exit_2_with_a_message(m1_file, tmp_path, capsys):
    base = load_predictor(m1_file)
    px = _touches(6, 17)
    session = _nico_1s_session(tmp_path / "s", px, np.asarray(base(px))[:, :2])
    two = _nico_1s_session(tmp_path / "two" / "a", px, np.asarray(base(px))[:, :2])
    _nico_1s_session(tmp_path / "two" / "b", px, np.asarray(base(px))[:, :2])
    not_model = tmp_path / "notes.eqx"
    not_model.write_text("hello\n")
    out = str(tmp_path / "o.eqx")
    m, s = str(m1_file), str(session)
    cases = [
        (["--model", str(tmp_path / "none.eqx"), "--data", s], "no such model file"),
        (["--model", str(not_model), "--data", s], "not a jaxcal model"),
        (["--model", m, "--data", str(tmp_path / "nothing")], "no such file or folder"),
        (["--model", m, "--data", str(two.parent)], "holds 2 sessions"),
        (["--model", m, "--data", s, "--touches", "0,1"], "at least 3"),
        (["--model", m, "--data", s, "--touches", "0,1,6"], "valid rows are 0..5"),
        (["--model", m, "--data", s, "--touches", "0,1,1"], "repeat"),
        (["--model", m, "--data", s, "--touches", "0,x,2"], "row numbers like 0,8,30"),
        (["--model", m, "--data", s, "--height"], "z"),
        (
            ["--model", m, "--data", s, "--transform", "shear"],
            "valid choices: ['rigid', 'similarity', 'affine']",
        ),
        (["--model", m, "--data", s, "--count", "9"], "6 touched rows, 9 needed"),
        (["--model", m, "--data", str(not_model)], "dataset (.parquet) or a folder"),
    ]
    for args, message in cases:
        assert main(["relocate", *args, "--out", out]) == 2, args
        err = capsys.readouterr().err
        assert "jaxcal relocate: error:" in err and message in err, (args, err)
        assert "Traceback" not in err


def test_benchmark_core_on_the_real_sessions(nico_dataset_path, tmp_path):
    """The nine 1-s / 3-s sessions, M1 trained on the 2-s rows: relocation from three touches
    cuts the error of every session, tracks the output-space rigid fit, and stays above the
    session's own affine map (the in-sample floor)."""
    from jaxcal.bench.relocate import nico_sessions, run_kind

    sessions = nico_sessions(nico_dataset_path / "model1")
    assert [s.name for s in sessions][:2] == ["1second/grid", "1second/random_ne"]
    r = run_kind("m1", sessions, tmp_path, investigate=False)
    per = r["sessions"]
    assert len(per) == 9 and all(s["converged"] and len(s["rows"]) == 3 for s in per)
    assert all(s["relocated_mm"] < 0.8 * s["no_relocation_mm"] for s in per)
    assert abs(r["relocated_mean_mm"] - r["rigid3_mean_mm"]) < 1.0
    assert r["session_affine_mean_mm"] < r["relocated_mean_mm"] < r["no_relocation_mean_mm"] / 2


def test_a_run_folder_is_read_as_its_dataset(tmp_path):
    from jaxcal.data.dataset import CalibrationDataset
    from jaxcal.runs.folder import RunFolder

    rows = [
        {
            "index": i,
            "set": "random",
            "status": "touch",
            "target_px": [100.0 * i, 50.0],
            "c_s": [0.3, 0.01 * i, 0.06],
            "j_s": [0.0] * 6,
            "j_r": [0.0] * 6,
            "c_r": [100.0 * i + 3, 52.0],
            "duration_s": 2.0,
            "ik_residual_m": 0.0,
            "t_touch_s": float(i),
            "wall_start": 0.0,
            "wall_end": 1.0,
        }
        for i in range(4)
    ]
    folder = RunFolder(tmp_path / "run")
    folder.path.mkdir()
    CalibrationDataset.from_records({"robot": "test"}, rows).save(folder.dataset)
    by_folder, by_file = read_session(folder.path), read_session(folder.dataset)
    np.testing.assert_array_equal(by_folder.px, by_file.px)
    np.testing.assert_array_equal(by_folder.target_m, [r["c_s"] for r in rows])


def test_the_relocation_curve_knows_the_answer_on_sessions_of_a_known_affine_move():
    """Sessions whose screen moved by a known affine map (a curved predictor, small target
    noise): the affine relocation's error falls to the noise as touches are added and stays
    below the rigid one's; every row is scored, the goal's touch count is the first that meets
    it, and leave-one-out ends the curve."""
    from jaxcal.bench.relocate import GOAL_MM, relocation_curve
    from jaxcal.runs.relocation import Session

    rng = np.random.default_rng(25)
    sessions = []
    for i in range(2):
        px = _touches(14, 26 + i)
        xy = np.asarray(curved(AFFINE.apply_px(px)))[:, :2] + rng.normal(0, 2e-4, (14, 2))
        sessions.append(Session(f"s{i}", "", px, np.c_[xy, np.full(14, np.nan)]))
    c = relocation_curve(curved, sessions, ks=(3, 8))
    rigid, affine = c["curve"]["rigid"], c["curve"]["affine"]
    assert affine["8"]["mean_mm"] < 0.6 < 3.0 < rigid["8"]["mean_mm"]  # noise 0.25 mm per row
    assert affine["8"]["mean_mm"] < affine["3"]["mean_mm"]
    assert c["loo"]["affine"]["mean_mm"] < 0.6 and len(c["loo"]["rigid"]["sessions_mm"]) == 2
    for t, k in c["touches_for_goal"].items():
        means = [c["curve"][t][str(j)]["mean_mm"] for j in (3, 8)]
        first = next((j for j, m in zip((3, 8), means) if m <= GOAL_MM), None)
        assert k == first, (t, k, means)
    assert 0.05 < c["stretch_all_rows_rms"] < 0.1  # STRETCH - I: 0.09, 0.06, 0.06, -0.02

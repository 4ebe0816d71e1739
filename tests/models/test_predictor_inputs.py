"""Predictor inputs: a wrong shape is a ShapeError at trace time for every model kind; the jitted
predictor's documented answers for bad values; the checked predictor raises on them; the input
domain's mask against an independent point-in-hull test."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import Delaunay
from support.model_files import RES, fitted_models, save_models, touches

import jaxcal
from jaxcal.geometry.heights import HeightGrid
from jaxcal.models.inputs import InputDomain
from jaxcal.models.io import ModelFileError, read_header, save_model

GRID = HeightGrid(np.array([0.28, 0.45]), np.array([-0.2, 0.2]), np.full((2, 2), 0.07))


def _data(n=60, seed=0):
    return touches(n, seed)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("predictors")
    px, y = _data()
    models = fitted_models(px, y, GRID)
    paths = save_models(tmp, models, px)
    paths["bare"] = save_model(tmp / "bare.eqx", models["m3"])  # no domain recorded
    return paths, px


@pytest.mark.parametrize("kind", ["m1", "m2", "m3"])
def test_wrong_last_dimension_is_a_shape_error_eager_and_in_the_users_jit(files, kind):
    paths, _ = files
    predict = jaxcal.load_predictor(paths[kind])
    for bad in (np.zeros(3), np.zeros((2, 3)), np.zeros(()), np.zeros((4, 1))):
        msg = re.escape(f"(..., 2) touch pixels expected, got {tuple(bad.shape)}")
        with pytest.raises(jaxcal.ShapeError, match=msg):
            predict(bad)
        with pytest.raises(jaxcal.ShapeError, match=msg):
            jax.jit(lambda p, f=predict: f(p) * 2)(jnp.asarray(bad))
        with pytest.raises(jaxcal.ShapeError, match=msg):
            predict.model(bad)  # the model itself, without the loader's wrapper
    assert predict(np.zeros((2, 5, 2))).shape == (2, 5, 3)


@pytest.mark.parametrize("kind", ["m1", "m2", "m3"])
def test_jitted_predictor_answers_for_bad_values_are_as_documented(files, kind):
    paths, _ = files
    predict = jaxcal.load_predictor(paths[kind])
    out = np.asarray(predict(np.array([[np.nan, 500.0], [np.inf, 500.0], [5000.0, -300.0]])))
    assert np.all(np.isnan(out[0, :2])) and not np.all(np.isfinite(out[1, :2]))
    # far off the screen: a finite, extrapolated target, further out than any in the area
    _, px = files
    centre = np.asarray(predict(np.array([950.0, 550.0])))[:2]
    spread = np.linalg.norm(np.asarray(predict(px))[:, :2] - centre, axis=1).max()
    assert np.all(np.isfinite(out[2])) and np.linalg.norm(out[2, :2] - centre) > spread
    if kind == "m1":  # the affine map: 2.5e-4 m a pixel, so more than a metre here
        assert np.linalg.norm(out[2, :2] - centre) > 1.0
    mask = predict.domain.contains(jnp.array([[np.nan, 500.0], [5000.0, -300.0], [950.0, 550]]))
    np.testing.assert_array_equal(np.asarray(mask), [False, False, True])
    # the mask is jittable and vmappable
    np.testing.assert_array_equal(
        np.asarray(jax.jit(jax.vmap(predict.domain.contains))(jnp.array([[950.0, 550]]))), [True]
    )


@pytest.mark.parametrize("kind", ["m1", "m2", "m3"])
def test_checked_predictor_raises_on_bad_values_and_passes_good_ones(files, kind):
    paths, px = files
    checked = jaxcal.load_predictor(paths[kind], checked=True)
    plain = jaxcal.load_predictor(paths[kind])
    good = px[:5]
    np.testing.assert_array_equal(np.asarray(checked(good)), np.asarray(plain(good)))
    cases = [
        (
            np.array([[950.0, 550.0], [np.nan, 500.0]]),
            r"1 of 2 touch pixels are NaN or inf: "
            r"\(nan, 500\) at index \(1,\)",
        ),
        (np.array([np.inf, 500.0]), "NaN or inf"),
        (
            np.array([5000.0, -300.0]),
            r"off the 1920 x 1080 screen: \(5000, -300\); valid: "
            r"0 <= x < 1920, 0 <= y < 1080",
        ),
        (np.array([1920.0, 500.0]), "off the 1920 x 1080 screen"),
        (np.array([20.0, 20.0]), r"outside the calibrated area: \(20, 20\).*extrapolates"),
    ]
    for bad, msg in cases:
        with pytest.raises(jaxcal.InvalidValueError, match=msg):
            checked(bad)
    with pytest.raises(jaxcal.ShapeError, match="touch pixels expected"):
        checked(np.zeros(3))
    with pytest.raises(jaxcal.InvalidValueError, match="cannot run inside jax.jit"):
        jax.jit(checked)(jnp.asarray(good))
    # a margin admits pixels just outside the hull, and no further
    edge = px[np.argmin(px[:, 0])] - [3.0, 0.0]
    with pytest.raises(jaxcal.InvalidValueError, match="calibrated area"):
        checked(edge)
    assert np.all(np.isfinite(jaxcal.load_predictor(paths[kind], checked=True, margin_px=5)(edge)))


def test_checked_mode_needs_a_recorded_domain(files):
    paths, _ = files
    assert read_header(paths["bare"])["input_domain"] is None
    assert jaxcal.load_predictor(paths["bare"]).domain is None
    with pytest.raises(ModelFileError, match="records no input domain"):
        jaxcal.load_predictor(paths["bare"], checked=True)
    with pytest.raises(jaxcal.InvalidValueError, match="margin_px"):
        jaxcal.load_predictor(paths["m3"], margin_px=-1)


def test_domain_mask_equals_an_independent_point_in_hull_test():
    rng = np.random.default_rng(3)
    touches = rng.normal([960, 540], [300, 150], (200, 2))
    domain = InputDomain.from_touches(touches, RES)
    query = rng.uniform([-100, -100], [2020, 1180], (5000, 2))
    ours = np.asarray(domain.contains(query))
    inside_hull = Delaunay(touches).find_simplex(query) >= 0
    on_screen = (
        (query[:, 0] >= 0) & (query[:, 0] < 1920) & (query[:, 1] >= 0) & (query[:, 1] < 1080)
    )
    # the two may disagree only within a hair of the hull's edges
    dist = np.min(np.abs(np.asarray(domain._edge_distance(jnp.asarray(query)))), axis=1)
    disagree = ours != (inside_hull & on_screen)
    assert disagree.sum() == 0 or np.all(dist[disagree] < 1e-6)
    assert 0.2 < ours.mean() < 0.8  # the query spans inside and outside
    # round trip through the header's dict
    back = InputDomain.from_dict(domain.to_dict())
    np.testing.assert_array_equal(np.asarray(back.contains(query)), ours)
    with pytest.raises(jaxcal.InvalidValueError, match="span no area"):
        InputDomain.from_touches(np.c_[np.arange(5.0), np.arange(5.0)], RES)


def test_the_distance_outside_the_area_equals_an_independent_one():
    """Against an independent computation: the distance to the hull as a polygon (scipy's
    Delaunay for inside, every edge's segment distance by hand in numpy) on random points."""
    from jaxcal.models.inputs import outside_distance

    rng = np.random.default_rng(4)
    area = InputDomain.from_touches(rng.normal([960, 540], [300, 150], (80, 2)), RES).area_px
    query = rng.uniform([-300, -300], [2200, 1400], (3000, 2))
    a, b = area, np.roll(area, -1, axis=0)
    d = query[:, None] - a[None]
    e = b - a
    t = np.clip(np.einsum("qki,ki->qk", d, e) / np.einsum("ki,ki->k", e, e), 0, 1)
    seg = np.linalg.norm(d - t[..., None] * e[None], axis=-1).min(axis=1)
    inside = Delaunay(area).find_simplex(query) >= 0
    want = np.where(inside, 0.0, seg)
    got = np.asarray(jax.jit(outside_distance)(jnp.asarray(area), jnp.asarray(query)))
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert 0.1 < inside.mean() < 0.8 and want.max() > 300
    # a known answer: 10 px straight out of an axis-aligned square's edge, 0 at its centre
    square = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]])
    pts = jnp.array([[50.0, 50.0], [110.0, 50.0], [103.0, 104.0]])
    np.testing.assert_allclose(np.asarray(outside_distance(square, pts)), [0.0, 10.0, 5.0])

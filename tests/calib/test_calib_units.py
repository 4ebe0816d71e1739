"""The procedure's numerical parts: screen location, the height grid, M1, workspace and targets,
the dataset files. Known answers and round trips; no twin here (test_calibrate.py runs it)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.calib import targets as T
from jaxcal.data.dataset import CalibrationDataset, from_nico
from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.geometry import workspace as W
from jaxcal.geometry.heights import HeightGrid, bilinear
from jaxcal.geometry.screen import ScreenFrame, locate_screen
from jaxcal.models import M1
from jaxcal.robot.nominal_scene import nominal_screen_frame


def _tilted_frame():
    rot = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    c, s = np.cos(0.1), np.sin(0.1)
    tilt = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    R = tilt @ rot
    return ScreenFrame(
        np.array([0.53, 0.21, 0.07]), R[:, 0] * 2.5e-4, R[:, 1] * 2.6e-4, (1920, 1080)
    )


def test_locate_recovers_the_map_from_three_points_and_fits_more_in_least_squares():
    true = _tilted_frame()
    px = np.array([[100.0, 100.0], [1800.0, 150.0], [900.0, 1000.0]])
    got = locate_screen(px, true.to_sim(px), true.resolution_px)
    np.testing.assert_allclose(got.matrix, true.matrix, atol=1e-12)
    assert np.all(got.residual_mm < 1e-9)
    rng = np.random.default_rng(0)
    px = rng.uniform([0, 0], [1920, 1080], (40, 2))
    noisy = true.to_sim(px) + rng.normal(0, 1e-3, (40, 3))
    fit = locate_screen(px, noisy, true.resolution_px)
    assert fit.residual_mm.shape == (40,)
    assert 0.5 < np.sqrt(np.mean(fit.residual_mm**2)) < 2.5  # 1 mm per axis -> ~1.6 mm 3-D
    np.testing.assert_allclose(fit.pitch_mm, true.pitch_mm, rtol=0.01)


def test_screen_frame_round_trips_and_normal_points_up():
    f = _tilted_frame()
    px = np.array([[0.0, 0.0], [123.4, 987.6], [1919.0, 1079.0]])
    np.testing.assert_allclose(f.to_px(f.to_sim(px)), px, atol=1e-8)
    assert f.normal[2] > 0.99 and abs(f.skew_deg) < 1e-9
    p = f.to_sim(px) + 0.01 * f.normal
    np.testing.assert_allclose(f.height_above(p), 0.01, atol=1e-12)
    g = ScreenFrame.from_dict(f.to_dict())
    np.testing.assert_array_equal(g.matrix, f.matrix)


def test_locate_refuses_collinear_or_too_few_points():
    f = _tilted_frame()
    line = np.array([[0.0, 0.0], [500.0, 500.0], [1000.0, 1000.0]])
    with pytest.raises(InvalidValueError, match="one line"):
        locate_screen(line, f.to_sim(line), f.resolution_px)
    with pytest.raises(InvalidValueError, match="at least 3"):
        locate_screen(line[:2], f.to_sim(line[:2]), f.resolution_px)
    with pytest.raises(ShapeError):
        locate_screen(line, f.to_sim(line)[:, :2], f.resolution_px)


def test_nominal_screen_is_the_scene_screen():
    f = nominal_screen_frame()
    np.testing.assert_allclose(f.to_sim([960, 540]), [0.40, -0.02, 0.065], atol=1e-9)
    np.testing.assert_allclose(f.pitch_mm, [0.248, 0.248], atol=1e-3)


def test_bilinear_is_exact_on_bilinear_functions_and_clamps_at_edges():
    xs, ys = np.array([0.2, 0.3, 0.45]), np.array([-0.2, -0.1, 0.05, 0.2])
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    f = lambda x, y: 0.06 + 0.1 * x - 0.05 * y + 0.3 * x * y  # noqa: E731
    grid = HeightGrid(xs, ys, f(X, Y))
    rng = np.random.default_rng(1)
    q = np.c_[rng.uniform(0.2, 0.45, 100), rng.uniform(-0.2, 0.2, 100)]
    np.testing.assert_allclose(np.asarray(grid(q)), f(q[:, 0], q[:, 1]), atol=1e-14)
    # outside: the value at the nearest edge point
    np.testing.assert_allclose(float(grid(np.array([0.1, 0.3]))), f(0.2, 0.2), atol=1e-14)
    np.testing.assert_allclose(float(grid(np.array([0.5, 0.0]))), f(0.45, 0.0), atol=1e-14)


def test_bilinear_gradient_matches_finite_differences():
    xs, ys = np.array([0.0, 1.0, 2.5]), np.array([0.0, 0.7, 2.0])
    z = np.random.default_rng(2).normal(size=(3, 3))
    fn = lambda p: bilinear(jnp.asarray(xs), jnp.asarray(ys), jnp.asarray(z), p)  # noqa: E731
    p = jnp.array([1.3, 0.4])
    g = jax.grad(fn)(p)
    h = 1e-6
    fd = [(fn(p + h * e) - fn(p - h * e)) / (2 * h) for e in jnp.eye(2)]
    np.testing.assert_allclose(g, fd, atol=1e-8)


def test_height_grid_from_the_nico_grid_session_and_filling(nico_dataset_path):
    ds = from_nico()
    grid_rows = ds.select(ds.set == "grid")
    g = HeightGrid.from_points(grid_rows.c_s)
    assert g.shape == (4, 9)
    np.testing.assert_allclose(np.asarray(g(grid_rows.c_s[:, :2])), grid_rows.c_s[:, 2], atol=1e-12)
    z = g.z.copy()
    z[0, 0] = np.nan
    with pytest.raises(InvalidValueError, match="without a measured height"):
        HeightGrid(g.xs, g.ys, z)
    filled = HeightGrid.filled(g.xs, g.ys, z)
    assert filled.z[0, 0] == pytest.approx((g.z[0, 1] + g.z[1, 0]) / 2)


def test_m1_is_the_plane_map_plus_the_grid_and_composes_with_jax():
    frame = _tilted_frame()
    xs, ys = np.array([0.25, 0.35, 0.45]), np.array([-0.2, 0.0, 0.2])
    grid = HeightGrid(
        xs, ys, np.array([[0.06, 0.062, 0.064], [0.061, 0.063, 0.066], [0.07, 0.071, 0.072]])
    )
    m = M1.from_calibration(frame, grid)
    px = np.array([[400.0, 300.0], [1500.0, 900.0]])
    out = np.asarray(m(px))
    np.testing.assert_allclose(out[:, :2], frame.to_sim(px)[:, :2], atol=1e-12)
    np.testing.assert_allclose(out[:, 2], np.asarray(grid(out[:, :2])), atol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.vmap(m)(jnp.asarray(px))), out, atol=1e-12)
    jac = jax.jacfwd(lambda p: m(p)[:2])(jnp.asarray(px[0]))
    np.testing.assert_allclose(jac, np.stack([frame.u[:2], frame.v[:2]], 1), atol=1e-12)
    # fitted from touches of targets: recovers the affine map
    more = np.r_[px, [[10.0, 20.0]]]
    fit = M1.fit(more, frame.to_sim(more)[:, :2], grid)
    np.testing.assert_allclose(np.asarray(fit.affine), np.asarray(m.affine), atol=1e-9)


def _square_workspace():
    xs, ys = np.arange(20.0, 1920, 40), np.arange(20.0, 1080, 40)
    X, Y = np.meshgrid(xs, ys)
    mask = (X > 300) & (X < 1500) & (Y > 200) & (Y < 900)
    return W.workspace_from_mask(xs, ys, mask)


def test_workspace_polygon_and_refusal_names_the_target():
    ws = _square_workspace()
    inside = np.array([[900.0, 500.0], [330.0, 230.0]])
    assert ws.contains(inside).all()
    assert not ws.contains(np.array([[100.0, 100.0]])).any()
    assert ws.contains(np.array([[900.0, 500.0]]), margin_px=200).all()
    assert not ws.contains(np.array([[330.0, 230.0]]), margin_px=60).any()
    ws.check(inside)
    with pytest.raises(W.OutsideWorkspaceError, match=r"\[1900.0, 50.0\]"):
        ws.check(np.array([[900.0, 500.0], [1900.0, 50.0]]))


def test_targets_fall_in_their_quadrants_and_inside_the_testing_area():
    frame = nominal_screen_frame()
    ws = _square_workspace()
    area = T.testing_area(ws, frame, margin_px=40)
    rng = np.random.default_rng(0)
    sets = T.random_targets(area, 25, rng)
    for name, px in sets:
        assert len(px) == 25 and area.inside(px).all()
        assert (area.quadrant(px) == name.split("_")[1]).all()
    # Q1/Q2 nearer the robot (smaller x), Q1/Q4 on the left (+y)
    xy = {n: frame.to_sim(p)[:, :2].mean(0) for n, p in sets}
    assert xy["random_Q1"][0] < xy["random_Q4"][0] and xy["random_Q2"][0] < xy["random_Q3"][0]
    assert xy["random_Q1"][1] > xy["random_Q2"][1] and xy["random_Q4"][1] > xy["random_Q3"][1]
    xs, ys, inside = T.height_grid_nodes(area, 4, 9)
    nodes = frame.to_px(T.plane_points(frame, HeightGrid(xs, ys, np.zeros((4, 9))).nodes()))
    np.testing.assert_array_equal(area.inside(nodes), inside.ravel())
    assert inside.all()  # a rectangular workspace: the grid over its box lies inside it
    lines = T.line_targets(area, xs, ys)
    assert sum(len(p) for _, p in lines) == 94 and all(area.inside(p).all() for _, p in lines)
    edge = T.edge_targets(area, 30, rng)
    assert area.inside(edge).all()
    assert not T._inner(area, 40).inside(edge).any()
    # the testing rectangle lies in the workspace; its middle splits the quadrants
    corners = T.plane_points(frame, np.array(np.meshgrid(*area.rect_xy.T)).reshape(2, -1).T)
    assert area._reachable(frame.to_px(corners)).all()


def test_dataset_round_trips_through_parquet(tmp_path, nico_dataset_path):
    ds = from_nico()
    assert len(ds) == 245 and ds.meta["duration_s"] == 2.0
    assert np.isfinite(ds.j_r).all() and np.abs(ds.j_s).max() < 4  # radians
    path = ds.save(tmp_path / "nico.parquet")
    back = CalibrationDataset.load(path)
    assert back.equals(ds, ignore=())
    assert (tmp_path / "nico.json").exists()
    one = from_nico(duration_s=1.0)
    assert len(one) > 100 and np.isnan(one.j_s).all() and np.isfinite(one.c_r).all()
    with pytest.raises(InvalidValueError, match="1, 2 or 3"):
        from_nico(duration_s=1.5)


def test_dataset_refuses_bad_columns_and_statuses():
    ds = CalibrationDataset.from_records({}, [])
    cols = dict(ds.columns)
    cols["status"] = np.array([], dtype=str)
    with pytest.raises(InvalidValueError, match="unknown"):
        CalibrationDataset({}, {**cols, "extra": np.zeros(0)})
    rec = {k: None for k in cols}
    rec.update(index=0, set="grid", status="lost", duration_s=2.0)
    with pytest.raises(InvalidValueError, match="valid: \\['touch', 'miss', 'timeout'\\]"):
        CalibrationDataset.from_records({}, [rec])


def test_largest_rectangle_equals_brute_force():
    from jaxcal.calib.targets import _largest_rectangle

    rng = np.random.default_rng(0)
    for _ in range(100):
        mask = rng.random((6, 7)) < 0.8
        best = max(
            (i1 - i0) * (j1 - j0)
            for i0 in range(6)
            for i1 in range(i0, 6)
            for j0 in range(7)
            for j1 in range(j0, 7)
            if mask[i0 : i1 + 1, j0 : j1 + 1].all()
        )
        (i0, i1), (j0, j1) = _largest_rectangle(mask)
        assert mask[i0 : i1 + 1, j0 : j1 + 1].all()
        assert (i1 - i0) * (j1 - j0) == best
    assert _largest_rectangle(np.zeros((3, 3), bool)) == ((0, -1), (0, -1))


def test_largest_triangle_of_points_equals_brute_force():
    from itertools import combinations

    from jaxcal.geometry.workspace import largest_triangle_of

    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 100, (40, 2))

    def area(t):
        (ax, ay), (bx, by), (cx, cy) = pts[list(t)]
        return abs((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))

    best = max(combinations(range(len(pts)), 3), key=area)
    got = largest_triangle_of(pts)
    assert len(set(got)) == 3 and area(got) == pytest.approx(area(best), rel=1e-12)

"""M1-M3 as models: training (known answers, determinism, the scan against a plain loop),
the predictor's JAX composability, model files, ``jaxcal train``."""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from jaxcal.geometry.heights import HeightGrid
from jaxcal.models.io import ModelFileError, load_model, read_header, save_model
from jaxcal.models.train import (
    TrainConfig,
    cross_validate,
    cross_validate_and_fit,
    epoch_chunk,
    fit_final,
)

GRID = HeightGrid(
    np.array([0.28, 0.36, 0.45]),
    np.array([-0.2, 0.0, 0.2]),
    np.array([[0.06, 0.062, 0.064], [0.061, 0.063, 0.066], [0.07, 0.071, 0.072]]),
)


def _affine_data(n=240, seed=0):
    rng = np.random.default_rng(seed)
    px = rng.uniform([200, 150], [1700, 950], (n, 2))
    xy = np.c_[0.53 - px[:, 1] * 2.5e-4, 0.22 - px[:, 0] * 2.5e-4]
    z = np.asarray(GRID(xy))
    return px, np.c_[xy, z]


def test_m3_learns_a_known_map_and_cv_reports_held_out_error():
    px, y = _affine_data()
    res = cross_validate("m3", px, y, TrainConfig(), seeds=(0,))
    assert res.heldout_err_m.shape == (1, len(px))
    assert res.mean_err_m < 2e-3  # 2 mm on a 40 cm map
    assert res.history[0, :, -1].max() < res.history[0, :, 0].min()  # the loss went down
    assert sorted(np.bincount(res.folds)) == [48] * 5


def test_training_is_deterministic_per_seed():
    px, y = _affine_data(80)
    a, _ = fit_final("m2", px, y[:, :2], TrainConfig(epochs=5), seed=3, grid=GRID)
    b, _ = fit_final("m2", px, y[:, :2], TrainConfig(epochs=5), seed=3, grid=GRID)
    c, _ = fit_final("m2", px, y[:, :2], TrainConfig(epochs=5), seed=4, grid=GRID)
    leaves = lambda m: jax.tree.leaves(eqx.filter(m.mlp, eqx.is_array))  # noqa: E731
    assert all(np.array_equal(u, v) for u, v in zip(leaves(a), leaves(b)))
    assert not all(np.array_equal(u, v) for u, v in zip(leaves(a), leaves(c)))


def test_folds_and_the_deployed_model_in_one_training_equal_plain_loops():
    """train_model's one vmapped run of the folds and the all-rows model: a fold (its epochs
    shorter than the all-rows task's, their extra steps skipped) and the deployed model each
    equal the plain per-step loop of their own rows and key; the epochs are reported."""
    from jaxcal.bench.training import python_loop_train

    px, y = _affine_data(53)  # folds of 42-43 rows: 3 steps an epoch; all rows: 4
    cfg = TrainConfig(epochs=6)
    seen = []
    res, model, hist = cross_validate_and_fit(
        "m3", px, y, cfg, seed=2, progress=lambda d, t: seen.append((d, t))
    )
    assert seen == [(d, 6) for d in range(7)] and hist.shape == (6,)
    arrays = lambda m: jax.tree.leaves(eqx.filter(m.mlp, eqx.is_array))  # noqa: E731
    fold0 = python_loop_train(
        "m3", px, y, cfg, mask=res.folds != 0, key=jax.random.fold_in(jax.random.PRNGKey(2), 0)
    )
    for u, v in zip(arrays(res.models[0][0]), arrays(fold0)):
        np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-12)
    for u, v in zip(arrays(model), arrays(python_loop_train("m3", px, y, cfg, seed=2))):
        np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-12)
    held = res.folds == 0  # the fold's error is its model's on the rows it did not see
    err = np.linalg.norm(np.asarray(fold0(px[held]))[:, :2] - y[held, :2], axis=1)
    np.testing.assert_allclose(res.heldout_err_m[0, held], err, rtol=1e-9)


def test_epoch_chunks_divide_the_epochs():
    assert [epoch_chunk(e) for e in (1, 2, 7, 20, 200, 201, 210)] == [1, 1, 1, 2, 20, 3, 21]


def test_scan_training_equals_a_plain_per_step_loop():
    from jaxcal.bench.training import python_loop_train

    px, y = _affine_data(50)
    cfg = TrainConfig(epochs=3)
    scan_model, _ = fit_final("m3", px, y, cfg, seed=1)
    loop_model = python_loop_train("m3", px, y, cfg, seed=1)
    arrays = lambda m: jax.tree.leaves(eqx.filter(m.mlp, eqx.is_array))  # noqa: E731
    assert len(arrays(scan_model)) == 4
    for u, v in zip(arrays(scan_model), arrays(loop_model)):
        np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-12)


def test_predictor_composes_with_jit_vmap_and_grad(tmp_path):
    px, y = _affine_data(80)
    for kind, target in (("m2", y[:, :2]), ("m3", y)):
        model, _ = fit_final(kind, px, target, TrainConfig(epochs=3), grid=GRID)
        path = save_model(tmp_path / f"{kind}.eqx", model)
        predict = jaxcal.load_predictor(path)
        q = jnp.asarray(px[:7])
        out = predict(q)
        assert out.shape == (7, 3) and predict(jnp.zeros((2, 3, 2))).shape == (2, 3, 3)
        np.testing.assert_allclose(jax.jit(jax.vmap(predict))(q), out, atol=1e-12)

        def loss(p, predict=predict):
            return jnp.sum(predict(p) ** 2)

        g = jax.grad(loss)(q[0])
        h = 1e-3
        fd = [(loss(q[0] + h * e) - loss(q[0] - h * e)) / (2 * h) for e in jnp.eye(2)]
        np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-12)


def test_model_files_round_trip_and_refuse_the_wrong_thing(tmp_path):
    from jaxcal.models import M1

    px, y = _affine_data(60)
    m3, _ = fit_final("m3", px, y, TrainConfig(epochs=2))
    m1 = M1.fit(px, y[:, :2], GRID)
    for kind, model in (("m1", m1), ("m3", m3)):
        path = save_model(tmp_path / f"{kind}.eqx", model, data_sha256="ab" * 32)
        back, header = load_model(path, kind)
        assert header["kind"] == kind and header["data_sha256"] == "ab" * 32
        np.testing.assert_array_equal(np.asarray(back(px)), np.asarray(model(px)))
    with pytest.raises(ModelFileError, match="holds a m3 model, not m2"):
        load_model(tmp_path / "m3.eqx", "m2")
    header = read_header(tmp_path / "m3.eqx")
    raw = (tmp_path / "m3.eqx").read_bytes().split(b"\n", 1)[1]
    (tmp_path / "old.eqx").write_bytes(
        json.dumps({**header, "jaxcal_version": "0.0.1"}).encode() + b"\n" + raw
    )
    with pytest.raises(ModelFileError, match="written by jaxcal 0.0.1"):
        load_model(tmp_path / "old.eqx")
    (tmp_path / "junk.eqx").write_bytes(b"\x00\x01 not a model")
    with pytest.raises(ModelFileError, match="not a jaxcal model"):
        load_model(tmp_path / "junk.eqx")
    with pytest.raises(Exception, match="valid choices"):
        load_model(tmp_path / "m3.eqx", "m9")


def test_jaxcal_train_on_the_real_nico_folder(tmp_path, nico_dataset_path):
    from jaxcal.cli import main

    folder = nico_dataset_path / "model1" / "2seconds"
    assert (
        main(["train", "--model", "m2", "--data", str(folder), "--out", str(tmp_path / "m2.eqx")])
        == 0
    )
    header = read_header(tmp_path / "m2.eqx")
    assert header["kind"] == "m2" and header["training"]["n_train"] == 245
    assert 3.0 < header["training"]["cv_heldout_err_mm"] < 7.0  # paper-replica range ~5.7 mm
    p = jaxcal.load_predictor(tmp_path / "m2.eqx")
    assert np.all(np.isfinite(np.asarray(p(jnp.array([[960.0, 540.0]])))))
    # the file records where its inputs are valid: the screen and the hull of the 245 touches
    assert header["input_domain"]["resolution_px"] == [1920, 1080]
    checked = jaxcal.load_predictor(tmp_path / "m2.eqx", checked=True)
    np.testing.assert_allclose(checked(np.array([960.0, 540.0])), p(jnp.array([960.0, 540.0])))
    with pytest.raises(jaxcal.InvalidValueError, match="off the 1920 x 1080 screen"):
        checked(np.array([5000.0, -300.0]))
    assert (
        main(["train", "--model", "m3", "--data", str(tmp_path), "--out", str(tmp_path / "x.eqx")])
        == 2
    )


def test_shipped_predictors_load_and_agree_with_their_header():
    """Each shipped file's parameters are what its header says (kind, dtype, grid shape, network
    width, normalisation, input domain), and the three files are of the one collection their
    headers name (models/README.md): the same data hash, rows and area; M2's height grid is
    M1's; M1's training error bounds how far its map of the mean touch lies from the mean
    target that M2's and M3's normalisation records."""
    loaded = {}
    for kind in ("m1", "m2", "m3"):
        path = jaxcal.shipped_model(f"nico_twin_{kind}")
        header = read_header(path)
        assert header["kind"] == kind
        predict = jaxcal.load_predictor(path, kind)
        model = loaded[kind] = predict.model
        out = np.asarray(predict(jnp.array([[960.0, 540.0], [700.0, 400.0]])))
        assert out.dtype == np.dtype(header["dtype"])  # the tests run with float64
        # the screen's middle maps onto the table in front of the robot, at the screen's height
        assert np.all((out[:, 0] > 0.2) & (out[:, 0] < 0.6) & (np.abs(out[:, 1]) < 0.3))
        assert np.all((out[:, 2] > 0.03) & (out[:, 2] < 0.15))
        if kind in ("m1", "m2"):
            assert list(np.shape(model.z)) == header["grid_shape"]
        else:
            assert header["grid_shape"] is None
        if kind != "m1":
            norm = header["normalisation"]
            for k, v in norm.items():
                np.testing.assert_array_equal(np.asarray(getattr(model, k)), v, err_msg=k)
            assert model.mlp.width_size == header["hyper"]["hidden"]
            assert model.mlp.out_size == len(norm["out_mean"]) == (2 if kind == "m2" else 3)
        # the input domain: the header's hull, pulled in a little, is accepted; pushed out a
        # little (still on the screen), refused
        area = np.asarray(header["input_domain"]["area_px"])
        centre = area.mean(0)
        checked = jaxcal.load_predictor(path, kind, checked=True)
        checked(centre + 0.95 * (area - centre))
        pushed = centre + 1.05 * (area - centre)
        on_screen = np.all((pushed >= 0) & (pushed < np.array([1920, 1080])), axis=1)
        assert on_screen.sum() >= 3  # most of the hull's corners lie inside the panel
        for vertex in pushed[on_screen]:
            with pytest.raises(jaxcal.InvalidValueError, match="outside the calibrated area"):
                checked(vertex)
        for vertex in pushed[~on_screen]:  # a corner at the panel's edge: off the screen
            with pytest.raises(jaxcal.InvalidValueError, match="off the 1920 x 1080 screen"):
                checked(vertex)
    headers = [read_header(jaxcal.shipped_model(f"nico_twin_{k}")) for k in ("m1", "m2", "m3")]
    with pytest.raises(
        jaxcal.InvalidValueError, match="no shipped model 'm9'; valid choices: nico_twin_m1"
    ):
        jaxcal.shipped_model("m9")
    for key in ("data_sha256", "input_domain"):
        assert headers[0][key] == headers[1][key] == headers[2][key], key
    assert len({h["training"]["n_train"] for h in headers}) == 1
    m1, m2, m3 = (loaded[k] for k in ("m1", "m2", "m3"))
    for k in ("xs", "ys", "z"):
        np.testing.assert_array_equal(np.asarray(getattr(m2, k)), getattr(m1, k))
    np.testing.assert_array_equal(m2.in_mean, m3.in_mean)  # the same touches
    # the same targets (a mean over x, y alone and over x, y, z may round apart by an ulp)
    np.testing.assert_allclose(m2.out_mean, m3.out_mean[:2], rtol=1e-12, atol=0)
    # M1's x, y is affine in the pixels, so M1 of the mean touch is the mean of M1's answers;
    # its distance from the mean target is at most the mean distance, M1's training error
    # (measured: 1.8 mm against 4.3 mm)
    gap_mm = np.linalg.norm(np.asarray(m1(m2.in_mean))[:2] - np.asarray(m2.out_mean)) * 1e3
    assert gap_mm <= headers[0]["training"]["train_err_mm"]

"""Eager calls of the models (M1-M3), the predictor, the checked predictor, model loading and the
training run one compiled program per class of batch sizes (the rows padded to a power of two,
at least 16): a second batch size of a class compiles nothing, and the padding changes no
answer. Programs are counted with a ``jax.monitoring`` listener: every program lowered or
compiled (a hit of the persistent compilation cache is lowered too, so it counts)."""

import contextlib

import equinox as eqx
import jax
import numpy as np
import pytest
from jax import monitoring
from support.model_files import fitted_models, save_models, touches

import jaxcal
from jaxcal.geometry.heights import HeightGrid
from jaxcal.kinematics.batching import batch_class
from jaxcal.models import M1
from jaxcal.models import train as train_mod
from jaxcal.models.io import load_model
from jaxcal.models.train import TrainConfig, cross_validate_and_fit, fit_final

GRID = HeightGrid(np.array([0.28, 0.45]), np.array([-0.2, 0.2]), np.array([[0.07, 0.071]] * 2))
_EVENTS = (
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
_active: list[list[str]] = []


def _listener(event, duration, **kwargs):
    if event in _EVENTS:
        for seen in _active:
            seen.append(event)


monitoring.register_event_duration_secs_listener(_listener)


@contextlib.contextmanager
def new_programs():
    """The programs lowered or compiled in the block (a list of events, empty: none)."""
    seen: list[str] = []
    _active.append(seen)
    try:
        yield seen
    finally:
        _active.remove(seen)


def _data(n=60, seed=0):
    return touches(n, seed, z=lambda px: 0.07 + 0.001 * np.sin(px[:, 0] / 300))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("compiles")
    px, y = _data()
    return save_models(tmp, fitted_models(px, y, GRID), px), px


def test_shape_classes():
    sizes = (0, 1, 2, 16, 17, 32, 33, 250, 256, 257)
    assert [batch_class(n, fine=True) for n in sizes] == [16, 16, 16, 16, 32, 32, 64, 256, 256, 512]


@pytest.mark.parametrize("kind", ["m1", "m2", "m3"])
def test_eager_model_and_predictors_compile_once_per_class(files, kind):
    paths, px = files
    model = load_model(paths[kind])[0]
    predict = jaxcal.load_predictor(paths[kind])
    checked = jaxcal.load_predictor(paths[kind], checked=True)
    for f in (model, predict, checked):  # the first call of each class compiles
        f(px[:20]), f(px[0])
    with new_programs() as seen:
        got = {
            "model": np.asarray(model(px[:27])),
            "predict": np.asarray(predict(px[:31])),
            "checked": np.asarray(checked(px[:25])),
            "batch of batches": np.asarray(model(px[:24].reshape(3, 8, 2))),
            "smallest class": np.asarray(predict(px[:16])),
        }
    assert seen == [], f"{kind}: a new batch size of a shape class compiled {len(seen)} programs"
    # padding changes no answer: the rows as the unpadded program gives them, each as alone
    whole = np.asarray(jax.jit(lambda p: model(p))(px[:31]))
    opts = dict(rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got["model"], whole[:27], **opts)
    np.testing.assert_allclose(got["predict"], whole, **opts)
    np.testing.assert_allclose(got["checked"], whole[:25], **opts)
    np.testing.assert_allclose(got["batch of batches"], whole[:24].reshape(3, 8, 3), **opts)
    np.testing.assert_allclose(got["smallest class"], whole[:16], **opts)
    np.testing.assert_allclose(np.asarray(model(px[3])), whole[3], **opts)
    assert model(np.zeros((0, 2))).shape == (0, 3) and predict(px[:0]).shape == (0, 3)


def test_loading_model_files_compiles_nothing_per_leaf_shape(files):
    paths, px = files
    load_model(paths["m3"])  # equinox's one scalar program, once
    with new_programs() as seen:
        loaded = {kind: load_model(path)[0] for kind, path in paths.items()}
    assert seen == []
    assert isinstance(loaded["m1"], M1) and loaded["m2"].z.shape == GRID.z.shape


def test_training_compiles_once_per_class_and_padding_changes_nothing(monkeypatch):
    px, y = _data(60)
    cfg = TrainConfig(epochs=2)
    fit_final("m3", px[:40], y[:40], cfg, seed=1)  # rows padded to 64
    cross_validate_and_fit("m3", px[:40], y[:40], cfg, seed=1)
    with new_programs() as seen:
        model, hist = fit_final("m3", px[:50], y[:50], cfg, seed=1)  # 4 steps an epoch, not 3
        res, deployed, dep_hist = cross_validate_and_fit("m3", px[:55], y[:55], cfg, seed=1)
    assert seen == [], f"a new row count of a shape class compiled {len(seen)} programs"
    # the same trainings on the rows as they are (no padding): the same models and losses
    monkeypatch.setattr(train_mod, "_train_rows", lambda n: n)
    model0, hist0 = fit_final("m3", px[:50], y[:50], cfg, seed=1)
    res0, deployed0, dep_hist0 = cross_validate_and_fit("m3", px[:55], y[:55], cfg, seed=1)
    arrays = lambda m: jax.tree.leaves(eqx.filter(m, eqx.is_array))  # noqa: E731
    opts = dict(rtol=1e-10, atol=1e-13)
    for a, b in [(model, model0), (deployed, deployed0)] + list(zip(res.models[0], res0.models[0])):
        for u, v in zip(arrays(a), arrays(b), strict=True):
            np.testing.assert_allclose(u, v, **opts)
    np.testing.assert_allclose(hist, hist0, **opts)
    np.testing.assert_allclose(dep_hist, dep_hist0, **opts)
    np.testing.assert_allclose(res.heldout_err_m, res0.heldout_err_m, **opts)
    np.testing.assert_allclose(res.history, res0.history, **opts)

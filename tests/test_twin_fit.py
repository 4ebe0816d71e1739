"""The default profile's geometry fit (jaxcal.backends.twin.fit): parameters <-> profile round
trip, and known-answer recovery (touches made from a known geometry are fitted back)."""

import jax
import numpy as np
import pytest

import jaxcal.backends.twin.fit as F
from jaxcal.backends.twin import default_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.errors import InvalidValueError


@pytest.fixture(scope="module")
def model():
    return F._GeometryModel(F.NOISE_BASE)


def _same_values(a: TwinProfile, b: TwinProfile):
    for section in ("joints", "geometry", "screen"):
        for key, va in a.values[section].items():
            vb = b.values[section][key]
            if isinstance(va, dict):
                for body in va:
                    np.testing.assert_allclose(va[body], vb[body], atol=1e-12, err_msg=body)
            else:
                np.testing.assert_allclose(va, vb, atol=1e-12, err_msg=f"{section}.{key}")


def test_parameters_round_trip_through_the_default_profile(model):
    p = default_profile()
    th = model.theta_of(p)
    assert th.shape == F._PRIOR_SD.shape
    _same_values(p, model.to_profile(th, p))


def test_parameters_of_a_body_the_fit_does_not_move_are_refused(model):
    p = default_profile().replace(geometry={"body_offset_m": {"right_shoulder": [0.001, 0, 0]}})
    with pytest.raises(InvalidValueError, match="right_shoulder"):
        model.theta_of(p)


def test_geometry_fit_recovers_the_touches_of_a_known_geometry(
    model, nico_dataset_path, monkeypatch
):
    """Touches predicted from a known geometry (half a prior standard deviation on every
    parameter) at the real read-backs are fitted from the nominal start on the training
    sessions; the fit predicts the held-out sessions' touches to 0.2 mm (the nominal geometry
    misses them by millimetres). In-plane data alone leave some parameters traded against
    others (link origins against offsets, pixel pitch against link lengths), so the check is
    on what the data determine: the touches."""
    from jaxcal.data.nico2d import load_2s_runs

    runs = load_2s_runs(nico_dataset_path / "model1" / "2seconds")
    train = F.train_mask(runs)
    truth = np.random.default_rng(0).normal(0, 0.5, F._PRIOR_SD.shape) * F._PRIOR_SD
    q = runs.q_read
    px = np.asarray(model.predict(model.jnp.asarray(truth), model.jnp.asarray(q))[0])
    # in-plane only: synthetic fingertips do not rest on the synthetic screen
    monkeypatch.setattr(F, "HEIGHT_WEIGHT", 0.0)
    monkeypatch.setattr(F, "GOAL_PRESS_M", -1.0)
    monkeypatch.setattr(model, "_resid", jax.jit(model._residuals))
    monkeypatch.setattr(model, "_jac", jax.jit(jax.jacfwd(model._residuals)))
    th = model.fit(q[train], px[train], q[train])
    assert model.errors_mm(np.zeros_like(th), q[~train], px[~train]).mean() > 2.0
    assert model.errors_mm(th, q[train], px[train]).mean() < 0.2
    assert model.errors_mm(th, q[~train], px[~train]).mean() < 0.2

"""The default profile's geometry fit (jaxcal.backends.twin.fit): parameters <-> profile round
trip, and known-answer recovery (touches made from a known geometry are fitted back)."""

import jax
import numpy as np
import pytest

import jaxcal.backends.twin.fit as F
from jaxcal.backends.twin import default_profile
from jaxcal.errors import InvalidValueError


@pytest.fixture(scope="module")
def model():
    return F._GeometryModel(F.NOISE_BASE)


#: the profile keys the geometry fit writes
FITTED_KEYS = {
    "joints": ("offset_rad", "gain"),
    "geometry": ("body_offset_m", "fingertip_offset_m"),
    "screen": ("center_m", "roll_rad", "pitch_rad", "yaw_rad", "pixel_pitch_mm"),
}


def test_parameters_round_trip_through_the_default_profile(model):
    """``theta_of`` then ``to_profile`` onto another base gives the default profile's fitted keys
    back (a key ``to_profile`` dropped would keep the other base's value and fail here)."""
    p = default_profile()
    th = model.theta_of(p)
    assert th.shape == F._PRIOR_SD.shape
    back = model.to_profile(th, F.NOISE_BASE)
    for section, keys in FITTED_KEYS.items():
        for key in keys:
            va, vb = p.values[section][key], back.values[section][key]
            if isinstance(va, dict):
                for body in va:
                    np.testing.assert_allclose(va[body], vb[body], atol=1e-12, err_msg=body)
            else:
                np.testing.assert_allclose(va, vb, atol=1e-12, err_msg=f"{section}.{key}")
    assert F.NOISE_BASE.get("joints", "offset_rad") is not None
    assert not np.allclose(F.NOISE_BASE.get("joints", "offset_rad"), p.get("joints", "offset_rad"))


def test_parameters_of_a_profile_the_model_cannot_express_are_refused(model):
    p = default_profile().replace(geometry={"body_offset_m": {"right_shoulder": [0.001, 0, 0]}})
    with pytest.raises(InvalidValueError, match="right_shoulder"):
        model.theta_of(p)
    p = default_profile().replace(screen={"resolution_px": [1280, 800]})
    with pytest.raises(InvalidValueError, match="resolution_px"):
        model.theta_of(p)


def _twin_touch_px(profile, q: np.ndarray) -> np.ndarray:
    """Where the twin's own scene puts the fingertip in screen pixels at joint angles ``q``
    (commanded space, i.e. read-backs): its joint gains and offsets, body and fingertip offsets,
    and pixel frame (kinematics only, unrounded)."""
    import mujoco

    from jaxcal.backends.twin.reality import TwinReality

    r = TwinReality(profile, seed=0)
    m, d = r.model, r.data
    out = np.empty((len(q), 2))
    for i, qi in enumerate(q):
        d.qpos[:] = m.qpos0  # the finger's compliance joint unloaded
        d.qpos[r.qadr] = r.to_true(qi)
        mujoco.mj_kinematics(m, d)
        R = d.site_xmat[r.px_site].reshape(3, 3)
        out[i] = (R.T @ (r.fingertip() - d.site_xpos[r.px_site]))[:2] / r.pitch_m
    return out


def test_geometry_fit_recovers_the_touches_of_a_known_twin(model, nico_dataset_path, monkeypatch):
    """A twin with a known geometry (each parameter drawn with half its prior's standard
    deviation) makes touches at the real read-backs through its own MuJoCo scene; the fit, from
    the nominal start on the training sessions, predicts the held-out sessions' touches to
    0.2 mm (the nominal geometry misses them by about 3 cm). This ties the fit's kinematic
    model to the twin's conventions (joint gains and offsets, body origins, pixel frame). In-plane
    data alone leave some parameters traded against others (link origins against offsets, pixel
    pitch against link lengths), so the check is on what the data determine: the touches."""
    from jaxcal.data.nico2d import load_2s_runs

    runs = load_2s_runs(nico_dataset_path / "model1" / "2seconds")
    train = F.train_mask(runs)
    truth = np.random.default_rng(0).normal(0, 0.5, F._PRIOR_SD.shape) * F._PRIOR_SD
    q = runs.q_read
    px = _twin_touch_px(model.to_profile(truth, F.NOISE_BASE), q)
    # the fit's own model agrees with the twin's scene on the true geometry
    own = np.asarray(model.predict(model.jnp.asarray(truth), model.jnp.asarray(q))[0])
    assert np.abs(own - px).max() < 1e-6  # px
    # in-plane only: the synthetic fingertips do not rest on the synthetic screen
    monkeypatch.setattr(F, "HEIGHT_WEIGHT", 0.0)
    monkeypatch.setattr(F, "GOAL_PRESS_M", -1.0)
    monkeypatch.setattr(model, "_resid", jax.jit(model._residuals))
    monkeypatch.setattr(model, "_jac", jax.jit(jax.jacfwd(model._residuals)))
    th = model.fit(q[train], px[train], q[train])
    assert model.errors_mm(np.zeros_like(th), q[~train], px[~train]).mean() > 10.0
    assert model.errors_mm(th, q[train], px[train]).mean() < 0.2
    assert model.errors_mm(th, q[~train], px[~train]).mean() < 0.2

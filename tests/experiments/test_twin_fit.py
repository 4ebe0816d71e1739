"""The default profile's geometry fit (jaxcal.experiments.twin_fit, on jaxcal.refine): parameters
<-> profile round trip, refusal of what a profile or the model cannot express, and known-answer
recovery (touches made by the twin's own scene from a known geometry are fitted back)."""

import mujoco
import numpy as np
import pytest

import jaxcal.experiments.twin_fit as T
from jaxcal.backends.twin import default_profile
from jaxcal.backends.twin.reality import TwinReality
from jaxcal.data.nico2d import load_2s_runs
from jaxcal.errors import InvalidValueError
from jaxcal.experiments.twin_replay import (
    NOISE_BASE,
    match_readback_spread,
    near_pairs,
    readback_spread_deg,
    train_mask,
)
from jaxcal.refine import GROUPS


@pytest.fixture(scope="module")
def geometry():
    return T.TwinGeometry(NOISE_BASE)


#: the profile keys the geometry fit writes
FITTED_KEYS = {
    "joints": ("offset_rad", "gain"),
    "geometry": ("body_offset_m", "fingertip_offset_m"),
    "screen": ("center_m", "roll_rad", "pitch_rad", "yaw_rad", "pixel_pitch_mm"),
}


def _draw(geometry, scale: float, seed: int = 0) -> dict:
    """Every fitted group drawn with ``scale`` times its prior's standard deviation, the others
    at zero."""
    rng = np.random.default_rng(seed)
    theta = {g: np.zeros(p.mean.shape) for g, p in geometry.priors.items()}
    for g in T.FIT_GROUPS:
        p = geometry.priors[g]
        theta[g] = rng.normal(0.0, scale, p.mean.shape) * p.sd
    return theta


def test_parameters_round_trip_through_the_default_profile(geometry):
    """``theta_of`` then ``to_profile`` onto another base gives the default profile's fitted keys
    back (a key ``to_profile`` dropped would keep the other base's value and fail here); and
    parameters -> profile -> parameters is the identity."""
    p = default_profile()
    th = geometry.theta_of(p)
    assert set(th) == set(GROUPS)
    assert all(th[g].shape == geometry.model.shapes[g] for g in GROUPS)
    back = geometry.to_profile(th, NOISE_BASE)
    for section, keys in FITTED_KEYS.items():
        for key in keys:
            va, vb = p.values[section][key], back.values[section][key]
            if isinstance(va, dict):
                for body in va:
                    np.testing.assert_allclose(va[body], vb[body], atol=1e-12, err_msg=body)
            else:
                np.testing.assert_allclose(va, vb, atol=1e-12, err_msg=f"{section}.{key}")
    assert not np.allclose(NOISE_BASE.get("joints", "offset_rad"), p.get("joints", "offset_rad"))
    assert not np.allclose(NOISE_BASE.get("screen", "center_m"), p.get("screen", "center_m"))
    truth = _draw(geometry, 1.0, seed=3)
    again = geometry.theta_of(geometry.to_profile(truth, NOISE_BASE))
    for g in GROUPS:
        np.testing.assert_allclose(again[g], truth[g], atol=1e-12, err_msg=g)


def test_the_screen_guess_is_the_base_profile_screen(geometry):
    """At zero parameters the model's screen is the base's: centre, pitch, nominal pixel frame."""
    frame = geometry.model.screen_frame(geometry.theta_of(NOISE_BASE))
    w, h = frame.resolution_px
    centre = frame.origin + frame.u * w / 2 + frame.v * h / 2
    np.testing.assert_allclose(centre, NOISE_BASE.get("screen", "center_m"), atol=1e-15)
    np.testing.assert_allclose(frame.pitch_mm, NOISE_BASE.get("screen", "pixel_pitch_mm"))
    pitch = frame.pitch_mm * 1e-3
    np.testing.assert_allclose(np.c_[frame.u / pitch[0], frame.v / pitch[1]], T.R_PX_NOMINAL[:, :2])
    assert all(np.all(v == 0) for v in geometry.theta_of(NOISE_BASE).values())


def test_what_the_model_or_a_profile_cannot_express_is_refused(geometry):
    p = default_profile().replace(geometry={"body_offset_m": {"right_shoulder": [0.001, 0, 0]}})
    with pytest.raises(InvalidValueError, match="right_shoulder"):
        geometry.theta_of(p)
    p = default_profile().replace(screen={"resolution_px": [1280, 800]})
    with pytest.raises(InvalidValueError, match="resolution_px"):
        geometry.theta_of(p)
    theta = geometry.theta_of(default_profile())
    theta["skew"] = np.array([1e-3])
    with pytest.raises(InvalidValueError, match="skew"):
        geometry.to_profile(theta, NOISE_BASE)


def test_the_job_has_a_help_text(capsys):
    with pytest.raises(SystemExit) as stop:
        T.main(["--help"])
    assert stop.value.code == 0
    assert "--output" in capsys.readouterr().out


def _twin_touch_px(profile, q: np.ndarray) -> np.ndarray:
    """Where the twin's own scene puts the fingertip in screen pixels at joint angles ``q``
    (commanded space, i.e. read-backs): its joint gains and offsets, body and fingertip offsets,
    and pixel frame (kinematics only, unrounded)."""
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


def test_geometry_fit_recovers_the_touches_of_a_known_twin(geometry, nico_dataset_path):
    """A twin with a known geometry (each parameter drawn with half its prior's standard
    deviation) makes touches at the real read-backs through its own MuJoCo scene; the fit, from
    the nominal start on the training sessions, predicts the held-out sessions' touches to
    0.2 mm (the nominal geometry misses them by about 3 cm). This ties the refinement's
    kinematic model to the twin's conventions (joint gains and offsets, body origins, pixel
    frame). In-plane data alone leave some parameters traded against others (link origins
    against offsets, pixel pitch against link lengths), so the check is on what the data
    determine: the touches."""
    runs = load_2s_runs(nico_dataset_path / "model1" / "2seconds")
    train = train_mask(runs)
    truth = _draw(geometry, 0.5)
    q = runs.q_read
    px = _twin_touch_px(geometry.to_profile(truth, NOISE_BASE), q)
    # the refinement's model agrees with the twin's scene on the true geometry
    assert np.abs(geometry.predict(truth, q) - px).max() < 1e-6  # px
    # in-plane only: the synthetic fingertips do not rest on the synthetic screen
    in_plane = T.TwinGeometry(NOISE_BASE, plane_weight=0.0, goal_press_mm=0.0)
    th, info = in_plane.fit(q[train], px[train])
    assert info["converged"]
    zero = in_plane.theta_of(NOISE_BASE)
    assert in_plane.errors_mm(zero, q[~train], px[~train]).mean() > 10.0
    assert in_plane.errors_mm(th, q[train], px[train]).mean() < 0.2
    assert in_plane.errors_mm(th, q[~train], px[~train]).mean() < 0.2


def test_the_driver_path_parts_the_same_goals_by_the_read_back_noise_alone(nico_dataset_path):
    """Twelve real 2-s goals through make_twin's arm (speeds from its read-back): without noise
    two seeds land on the same pixels; with the touch noise alone they part by about its spread;
    with the fitted read-back noise too, the moves themselves differ (bench twin_fidelity's
    driver_repeat)."""
    from jaxcal.experiments.twin_replay import driver_replay

    goals = load_2s_runs().q_goal[::20][:12]
    fitted = default_profile()
    touch_only = fitted.replace(joints={"readback_noise_rad": [0.0] * 6})
    silent = touch_only.replace(screen={"touch_noise_px": 0.0})
    a, b = (driver_replay(silent, goals, seed) for seed in (1, 2))
    assert np.all(np.isfinite(a)) and np.array_equal(a, b)  # deterministic without noise
    d_touch = np.linalg.norm(
        driver_replay(touch_only, goals, 1) - driver_replay(touch_only, goals, 2), axis=1
    )
    assert 0.2 < d_touch.mean() < 3.0  # two 1-px draws per axis: 1.8 px apart on average
    d_fitted = np.linalg.norm(
        driver_replay(fitted, goals, 1) - driver_replay(fitted, goals, 2), axis=1
    )
    assert d_fitted.mean() > d_touch.mean()


def test_readback_spread_takes_the_goals_difference_out():
    q_goal = np.zeros((3, 6))
    q_goal[1, 0] = np.radians(0.4)  # a near goal: 0.4 deg further on shoulder_z
    q_read = q_goal.copy()
    q_read[1, 0] += np.radians(0.1)  # and read 0.1 deg beyond it
    q_read[2, 2] = np.radians(-0.3)
    pairs = near_pairs(q_goal)
    assert pairs == [(0, 1), (0, 2), (1, 2)]
    spread = readback_spread_deg(q_goal, q_read, pairs)
    np.testing.assert_allclose(spread[0], [0.1, 0, 0, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(spread[1], [0, 0, 0.3, 0, 0, 0], atol=1e-12)
    assert near_pairs(q_goal, within_deg=0.3) == [(0, 2)]


def test_readback_noise_comes_down_to_the_real_repeats(nico_dataset_path):
    """Stage 4 on the real rows that have a near twin (41 rows, 24 pairs): the stand-in noise on
    shoulder_z reads apart twice as far as the real encoder and is lowered until it does not;
    the arm joints, whose twin reads repeat better than the real ones, keep theirs."""
    runs = load_2s_runs()
    rows = np.unique(np.ravel(near_pairs(runs.q_goal)))
    sub = runs.select(np.isin(np.arange(len(runs)), rows))
    start = default_profile().replace(joints={"readback_noise_rad": [0.0054] + [0.0005] * 5})
    out, report = match_readback_spread(start, sub, rounds=4)
    real = np.array(report["real_spread_deg"])
    assert report["pairs"] == 24
    assert report["twin_spread_before_deg"][0] > 1.5 * real[0]  # what the stage is for
    noise = out.get("joints", "readback_noise_rad")
    assert 0.0 < noise[0] < 0.0054
    assert report["twin_spread_after_deg"][0] <= real[0]
    np.testing.assert_array_equal(noise[1:5], 0.0005)
    # only the read-back noise changed
    assert out.replace(joints={"readback_noise_rad": [0.0054] + [0.0005] * 5}).id == start.id

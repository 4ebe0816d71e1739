"""The digital twin: profiles (schema, validation, random), physics (touches, misses, contact,
encoders), the Arm/Touchscreen interface, and that the calibration side cannot see the truth."""

import numpy as np
import pytest
from support.nico_right import TICK_RAD

import jaxcal
from jaxcal.backends import Arm, Touchscreen
from jaxcal.backends.twin import TwinProfile, make_twin, random_profile
from jaxcal.backends.twin.reality import TwinReality
from jaxcal.errors import InvalidValueError


def test_profile_round_trip_and_id(tmp_path):
    p = random_profile(5, 1.5)
    path = p.save(tmp_path / "p.toml")
    q = TwinProfile.load(path)
    assert q.values == p.values and q.id == p.id
    assert TwinProfile.nominal().id != p.id


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"joints": {"offset_deg": [0] * 6}}, r"unknown key joints.offset_deg; valid keys"),
        ({"joint": {}}, r"unknown section \[joint\]; valid sections"),
        ({"joints": {"gain": [1.0] * 5}}, r"list of 6 numbers in the order \['r_shoulder_z'"),
        ({"joints": {"gain": [1.0] * 5 + [1.5]}}, r"1.5 is outside the valid range \[0.8, 1.2\]"),
        ({"screen": {"yaw_rad": "a"}}, "must be a number"),
        ({"geometry": {"body_offset_m": {"elbow": [0, 0, 0]}}}, "valid bodies"),
        ({"servo": {"kp": [100.0] * 5 + [float("nan")]}}, "outside the valid range"),
    ],
)
def test_profile_validation_errors(data, match):
    with pytest.raises(InvalidValueError, match=match):
        TwinProfile.from_dict(data)


def test_profile_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[joints\noffset_rad = 1")
    with pytest.raises(InvalidValueError, match="not valid TOML"):
        TwinProfile.load(bad)
    with pytest.raises(InvalidValueError, match="not found"):
        TwinProfile.load(tmp_path / "missing.toml")
    with pytest.raises(InvalidValueError, match="severity"):
        random_profile(0, 3.5)


@pytest.mark.parametrize(("seed", "severity"), [(0, 0.0), (1, 1.0), (7, 2.0), (123, 2.0)])
def test_random_profiles_load_and_run(seed, severity, tmp_path):
    path = random_profile(seed, severity).save(tmp_path / "p.toml")
    profile = TwinProfile.load(path)
    arm, screen = make_twin(path, seed=seed)
    q = arm.read_joints()
    goal = np.clip(q + 0.05, arm.lower, arm.upper)
    arm.move_to(goal, 1.0)
    # Where the servo model lets a held joint rest: no torque within gear play + margin, then
    # kp * (error - band) holds gravity's torque. The encoder is on the motor side of the gear
    # play, so it sees margin + gravity / kp (link space; / gain in the commanded space), plus
    # 4 sigma of read-back noise and one tick of quantisation (the goal in whole bus ticks and
    # the read-back in encoder ticks, half a tick each). Gravity is the twin's, at the pose
    # reached (qfrc_bias at rest). Measured errors are 5-81 % of this; an arm that did not
    # move errs by the whole 0.05-rad step: 3.2-4.7x this bound here (2.5x asserted first).
    reality = arm._reality
    gravity = np.abs(reality.data.qfrc_bias[reality.dadr])
    g = profile.get
    tol = (g("servo", "margin_rad") + gravity / g("servo", "kp")) / g("joints", "gain")
    tol += 4 * g("joints", "readback_noise_rad") + np.asarray(TICK_RAD)
    assert np.all(np.abs(goal - q) > 2.5 * tol), (goal - q, tol)  # no joint clipped away
    assert np.all(np.abs(arm.read_joints() - goal) < tol), (arm.read_joints() - goal, tol)
    assert screen.wait_touch(0.0) is None  # in the air: no touch


@pytest.fixture(scope="module")
def nominal_twin():
    return make_twin(TwinProfile.nominal(), seed=0)


def _ik_goal(xyz):
    """IK in the posture family of ``home`` (finger down), as the procedure will do."""
    robot = jaxcal.load_nico()
    home = robot.keyframe("home")
    solver = jaxcal.IKSolver(
        jaxcal.ForwardKinematics(robot), jaxcal.IKOptions(rest_gain=0.2), rest_q=home
    )
    res = solver.solve(np.asarray(xyz, float), q_init=home)
    assert bool(res.converged)
    return np.asarray(res.q, float)


def test_teach_mode_goes_limp_and_holds_after(nominal_twin):
    arm, _ = nominal_twin
    arm.move_to(jaxcal.load_nico().keyframe("home"), 2.0)
    held, tip_held = arm.read_joints(), arm._reality.fingertip()
    with arm.teach():
        arm._reality.hold(1.0)  # nobody holds the arm: gravity pulls it down
        sagged = arm.read_joints()
        tip_sagged = arm._reality.fingertip()
    # limp: the arm falls until the table stops it (measured: the fingertip 79 mm lower,
    # shoulder_y 0.19 rad down). With the torque on it would stay within the servo's sag of
    # where it was held (gravity / kp: 0.01 rad, a few mm at the fingertip; see
    # test_random_profiles_load_and_run), so 30 mm and 0.1 rad are 3-10x a held arm's
    # deviation and under 0.6x what the limp arm does
    assert tip_held[2] - tip_sagged[2] > 0.03, (tip_held, tip_sagged)
    assert held[1] - sagged[1] > 0.1, held - sagged  # r_shoulder_y: gravity lowers the arm
    arm._reality.hold(0.5)
    np.testing.assert_allclose(arm.read_joints(), sagged, atol=0.02)  # holds where it was left


def test_twin_is_deterministic_per_seed():
    """The same seed gives the same read-backs and touch; another seed other noise draws: other
    read-backs (read-back noise 0.0005 rad, about a third of a tick) and another touch pixel
    (touch noise 1 px at severity 1)."""
    # 2.5 cm under the nominal surface: this profile's fingertip ends 3 cm above its IK goal
    # (its joint offsets), so a goal 1.5 cm under it (z = 0.05) stays in the air: no touch
    goal = _ik_goal([0.38, -0.05, 0.04])

    def run(seed):
        arm, screen = make_twin(random_profile(3, 1.0), seed=seed)
        arm.move_to(goal, 2.0)
        t = screen.wait_touch(0.1)
        assert t is not None, f"seed {seed}: no touch"
        return arm.read_joints(), (t.px, t.py)

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]
    assert not np.array_equal(a[0], c[0]) and a[1] != c[1], (a, c)


def test_the_interface_hides_the_profile():
    """What calibration code receives exposes no public path to the hidden profile."""
    arm, screen = make_twin(random_profile(2, 1.0))
    assert isinstance(arm, Arm) and isinstance(screen, Touchscreen)

    def public_values(obj, depth=0, seen=None):
        seen = seen if seen is not None else set()
        if id(obj) in seen or depth > 3:
            return
        seen.add(id(obj))
        yield obj
        for name in dir(obj):
            if name.startswith("_"):
                continue
            try:
                value = getattr(obj, name)
            except Exception:  # noqa: BLE001 - properties may refuse
                continue
            if callable(value):
                continue
            yield from public_values(value, depth + 1, seen)

    for root in (arm, screen):
        for value in public_values(root):
            assert not isinstance(value, TwinProfile | TwinReality), type(value)


def test_cli_writes_a_random_profile(tmp_path, capsys):
    from jaxcal.cli import main

    out = tmp_path / "p.toml"
    assert (
        main(
            [
                "twin",
                "profile",
                "--seed",
                "4",
                "--severity",
                "2",
                "--around",
                "nominal",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert "profile id" in capsys.readouterr().out
    make_twin(out)  # loads and builds


def test_schema_doc_is_current():
    from pathlib import Path

    from jaxcal.backends.twin.profile import schema_markdown

    doc = (Path(__file__).resolve().parents[2] / "docs" / "twin_profile.md").read_text()
    assert schema_markdown() in doc, "regenerate the table in docs/twin_profile.md"

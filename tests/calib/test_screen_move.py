"""Screen moves of the twin (a profile's ``[[screen_move]]``, sessions) and the screen-moved check
of a collection (``check_every``): known answers on the twin, a stop and its resume, CLI errors."""

import tomllib

import numpy as np
import pytest

from jaxcal.backends.open import BackendSpec
from jaxcal.backends.twin import default_profile, make_twin, random_profile
from jaxcal.backends.twin.moves import MOVE_SHIFT_CLIP_M
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.backends.twin.servos import TwinServos
from jaxcal.calib import journal as J
from jaxcal.calib.checks import CHECK_MM, ScreenMovedError
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.cli import main
from jaxcal.errors import InvalidValueError
from jaxcal.runs.collect import collect_spread
from jaxcal.runs.folder import RunFolder

#: the default profile's id (models/README.md): a profile without moves keeps it
DEFAULT_PROFILE_ID = "04cf3346c1a7"
N_TOUCHES = 4
#: the reference pixels auto mode picks on the default twin, given: no guessed workspace to compute
REFERENCE_PX = ((180.0, 900.0), (1060.0, 220.0), (1740.0, 900.0))
CHECKED = CalibrationConfig(check_every=2, reference_px=REFERENCE_PX)
#: no touch noise: two twins given the same commands then differ by the move alone (and rounding)
QUIET = default_profile().replace(screen={"touch_noise_px": 0.0})
#: no read-back noise: the check's descents repeat within 2.4 mm. With the earlier default
#: profile's noise (shoulder_z 0.31 deg) a descent after touching a far target landed up to 7.6 mm
#: from the reference in about a quarter of the checks of a 4-target spread, at 2-ms and 4-ms
#: steps alike (docs/twin_profile.md, "The time step"): whether this test's seed falls there is
#: luck
STEADY = default_profile().replace(joints={"readback_noise_rad": [0.0] * 6})
SHIFT_M = (0.005, -0.004)
YAW_RAD = 0.04


@pytest.fixture(scope="module")
def still(tmp_path_factory):
    """A small collection with checks on a steady twin, whose screen does not move."""
    out = tmp_path_factory.mktemp("still")
    profile = str(STEADY.save(out / "steady.toml"))
    twin = BackendSpec("twin", profile=profile)
    return out / "run", collect_spread(
        out / "run", twin, CHECKED, n_touches=N_TOUCHES, record=False
    )


def _records(out, kind):
    return [r["record"] for r in J.read_journal(RunFolder(out).journal)[0] if r.get("kind") == kind]


def _touch_moves(out) -> list[tuple[np.ndarray, np.ndarray]]:
    """(q_above, j_s) of every target touch in a run's journal (the two moves before its wait)."""
    io = [r for r in J.read_journal(RunFolder(out).journal)[0] if r.get("kind") == "io"]
    pairs = []
    for k, r in enumerate(io):
        if r["op"] == "wait" and r["args"]["timeout"] == CHECKED.touch_wait_s:
            moves = [np.array(m["args"]["q"]) for m in io[:k] if m["op"] == "move"]
            pairs.append((moves[-2], moves[-1]))
    return pairs


def _px(shift_m, pitch_mm) -> np.ndarray:
    """The pixels (2,) every touch moves by when the panel shifts by ``shift_m``."""
    return -np.asarray(shift_m) * 1e3 / pitch_mm


def _press_all(profile, pairs, session=1) -> np.ndarray:
    """The touches [px] (n, 2) a fresh twin gives for the touch moves ``pairs`` (NaN: none)."""
    arm, screen = make_twin(profile, session=session)

    def move(q, duration):  # stretched to the speed limits, as the procedure does
        need = float(np.max(np.abs(q - arm.read_joints()) / arm.max_speed)) * 1.05
        arm.move_to(q, max(duration, need))

    out = []
    for q_above, j_s in pairs:
        move(q_above, 2.0)
        screen.flush()
        move(j_s, 2.0)
        t = screen.wait_touch(0.5)
        move(q_above, 0.6)
        out.append([np.nan, np.nan] if t is None else [t.px, t.py])
    return np.array(out)


@pytest.fixture(scope="module")
def inner_pairs(still):
    """Touch moves of the still run whose touches lie well inside the panel (room to move)."""
    out, ds = still
    inside = np.all((ds.c_r > 80) & (ds.c_r < np.array([1840, 1000])), axis=1)
    pairs = [p for p, ok in zip(_touch_moves(out), inside, strict=True) if ok]
    assert len(pairs) >= 2
    return pairs


# -- the profile option ------------------------------------------------------------------------
def test_moves_round_trip_through_toml_and_the_default_profile_is_unchanged(tmp_path):
    assert default_profile().id == DEFAULT_PROFILE_ID
    assert "screen_move" not in default_profile().to_toml()
    assert default_profile().replace(screen_move=[]).id == DEFAULT_PROFILE_ID
    moves = [
        {"session": 3, "after_touches": 40, "shift_m": [0.005, 0.0]},
        {"session": 2, "shift_m": [0.02, -0.01], "yaw_rad": 0.03, "dz_m": 0.001},
    ]
    p = default_profile().replace(screen_move=moves)
    assert p.id != DEFAULT_PROFILE_ID
    back = TwinProfile.load(p.save(tmp_path / "moved.toml"))
    assert back.values == p.values and back.id == p.id
    assert "[[screen_move]]" in (tmp_path / "moved.toml").read_text()
    # they apply in session order; defaults filled in
    got = [(m.session, m.after_touches, m.shift_m, m.yaw_rad, m.dz_m) for m in back.screen_moves()]
    assert got == [(2, 0, (0.02, -0.01), 0.03, 0.001), (3, 40, (0.005, 0.0), 0.0, 0.0)]


@pytest.mark.parametrize(
    "entry, message",
    [
        ({"shift_m": [0.01, 0.0]}, "needs session"),
        ({"session": 2, "shift": [0.01, 0.0]}, "unknown keys"),
        ({"session": 0}, r"screen_move\[0\].session .* outside the valid range"),
        ({"session": 2, "shift_m": [0.4, 0.0]}, "outside the valid range"),
        ({"session": 2, "shift_m": [0.01]}, "list of 2 numbers"),
        ({"session": 2, "after_touches": 1.5}, "must be an integer"),
    ],
)
def test_wrong_moves_are_refused_naming_the_key(entry, message):
    with pytest.raises(InvalidValueError, match=message):
        TwinProfile.from_dict({"screen_move": [entry]})
    with pytest.raises(InvalidValueError, match="list of tables"):
        TwinProfile.from_dict({"screen_move": {"session": 2}})  # [screen_move], not [[...]]


def test_random_profiles_draw_a_move_only_when_asked():
    plain = random_profile(3, 1.0, base=default_profile())
    moved = random_profile(3, 1.0, base=default_profile(), move_session=2)
    assert plain.screen_moves() == () and len(moved.screen_moves()) == 1
    for section in ("joints", "servo", "geometry", "screen"):  # the rest is the same draw
        assert moved.values[section] == plain.values[section]
    (m,) = moved.screen_moves()
    assert m.session == 2 and m.after_touches == 0 and m.dz_m == 0.0
    assert 0 < np.abs(m.shift_m).max() <= MOVE_SHIFT_CLIP_M and m.yaw_rad != 0.0
    assert random_profile(3, 1.0, base=default_profile(), move_session=2) == moved
    # the shifts' scale: per axis 4 cm at severity 1, so the mean |shift| is about 5 cm = 200 px
    shifts = [random_profile(s, 1.0, move_session=2).screen_moves()[0].shift_m for s in range(40)]
    assert 0.035 < np.mean(np.linalg.norm(shifts, axis=1)) < 0.065


# -- the twin: known answers -------------------------------------------------------------------
def test_a_shift_moves_the_touches_by_shift_over_pitch_and_a_yaw_turns_them(inner_pairs):
    pitch_mm = QUIET.get("screen", "pixel_pitch_mm")
    base = _press_all(QUIET, inner_pairs)
    assert np.isfinite(base).all()
    shifted = _press_all(
        QUIET.replace(screen_move=[{"session": 1, "shift_m": list(SHIFT_M)}]), inner_pairs
    )
    # the panel slides under the finger: -d / pitch px (whole pixels: rounding within 1 px)
    assert np.abs(shifted - base - _px(SHIFT_M, pitch_mm)).max() <= 1.01
    turned = _press_all(
        QUIET.replace(screen_move=[{"session": 1, "yaw_rad": YAW_RAD}]), inner_pairs
    )
    centre = QUIET.get("screen", "resolution_px") / 2
    c, s = np.cos(YAW_RAD), np.sin(YAW_RAD)
    expected = centre + ((base - centre) * pitch_mm) @ np.array([[c, -s], [s, c]]).T / pitch_mm
    assert np.abs(turned - base).max() > 15  # a real turn, 2.3 deg
    np.testing.assert_allclose(turned, expected, atol=1.5)


def test_sessions_see_the_moves_of_their_own_and_earlier_sessions(inner_pairs):
    profile = QUIET.replace(
        screen_move=[
            {"session": 2, "shift_m": list(SHIFT_M)},
            {"session": 3, "after_touches": 2, "yaw_rad": YAW_RAD},  # a bump after 2 touches
        ]
    )
    unmoved = _press_all(QUIET, inner_pairs)
    s1, s2, s3 = (_press_all(profile, inner_pairs, session=s) for s in (1, 2, 3))
    np.testing.assert_array_equal(s1, unmoved)  # session 1: no move at all
    pitch_mm = QUIET.get("screen", "pixel_pitch_mm")
    assert np.abs(s2 - s1 - _px(SHIFT_M, pitch_mm)).max() <= 1.01
    np.testing.assert_array_equal(s3[:2], s2[:2])  # session 3 keeps session 2's move ...
    centre = QUIET.get("screen", "resolution_px") / 2
    c, s = np.cos(YAW_RAD), np.sin(YAW_RAD)
    turned = centre + ((s2[2:] - centre) * pitch_mm) @ np.array([[c, -s], [s, c]]).T / pitch_mm
    np.testing.assert_allclose(s3[2:], turned, atol=1.5)  # ... and turns after its 2nd touch
    assert TwinServos(profile, session=3).reality.session == 3  # the served twin's too
    with pytest.raises(InvalidValueError, match="session must be an integer >= 1"):
        make_twin(profile, session=0)


# -- the check during a collection -------------------------------------------------------------
def test_a_still_screen_passes_every_check_and_checks_stay_out_of_the_dataset(still):
    out, ds = still
    assert len(ds) == N_TOUCHES and set(ds.set) == {"spread"}  # the checks are no rows
    checks = ds.meta["checks"]
    assert [(c["role"], c["after_touch"]) for c in checks] == [
        ("reference", 0),
        ("check", 2),
        ("check", 4),
    ]
    assert not any(c["moved"] for c in checks)
    assert all(c["distance_mm"] < CHECK_MM for c in checks[1:])  # no false alarm
    assert len(_records(out, "check")) == 3 and len(_records(out, "touch")) == N_TOUCHES


def test_a_screen_moved_mid_run_stops_the_collection_and_resume_keeps_every_touch(still, tmp_path):
    still_out, still_ds = still
    recs = J.read_journal(RunFolder(still_out).journal)[0]
    first = next(i for i, r in enumerate(recs) if r.get("kind") == "touch")
    # the panel's touches up to the first target's (reference search, reference descent, and the
    # first target's own, whose wait comes before its touch record)
    upto = sum(1 for r in recs[:first] if r.get("op") == "wait" and r["result"] is not None)
    bump = {"session": 1, "after_touches": upto, "shift_m": [0.01, 0.0]}  # after target 1
    moved = STEADY.replace(screen_move=[bump]).save(tmp_path / "bumped.toml")
    out = tmp_path / "run"
    kw = dict(n_touches=N_TOUCHES, record=False)
    with pytest.raises(ScreenMovedError, match=r"check after touch 2 .* mm .*--resume") as err:
        collect_spread(out, BackendSpec("twin", profile=str(moved)), CHECKED, **kw)
    # 10 mm in the plane, give or take the steady twin's 2.4 mm repeatability
    assert 7.5 < err.value.distance_mm < 12.5 and err.value.last_ok == 0
    assert "jaxcal relocate" in str(err.value)
    touches = _records(out, "touch")
    assert len(touches) == 2  # nothing lost: every touch before the stop is in the journal
    c_r = np.array([t["c_r"] for t in touches])
    np.testing.assert_array_equal(c_r[0], still_ds.c_r[0])  # the same twin until the bump
    pitch_x = STEADY.get("screen", "pixel_pitch_mm")[0]
    assert np.abs(c_r[1] - still_ds.c_r[1] - [-10 / pitch_x, 0]).max() <= 2
    assert [c["moved"] for c in _records(out, "check")] == [False, True]

    ds = collect_spread(out, resume=True, **kw)  # goes on: the reference is taken again
    assert len(ds) == N_TOUCHES and len(_records(out, "touch")) == N_TOUCHES
    np.testing.assert_array_equal(ds.c_r[:2], c_r)  # the touches before the stop, kept as such
    roles = [(c["role"], c["after_touch"], c["moved"]) for c in ds.meta["checks"]]
    assert roles == [
        ("reference", 0, False),
        ("check", 2, True),
        ("rebase", 2, False),
        ("check", 4, False),
    ]
    assert ds.meta["checks"][-1]["distance_mm"] < CHECK_MM  # the new reference holds
    assert len(_records(out, "check")) == 4


# -- the command line --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, message",
    [
        (["--check-every", "-1"], "check_every must be >= 0"),
        (["--check-mm", "0"], "check_mm must be > 0"),
        (["--session", "0"], "session must be an integer >= 1"),
        (["--backend", "dynamixel", "--session", "2"], "only the twin backend has sessions"),
    ],
)
def test_calibrate_refuses_wrong_check_and_session_options(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    assert main(["calibrate", "--out", str(out), *args]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # refused before the run folder is made


def test_twin_profile_cli_draws_a_move_for_a_session(tmp_path, capsys):
    path = tmp_path / "p.toml"
    assert main(["twin", "profile", "--move-session", "0", "-o", str(path)]) == 2
    assert "session must be an integer >= 1" in capsys.readouterr().err
    assert main(["twin", "profile", "--seed", "2", "--move-session", "2", "-o", str(path)]) == 0
    (move,) = tomllib.loads(path.read_text())["screen_move"]
    assert move["session"] == 2 and TwinProfile.load(path).screen_moves()[0].session == 2

"""Step 2's search for the reference points (issue 11): random twins whose screen is not where
the guess says, the whole procedure on one of them, a search killed midway and resumed, the
message when no glass answers, and the plane estimate the later points aim with."""

import re

import numpy as np
import pytest

import jaxcal
from jaxcal.backends.base import Touchscreen
from jaxcal.backends.open import BackendSpec
from jaxcal.backends.twin import default_profile, make_twin, random_profile
from jaxcal.calib import journal as J
from jaxcal.calib.procedure import Calibration, CalibrationConfig
from jaxcal.calib.search import Attempt
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.errors import HardwareError, InvalidValueError
from jaxcal.geometry.screen import ScreenFrame, estimate_frame
from jaxcal.models.m1 import M1
from jaxcal.robot.nominal_scene import nominal_screen_frame
from jaxcal.runs.collect import calibrate

#: profiles (seed, severity, drawn around the default), the search stage each one needs, the
#: most the located plane may tilt [deg] and the procedure's IK; the first two stopped with "no
#: touch at reference point 1" before the search (as did seed 3 at severity 1.5, which the resume
#: and whole-procedure tests below run). The plane is located in the nominal kinematics, which
#: the profiles' joint offsets deform: it tilts by 2.1, 12.2 and 8.1 deg (measured; the twins'
#: panels by 1.3, 0.6 and 4.5 deg), so each bound is its figure +30 %, rounded up to a degree.
#: Seeds 25 and 8 need the "deep" stage only in the earlier solver's postures, which their
#: reference points are reached in here ("posture+starts": where the continuous posture's family
#: does not reach, at seed 25's corner 6 cm under the guessed plane, its search fails)
HARD = [
    (1, 2.0, "inward", 3.0, "posture"),  # point 1 on the bezel: blocked without a touch
    (25, 2.0, "deep", 16.0, "posture+starts"),  # point 1 off the glass, 6 cm below the guess
    (8, 2.0, "deep", 11.0, "posture+starts"),  # point 2 4 cm above point 1's plane
]


class _Killed(BaseException):
    """Stands for the process dying: nothing catches it."""


class _DeadScreen(Touchscreen):
    """A touchscreen that is off: the twin's glass is there, nothing is reported."""

    def __init__(self, screen):
        self._screen, self.resolution_px, self.size_mm = screen, screen.resolution_px, None

    def wait_touch(self, timeout):
        self._screen.wait_touch(timeout)  # the time passes as on the live screen
        self._screen.flush()
        return None

    def flush(self):
        self._screen.flush()


def _profile(seed, severity):
    return random_profile(seed, severity, base=default_profile())


def _calibration(tmp_path, profile, config=None, screen_wrap=None, name="j.jsonl"):
    arm, screen = make_twin(profile)
    journal = J.Journal(tmp_path / name)
    io = J.JournaledIO(arm, screen_wrap(screen) if screen_wrap else screen, journal, True)
    cfg = config or CalibrationConfig()
    return Calibration(io, jaxcal.load_nico(), cfg, {}, nominal_screen_frame()), journal


def _attempts(path):
    return [r for r in J.read_journal(path)[0] if r.get("kind") == "reference_attempt"]


def _commanded_heights(path, fk) -> np.ndarray:
    """Heights [m] above the guessed plane of the fingertip at every commanded goal."""
    q = np.array([r["args"]["q"] for r in J.read_journal(path)[0] if r.get("op") == "move"])
    return nominal_screen_frame().height_above(np.asarray(fk.position(q)))


def _triangle_area(px) -> float:
    (x1, y1), (x2, y2) = np.asarray(px[1:], float) - np.asarray(px[0], float)
    return 0.5 * abs(x1 * y2 - x2 * y1)


def _check_located(cal, frame, journal_path, stage, profile, tilt_max_deg):
    """The search went through ``stage``, touched each reference point once, kept them spread
    and the finger within its bound; the located screen lies flat (within ``tilt_max_deg``) and
    has about the pixel pitch of ``profile``'s panel."""
    attempts = _attempts(journal_path)
    assert stage in {a["stage"] for a in attempts}, attempts  # the search was needed
    touched = [a["point"] for a in attempts if a["outcome"] == "touch" and a["stage"] != "refine"]
    assert touched == [0, 1, 2]
    screen = [r for r in J.read_journal(journal_path)[0] if r.get("kind") == "screen"][0]
    px = np.array(screen["reference_px"])
    # the points stay spread (inward steps go at most 60 % of the way to the centre) and the
    # located plane lies flat (see HARD), its pitch near the twin's panel's: the joint offsets
    # stretch px_y by 7.5-22 % and px_x by 0.8-7.1 % (measured on the four profiles here), so
    # px_y within 30 % and px_x within 10 % (the largest stretches +35-40 %)
    assert _triangle_area(px) > 0.3 * _triangle_area(cal.reference_pixels())
    tilt_deg = np.degrees(np.arccos(frame.normal[2]))
    assert tilt_deg < tilt_max_deg, (tilt_deg, tilt_max_deg)
    stretch = frame.pitch_mm / profile.get("screen", "pixel_pitch_mm") - 1
    assert np.all(np.abs(stretch) < [0.1, 0.3]), stretch
    # never more than search_max_m below the guessed plane (IK reaches its goals to 0.5 mm, and
    # heights count along the estimated plane's normal)
    assert _commanded_heights(journal_path, cal.fk).min() > -cal.cfg.search_max_m - 1e-3


@pytest.mark.parametrize(("seed", "severity", "stage", "tilt_max_deg", "ik"), HARD)
def test_search_finds_the_reference_points_where_the_plain_descent_did_not(
    tmp_path, seed, severity, stage, tilt_max_deg, ik
):
    profile = _profile(seed, severity)
    cal, journal = _calibration(tmp_path, profile, CalibrationConfig(ik=ik))
    frame = cal.locate()
    journal.close()
    _check_located(cal, frame, journal.path, stage, profile, tilt_max_deg)


def test_whole_procedure_on_a_profile_step_1_could_not_locate(tmp_path):
    """Seed 3 at severity 1.5 (the issue's example) through steps 1-5, in a small run."""
    small = CalibrationConfig(
        grid_shape=(2, 3), line_counts=(3, 0, 0, 0, 0, 0, 0), random_per_quadrant=1
    )
    path = _profile(3, 1.5).save(tmp_path / "p.toml")
    result = calibrate(
        tmp_path / "run",
        BackendSpec("twin", profile=str(path)),
        small,
        target_map=M1.from_calibration,
        record=False,
    )
    ds = result.dataset
    assert len(ds) == 13 and ds.touched.mean() >= 0.75
    assert CalibrationDataset.load(tmp_path / "run" / "dataset.parquet").equals(ds)
    err_px = np.linalg.norm(ds.c_r - ds.target_px, axis=1)[ds.touched]
    assert np.all(err_px < 150)  # centimetres off at most, as on the default twin


def test_a_search_killed_midway_resumes_exactly(tmp_path, monkeypatch):
    """Killed inside the inward descents of point 1 (profile seed 3, severity 1.5), the
    resumed run re-enacts the search from its journal and locates the same screen."""
    profile = _profile(3, 1.5)
    ref_cal, ref_journal = _calibration(tmp_path, profile, name="ref.jsonl")
    ref_frame = ref_cal.locate()
    ref_journal.close()
    # a point is off the glass; the plane tilts by 3.6 deg (the twin's panel: 1.6): +30 %
    _check_located(ref_cal, ref_frame, ref_journal.path, "inward", profile, 5.0)
    records = J.read_journal(ref_journal.path)[0]
    attempts = [k for k, r in enumerate(records) if r.get("kind") == "reference_attempt"]
    inward = next(k for k in attempts if records[k]["stage"] == "inward")
    before = attempts[attempts.index(inward) - 1]  # the attempt the inward descent follows
    kill_at = (before + inward) // 2  # inside the first inward descent
    assert records[kill_at]["kind"] == "io"
    real = J.Journal.append
    count = {"n": 0}

    def append(self, record, durable=False):
        if count["n"] == kill_at:
            raise _Killed
        count["n"] += 1
        return real(self, record, durable)

    with monkeypatch.context() as mp:
        mp.setattr(J.Journal, "append", append)
        cal, journal = _calibration(tmp_path, profile, name="run.jsonl")
        with pytest.raises(_Killed):
            cal.locate()
        journal.close()
    cal, journal = _calibration(tmp_path, profile, name="run.jsonl")  # a fresh twin, resumed
    frame = cal.locate()
    journal.close()
    np.testing.assert_array_equal(frame.matrix, ref_frame.matrix)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "seq"} for r in rs]  # noqa: E731
    assert strip(J.read_journal(journal.path)[0]) == strip(records)


def test_no_glass_answering_gives_up_with_what_was_tried_in_plain_numbers(tmp_path):
    cfg = CalibrationConfig(search_max_m=0.06, search_inward_px=200.0)
    cal, journal = _calibration(tmp_path, default_profile(), cfg, screen_wrap=_DeadScreen)
    with pytest.raises(HardwareError) as info:
        cal.locate()
    journal.close()
    msg = str(info.value)
    attempts = _attempts(journal.path)
    assert attempts and all(a["point"] == 0 for a in attempts)
    assert "np." not in msg and "float64" not in msg
    x, y = (round(v) for v in cal.reference_pixels()[0])
    assert msg.startswith(f"no touch at reference point 1 (pixel ({x}, {y})) after ")
    assert f"after {len(attempts)} descents" in msg
    # every attempt is listed: its pixel, heights [mm above the guessed plane] and outcome
    listed = re.findall(r"pixel \((\d+), (\d+)\) ([+-]\d+) to ([+-]\d+): blocked at ([+-]\d+)", msg)
    assert len(listed) == len(attempts)
    for a, (x, y, top, _, at) in zip(attempts, listed):
        assert (int(x), int(y)) == tuple(round(v) for v in a["px"])
        assert int(top) == round(a["top_mm"]) and int(at) == round(a["at_mm"])
    assert {a["stage"] for a in attempts} == {"plain", "inward", "wide"}
    assert "a screen that is off" in msg and "60 mm above and below" in msg
    assert "jaxcal calibrate --ik posture+starts" in msg  # the default IK: what else to try
    # the glass holds the finger up: each descent stops within a few mm of where it met it
    assert _commanded_heights(journal.path, cal.fk).min() > -cfg.search_max_m - 5e-4
    assert max(a["top_mm"] - a["at_mm"] for a in attempts) < 80


def test_estimate_frame_aims_the_later_points_at_the_screen_found_so_far():
    guess = nominal_screen_frame()
    c, s = np.cos(0.2), np.sin(0.2)
    turn = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    tilt = np.array([[1, 0, 0], [0, np.cos(0.03), -np.sin(0.03)], [0, np.sin(0.03), np.cos(0.03)]])
    R = tilt @ turn
    true = ScreenFrame(
        R @ guess.origin + np.array([0.03, -0.04, 0.05]),
        R @ guess.u * 1.06,
        R @ guess.v * 1.06,
        guess.resolution_px,
    )
    px = np.array([[180.0, 900.0], [1060.0, 220.0], [1740.0, 900.0]])
    assert estimate_frame(guess, [], []) is guess
    one = estimate_frame(guess, px[:1], true.to_sim(px[:1]))
    np.testing.assert_allclose(one.to_sim(px[0]), true.to_sim(px[0]), atol=1e-12)
    two = estimate_frame(guess, px[:2], true.to_sim(px[:2]))
    np.testing.assert_allclose(two.to_sim(px[:2]), true.to_sim(px[:2]), atol=1e-12)
    miss = [np.linalg.norm(f.to_sim(px[2]) - true.to_sim(px[2])) for f in (guess, one, two)]
    assert miss[0] > 0.05 and miss[2] < 0.5 * miss[1] and miss[2] < 0.03


def test_attempts_read_in_plain_numbers_and_settings_are_checked():
    a = Attempt(0, "deep", (289.04, 849.7), -40.0, -58.0, "touch", -58.0)
    assert a.describe() == "pixel (289, 850) -40 to -58: touch at -58"
    b = Attempt(1, "plain", (1060.0, 220.0), 46.7, 46.7, "above")
    assert b.describe().startswith("pixel (1060, 220) +47 to +47: touched on the way down")
    with pytest.raises(InvalidValueError, match="search_max_m must be >= search_m"):
        CalibrationConfig(search_max_m=0.02)
    with pytest.raises(InvalidValueError, match="search_block_m must be > 0"):
        CalibrationConfig(search_block_m=0)

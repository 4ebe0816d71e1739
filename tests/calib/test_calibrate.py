"""The calibration procedure on the twin, end to end: run folder, dataset, recording, and the
kill/resume guarantee (an interrupted run resumed equals an uninterrupted one)."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

import jaxcal
from jaxcal.backends.open import BackendSpec
from jaxcal.calib import journal as J
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.errors import InvalidValueError
from jaxcal.models.m1 import M1
from jaxcal.robot import load_robot
from jaxcal.runs.collect import calibrate

SMALL = CalibrationConfig(
    grid_shape=(2, 3), line_counts=(3, 0, 0, 0, 0, 0, 0), random_per_quadrant=1
)
N_SMALL = 6 + 3 + 4


class _Killed(BaseException):
    """Stands for the process dying: nothing catches it."""


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    result = calibrate(out, "twin", SMALL, target_map=M1.from_calibration)
    return out, result


def test_run_folder_holds_config_journal_dataset_recording_summary(reference):
    out, result = reference
    for name in (
        "run.json",
        "journal.jsonl",
        "dataset.parquet",
        "dataset.json",
        "recording.rrd",
        "summary.json",
    ):
        assert (out / name).is_file(), name
    ds = CalibrationDataset.load(out / "dataset.parquet")
    assert ds.equals(result.dataset)
    assert len(ds) == N_SMALL and set(ds.set) == {
        "grid",
        "line_diagonal_1",
        "random_Q1",
        "random_Q2",
        "random_Q3",
        "random_Q4",
    }
    # a 2 x 3 height grid extrapolates (clamped) to the random targets outside it: a miss there is
    # recorded as one (no touch pixel, joints read back), not dropped
    assert set(ds.status) <= {"touch", "miss"} and ds.touched.mean() >= 0.75
    miss = ds.status == "miss"
    assert np.isnan(ds.c_r[miss]).all() and np.isfinite(ds.j_r[miss]).all()
    m = ds.meta
    assert m["backend"] == "twin" and len(m["mjcf_sha256"]) == 64 and m["twin_profile_id"]
    assert m["robot_name"] == "nico-right" and m["robot_sha256"] == load_robot("nico-right").sha256
    assert m["resolution_px"] == [1920, 1080] and m["software_version"]
    assert len(m["heights"]["xs_m"]) == 2 and len(m["heights"]["ys_m"]) == 3
    # the records are what the procedure did: J_S solves C_S, and the touch is near the target
    import jaxcal

    fk = jaxcal.ForwardKinematics(jaxcal.load_nico())
    np.testing.assert_allclose(np.asarray(fk.position(ds.j_s)), ds.c_s, atol=1e-4)
    # (IK accepts a target within the workspace's tolerance: a grid node on the reach limit is
    # reached to 0.1 mm; the others converge)
    assert np.all(ds.ik_residual_m < 5e-4) and np.median(ds.ik_residual_m) < 2e-5
    # M1 aims mm off, like the paper's (the twin's M1 at 2 s: 4.3 +- 2.3 mm over 250 touches,
    # BENCHMARKS.md). This run (a 2 x 3 grid, 13 touches, seed 0) measures 7.3-73.9 px (one touch
    # beyond 40 px: the twin's read-back noise moves a touch by millimetres now and then), mean
    # 27.6 px, 90 % within 39.4 px; with a 2-ms step 13.7-42.5 px, mean 23.0. Bounds: the 90th
    # percentile and the mean of the 2-ms run +50 % (twice as far off fails), and the mean over
    # half of its (a target map that knew the twin's truth would be off by its noise and
    # repeatability, about 1 mm)
    err_px = np.linalg.norm(ds.c_r - ds.target_px, axis=1)[ds.touched]
    assert np.percentile(err_px, 90) < 64 and 11 < np.mean(err_px) < 35, err_px
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_touches"] == N_SMALL and summary["misses"] == miss.sum()
    assert 3 < summary["m1_error_mm"]["mean"] < 8.8, summary["m1_error_mm"]


def test_the_touches_aim_with_the_callers_target_map(reference, tmp_path):
    """The procedure aims every touch with the target map its caller passed (here M1 built
    from the located screen and grid); a resume must use the same one."""
    out, result = reference
    ds = result.dataset
    model = M1.from_calibration(result.screen, result.heights)
    np.testing.assert_allclose(ds.c_s, np.asarray(model(ds.target_px)), rtol=0, atol=1e-12)
    assert json.loads((out / "run.json").read_text())["task"]["target_map"].endswith(
        "M1.from_calibration"
    )
    with pytest.raises(InvalidValueError, match="resume it with that one"):
        calibrate(out, resume=True, target_map=lambda screen, heights: model)
    with pytest.raises(InvalidValueError, match="calibrate needs target_map"):
        calibrate(tmp_path / "none", "twin", SMALL, target_map=None)
    assert not (tmp_path / "none").exists()


def test_goals_stay_inside_the_arms_limits_and_the_finger_comes_from_above(reference):
    out, _ = reference
    from jaxcal.backends.twin import make_twin

    arm, _ = make_twin()
    records, _ = J.read_journal(out / "journal.jsonl")
    moves = [r for r in records if r.get("op") == "move"]
    assert len(moves) > 50
    q = np.array([m["args"]["q"] for m in moves])
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
    import jaxcal

    fk = jaxcal.ForwardKinematics(jaxcal.load_nico())
    p = np.asarray(fk.position(q))
    # every touch move (the move before the touch loop's wait) comes from a pose above it
    seq = [r for r in records if r.get("kind") == "io"]
    n_touch_moves = 0
    for k, r in enumerate(seq[:-1]):
        nxt = seq[k + 1]
        if (
            r["op"] == "move"
            and nxt["op"] == "wait"
            and nxt["args"]["timeout"] == SMALL.touch_wait_s
        ):
            prev = [s for s in seq[:k] if s["op"] == "move"][-1]
            z_prev = np.asarray(fk.position(np.array(prev["args"]["q"])))[2]
            assert z_prev > np.asarray(fk.position(np.array(r["args"]["q"])))[2] + 0.01
            n_touch_moves += 1
    assert n_touch_moves == N_SMALL
    assert p[:, 2].min() > 0.05


def _killing_append(after: int, torn: bool):
    real = J.Journal.append
    count = {"n": 0}

    def append(self, record, durable=False):
        if count["n"] == after:
            if torn:
                self._f.write(json.dumps(record)[:7])
                self._f.flush()
            raise _Killed
        count["n"] += 1
        return real(self, record, durable)

    return append


def test_killed_at_random_points_and_resumed_equals_the_uninterrupted_run(
    reference, tmp_path, monkeypatch
):
    ref_out, ref = reference
    kinds = [r.get("kind") for r in J.read_journal(ref_out / "journal.jsonl")[0]]
    touch_at = [k for k, kind in enumerate(kinds) if kind == "touch"]
    rng = np.random.default_rng(7)
    # Each trial re-runs the whole procedure (about 20 s of twin physics), so two kill points,
    # one per way a resume differs: killed cleanly while the screen is still being located (the
    # resume replays the search's I/O and rebuilds every later step), and killed while writing a
    # touch record, its line torn (the durable record that must be neither lost nor repeated).
    # test_cli_calibrate_killed_with_sigkill_resumes kills a run in its touch phase too.
    points = [
        (int(rng.integers(1, kinds.index("screen"))), False),
        (int(rng.choice(touch_at[1:-1])), True),
    ]
    for trial, (k, torn) in enumerate(points):
        out = tmp_path / f"trial{trial}"
        with monkeypatch.context() as mp:
            mp.setattr(J.Journal, "append", _killing_append(k, torn=torn))
            with pytest.raises(_Killed):
                calibrate(out, "twin", SMALL, target_map=M1.from_calibration)
        touches_before = len(
            [r for r in J.read_journal(out / "journal.jsonl")[0] if r.get("kind") == "touch"]
        )
        resumed = calibrate(out, resume=True, target_map=M1.from_calibration)
        assert resumed.dataset.equals(ref.dataset), f"trial {trial}: killed at record {k}"
        touches = [r for r in J.read_journal(out / "journal.jsonl")[0] if r.get("kind") == "touch"]
        assert len(touches) == N_SMALL, "a touch was repeated or lost"
        assert touches_before <= N_SMALL


def test_resume_refuses_a_journal_of_another_twin(reference, tmp_path, monkeypatch):
    out = tmp_path / "run"
    with monkeypatch.context() as mp:
        mp.setattr(J.Journal, "append", _killing_append(40, torn=False))
        with pytest.raises(_Killed):
            calibrate(out, "twin", SMALL, target_map=M1.from_calibration)
    run = json.loads((out / "run.json").read_text())
    run["backend"]["seed"] = 12345  # another twin noise seed: the re-enactment must notice
    (out / "run.json").write_text(json.dumps(run))
    with pytest.raises(J.JournalError, match="journal"):
        calibrate(out, resume=True, target_map=M1.from_calibration)
    with pytest.raises(Exception, match="--resume"):
        calibrate(out, "twin", SMALL, target_map=M1.from_calibration)


def test_resume_refuses_a_run_of_another_robot_naming_both(reference, tmp_path):
    """The journal records the robot description (name and files' hash): a run started with
    another one (here: its header edited as if the description had changed) is not resumed."""
    ref_out, _ = reference
    out = tmp_path / "run"
    shutil.copytree(ref_out, out)
    lines = (out / "journal.jsonl").read_text().splitlines(keepends=True)
    start = json.loads(lines[0])
    start["meta"].update(robot_name="my-arm", robot_sha256="c" * 64)
    (out / "journal.jsonl").write_text(json.dumps(start) + "\n" + "".join(lines[1:]))
    with pytest.raises(J.JournalError) as err:
        calibrate(out, resume=True, target_map=M1.from_calibration)
    msg = str(err.value)
    assert "robot_name: 'my-arm' in the run, 'nico-right' now" in msg
    assert "resume with the robot that started the run" in msg


def test_journal_drops_a_torn_tail_and_refuses_corruption_before_it(tmp_path):
    p = tmp_path / "j.jsonl"
    p.write_text('{"kind": "start"}\n{"kind": "io", "op": "read"}\n{"kind": "to')
    records, good = J.read_journal(p)
    assert [r["kind"] for r in records] == ["start", "io"] and good == p.read_bytes().rfind(
        b"\n"
    ) + 1
    j = J.Journal(p)
    j.append({"kind": "touch"})
    j.close()
    assert [r["kind"] for r in J.read_journal(p)[0]] == ["start", "io", "touch"]
    p.write_text('{"kind": "start"}\n{"kind": \n{"kind": "io"}\n')
    with pytest.raises(J.JournalError, match="corrupt"):
        J.read_journal(p)


def test_recording_holds_the_steps_and_values(reference):
    from jaxcal.recording.read import read_recording

    out, result = reference
    got = read_recording(out / "recording.rrd")
    found = got["entities"]
    assert got["id"].startswith("calibrate-") and "/" not in got["id"]  # no path as the id
    for entity in (
        "/world/screen/plane",
        "/world/screen/axes",
        "/world/reference",
        "/world/heights",
        "/px/workspace",
        "/px/collection/targets",
        "/world/arm/right_palm",
        "/world/arm/right_palm/mesh",
        "/px/collection/touch",
        "/world/collection/error",
        "/errors/collection",
        "/px/collection/all/errors",
        "/world/collection/all/touches",
    ):
        assert entity in found, entity
    for entity, columns in found.items():  # nothing empty
        assert any(v for k, v in columns.items() if ":" in k), entity
    ds = result.dataset
    errs = np.array([v[0] for v in found["/errors/collection"]["Scalars:scalars"]])
    frame = result.screen
    hit = ds.touched
    expect = np.linalg.norm(frame.to_sim(ds.c_r) - frame.to_sim(ds.target_px), axis=1)[hit] * 1e3
    np.testing.assert_allclose(np.sort(errs), np.sort(expect), rtol=1e-5)
    touches = np.array([v[0] for v in found["/px/collection/touch"]["Points2D:positions"]])
    np.testing.assert_allclose(np.sort(touches[:, 0]), np.sort(ds.c_r[hit, 0]), rtol=1e-6)
    every = np.array(found["/px/collection/all/touches"]["Points2D:positions"][0])
    np.testing.assert_allclose(np.sort(every[:, 0]), np.sort(ds.c_r[hit, 0]), rtol=1e-6)
    misses = [v[0] for v in found.get("/px/collection/miss", {}).get("Points2D:positions", [])]
    assert len(misses) == (~hit).sum()
    heights = np.array(found["/world/heights"]["Mesh3D:vertex_positions"][0])
    np.testing.assert_allclose(heights[:, 2], result.heights.z.ravel(), rtol=1e-6)
    # one posed arm per touch: the palm where the model's kinematics put it at the read-back
    palm = found["/world/arm/right_palm"]
    assert len(palm["Transform3D:translation"]) == len(palm["@touch"]) == N_SMALL
    robot = jaxcal.load_nico()
    data = mujoco.MjData(robot.mj_model)
    for step, xyz in zip(palm["@touch"], palm["Transform3D:translation"]):
        data.qpos[robot.qpos_adr] = ds.j_r[step]
        mujoco.mj_kinematics(robot.mj_model, data)
        np.testing.assert_allclose(xyz[0], data.body("right_palm").xpos, atol=1e-6)
    goal_minus_read = np.degrees(ds.j_s - ds.j_r)
    elbow = np.array([v[0] for v in found["/joints/collection/r_elbow_y"]["Scalars:scalars"]])
    col = list(jaxcal.load_nico().joint_names).index("r_elbow_y")
    np.testing.assert_allclose(elbow, goal_minus_read[:, col], rtol=1e-6, atol=1e-9)


@pytest.mark.slow
def test_cli_calibrate_killed_with_sigkill_resumes(reference, tmp_path):
    _, ref = reference
    out = tmp_path / "cli"
    args = [
        sys.executable,
        "-m",
        "jaxcal.cli",
        "calibrate",
        "--backend",
        "twin",
        "--out",
        str(out),
        "--grid",
        "2",
        "3",
        "--lines",
        "3",
        "0",
        "0",
        "0",
        "0",
        "0",
        "0",
        "--random-per-quadrant",
        "1",
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    log = tmp_path / "stderr.txt"
    journal = out / "journal.jsonl"
    with (
        open(log, "wb") as err,
        subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=err) as proc,
    ):
        deadline = time.time() + 300
        while time.time() < deadline and proc.poll() is None:
            if journal.exists() and journal.read_bytes().count(b'"kind": "touch"') >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, log.read_text()[-2000:]
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    done = subprocess.run(args + ["--resume"], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "13 touches" in done.stdout
    assert CalibrationDataset.load(out / "dataset.parquet").equals(ref.dataset)


def test_bad_settings_are_refused_with_the_valid_choices(tmp_path):
    with pytest.raises(Exception, match="valid choices: \\['auto', 'teach'\\]"):
        CalibrationConfig(reference="manual")
    with pytest.raises(Exception, match="duration_s must be > 0"):
        CalibrationConfig(duration_s=0)
    with pytest.raises(Exception, match="valid choices: \\['twin', 'dynamixel'\\]"):
        calibrate(tmp_path / "x", "pybullet", target_map=M1.from_calibration)
    with pytest.raises(Exception, match="unknown calibration settings"):
        CalibrationConfig.from_dict({"durations": 2})
    with pytest.raises(Exception, match="holds no run"):
        calibrate(tmp_path / "empty", resume=True, target_map=M1.from_calibration)
    assert Path(tmp_path / "x").exists() is False


def test_teach_mode_locates_the_screen_from_points_the_user_touches(tmp_path):
    """On hardware the user guides the finger; here a scripted "hand" puts the twin's finger on
    three points (test-only access to the twin's physics) and the procedure locates the screen
    from the touches and read-backs."""
    import jaxcal
    from jaxcal.backends.twin import make_twin
    from jaxcal.calib.journal import Journal, JournaledIO
    from jaxcal.calib.procedure import Calibration
    from jaxcal.geometry import workspace as W
    from jaxcal.robot.nominal_scene import nominal_screen_frame

    arm, screen = make_twin()
    reality = arm._reality
    robot = jaxcal.load_nico()
    cfg = CalibrationConfig(reference="teach", n_reference=3)
    journal = Journal(tmp_path / "j.jsonl")
    io = JournaledIO(arm, screen, journal, reenact=True)
    prompts, lifts = [], []
    guess = nominal_screen_frame()
    cal = Calibration(io, robot, cfg, {}, confirm=lambda p: hand(p))
    # where the user would go: three far-apart points the finger alone can reach
    spots = guess.to_sim(W.largest_triangle(cal.workspace(guess, 0.03), 150))

    def hand(prompt):
        prompts.append(prompt)
        k = len(prompts) - 1
        up, down = cal.reach.solve(spots[k] + np.array([[0, 0, 0.06], [0, 0, -0.01]]))[0]
        reality.set_torque(True)  # the hand holds the arm: here the servos stand in for it
        # lift off the last point, over to this one, down pressing 1 cm past the guessed surface
        for q in [*lifts, up, down]:
            reality.move(q, np.abs(q - reality.setpoint) / 2.0, 2.0)
        lifts[:] = [up]

    frame = cal.locate()
    assert len(prompts) == 3 and "reference point 1/3" in prompts[0]
    # the located map has about the twin screen's pixel pitch and lies flat like it, in the
    # simulator's nominal kinematics: the twin's joint offsets stretch px_y by 19 % (seeds 0, 1,
    # 2: 19.2, 19.2, 19.4 %) and px_x hardly (0.4, 0.7, 0.9 %); bounds: px_x 2 %, px_y 25 %
    # (the stretch +30 %)
    stretch = frame.pitch_mm / (reality.pitch_m * 1e3) - 1
    assert np.all(np.abs(stretch) < [0.02, 0.25]), stretch
    # the joints are read with the finger pressed on the glass (the hand aims 1 cm below the
    # guessed surface, which lies below the default twin's: the glass holds the arm up), the
    # pixels at first contact, with shoulder_z's read-back noise on three points: the map is
    # skewed by a few degrees (seed 0: 5.3; seeds 1, 2: 3.6, 4.6; without that noise 4.4;
    # an automatic location, read at first contact: 1-2) and tilted (seeds 0, 1, 2: 5.5, 5.3,
    # 5.3 deg; the twin's panel: 1.1 deg); bounds: the seed's figures +50 %
    tilt_deg = np.degrees(np.arccos(abs(frame.normal[2])))
    assert tilt_deg < 8.0 and abs(frame.skew_deg) < 8.0, (tilt_deg, frame.skew_deg)
    # touches paired with the wrong points' joints mirror an axis (or skew it by 15-30 degrees)
    assert np.dot(frame.u, guess.u) > 0 and np.dot(frame.v, guess.v) > 0
    assert np.all(frame.residual_mm < 1e-6)  # three points: an exact fit
    with pytest.raises(Exception, match="needs a confirm"):
        Calibration(io, robot, cfg, {})
    journal.close()


def test_ik_on_the_glass_keeps_the_finger_lowest(tmp_path):
    """Where position-only IK puts the palm on the glass before the finger (targets in front of
    the robot, near it), the earlier IK (``ik="starts"``) solves again from finger-down
    postures: every solution reaches its target with the palm and wrist above the finger pad,
    and a solution that was already finger-down is kept as it was."""
    import jaxcal
    from jaxcal.backends.twin import make_twin
    from jaxcal.calib.journal import Journal, JournaledIO
    from jaxcal.calib.procedure import Calibration
    from jaxcal.kinematics.reach import WORKSPACE_TOL_M, hand_clearance
    from jaxcal.robot.nominal_scene import nominal_screen_frame

    arm, screen = make_twin()
    robot = jaxcal.load_nico()
    guess = nominal_screen_frame()
    journal = Journal(tmp_path / "j.jsonl")
    io = JournaledIO(arm, screen, journal, reenact=True)
    cal = Calibration(io, robot, CalibrationConfig(ik="starts"), {}, guess)
    z = guess.to_sim(np.array([[960.0, 540.0]]))[0, 2]
    points = np.array([[x, y, z] for x in np.arange(0.26, 0.40, 0.02) for y in (-0.05, 0.0)])
    q_plain, _ = cal.reach.solve(points)
    q, res = cal.reach.solve_glass(points)
    low = cal.reach.min_clearance_m  # the robot's, as the config leaves it None
    plain_ok = hand_clearance(robot, q_plain, *cal.reach.hand) >= low
    assert not plain_ok.all()  # the case exists here (else this test shows nothing)
    assert np.all(hand_clearance(robot, q, *cal.reach.hand) >= low)
    assert np.all(res < WORKSPACE_TOL_M)
    tips = np.asarray(jaxcal.ForwardKinematics(robot).position(q))
    np.testing.assert_allclose(tips, points, atol=WORKSPACE_TOL_M)
    np.testing.assert_array_equal(q[plain_ok], q_plain[plain_ok])
    journal.close()
    arm.close()


def test_a_goal_too_deep_under_the_located_screen_is_refused_before_it_is_sent(tmp_path):
    """Once the screen is located, a goal whose fingertip would go more than ``max_depth_m``
    under its plane (say a model's target far below the glass) is refused with LimitError, and
    neither the arm nor the journal sees it; a touch aimed there is a miss, and the run goes on;
    goals as deep as the descents go are allowed."""
    import jaxcal
    from jaxcal.backends.twin import make_twin
    from jaxcal.calib.journal import Journal, JournaledIO
    from jaxcal.calib.procedure import Calibration
    from jaxcal.errors import LimitError
    from jaxcal.robot.nominal_scene import nominal_screen_frame

    arm, screen = make_twin()
    robot = jaxcal.load_nico()
    frame = nominal_screen_frame()
    journal = Journal(tmp_path / "j.jsonl")
    io = JournaledIO(arm, screen, journal, reenact=True)
    cfg = CalibrationConfig()
    cal = Calibration(io, robot, cfg, {}, frame)
    on_glass = frame.to_sim(np.array([[960.0, 540.0]]))[0]
    depths = np.array([0.0, cfg.max_press_m, cfg.max_depth_m + 0.005, 0.06])
    q, res = cal.reach.solve(on_glass - depths[:, None] * frame.normal)
    assert np.all(np.asarray(res) < 1e-4)
    cal.check_depth(q[3])  # before the screen is located there is nothing to check against
    cal.frame = frame
    for k in (0, 1):
        cal.check_depth(q[k])
    sent = []
    arm.move_to = lambda goal, duration: sent.append(goal)  # what would reach the arm
    n_records = len(J.read_journal(journal.path)[0])
    for k in (2, 3):
        with pytest.raises(LimitError, match=r"mm under the located screen plane.*max_depth_m"):
            cal.move(q[k], 2.0)
    with pytest.raises(LimitError, match="NaN"):
        cal.check_depth(np.full(6, np.nan))
    # the host fingertip is the JAX FK's
    tip = np.asarray(cal.fk.position(q[2]))
    np.testing.assert_allclose(-(tip - frame.origin) @ frame.normal, depths[2], atol=1e-4)
    assert sent == [] and len(J.read_journal(journal.path)[0]) == n_records
    # a touch aimed there is a miss: nothing sent, the run goes on, the journal keeps it
    c_s = on_glass - depths[3] * frame.normal
    record = cal.touch_one(7, "random", [960.0, 540.0], c_s, q[3], q[0], 0.0)
    assert record["status"] == "miss" and record["c_r"] is None and record["j_r"] == [None] * 6
    assert sent == [] and [r["touch"] for r in cal.meta["refused"]] == [7]
    assert "under the located screen plane" in cal.meta["refused"][0]["why"]
    assert len(J.read_journal(journal.path)[0]) == n_records + 1
    cal.move(q[1], 2.0)  # as deep as a descent goes: sent
    assert len(sent) == 1
    with pytest.raises(InvalidValueError, match="max_depth_m must be more than max_press_m"):
        CalibrationConfig(max_depth_m=0.01)
    journal.close()
    arm.close()


def test_evaluation_target_counts_are_checked_before_anything_runs(tmp_path):
    from jaxcal.runs.collect import evaluate

    for bad in (6, -4, 2.0):
        with pytest.raises(InvalidValueError, match=r"n_random must be a multiple of 4.*quadrant"):
            evaluate(tmp_path / "e", "m.eqx", object(), load_model=lambda p: None, n_random=bad)
    assert not (tmp_path / "e").exists()


def test_a_hardware_failure_ends_the_run_and_resume_goes_on_from_the_failed_call(
    reference, tmp_path
):
    from jaxcal.backends.open import open_backend
    from jaxcal.errors import HardwareError

    _, ref = reference
    out, moves = tmp_path / "run", {"n": 0}

    def open_with(spec):  # the twin, its 6th move failing as an overheating servo would
        backend = open_backend(spec)
        move = backend.arm._move

        def failing(*args):
            moves["n"] += 1
            if moves["n"] == 6:
                raise HardwareError("servo id 3 (r_arm_x) reports overheating (during a move)")
            return move(*args)

        backend.arm._move = failing
        return backend

    with pytest.raises(HardwareError, match="overheating"):
        calibrate(out, "twin", SMALL, target_map=M1.from_calibration, open_with=open_with)
    records = J.read_journal(out / "journal.jsonl")[0]
    assert [r["op"] for r in records if r["kind"] == "fault"] == ["move"]
    resumed = calibrate(out, resume=True, target_map=M1.from_calibration)  # the fault is gone
    assert resumed.dataset.equals(ref.dataset)
    touches = [r for r in J.read_journal(out / "journal.jsonl")[0] if r["kind"] == "touch"]
    assert len(touches) == N_SMALL


def test_touch_faults_through_evdev_are_skipped_or_pressed_again(tmp_path):
    """The twin's touches through evdev's reader, with a fault on five touches' presses: a
    double touch and a lost lift change nothing, a ghost is skipped, and the presses whose
    touch-down was lost (SYN_DROPPED, the panel unplugged and back) are pressed again.

    On a twin without read-back noise: a press made again takes simulated time, which gives
    every later read-back other noise draws, and with the default profile's noise a later touch
    now and then lands millimetres away (docs/twin_profile.md, "The time step")."""
    from jaxcal.backends.twin import default_profile
    from jaxcal.bench._fault_rigs import evdev_rig, score

    steady = default_profile().replace(joints={"readback_noise_rad": [0.0] * 6})
    profile = str(steady.save(tmp_path / "steady.toml"))
    twin = BackendSpec("twin", profile=profile)
    ref = calibrate(tmp_path / "ref", twin, SMALL, target_map=M1.from_calibration)
    rig = evdev_rig(tmp_path, profile=steady)
    faults = {1: "double", 2: "ghost", 3: "lost_up", 5: "syn_dropped", 8: "unplug"}

    def progress(step, done, total):  # ``done`` touches made: the next press is touch ``done``'s
        if step == "touch" and done in faults:
            rig.screen.sink.faults[rig.screen.sink.presses] = faults[done]

    ds = calibrate(
        tmp_path / "run", "twin", SMALL, target_map=M1.from_calibration, progress=progress,
        open_with=rig,
    ).dataset  # fmt: skip
    assert [g["touch"] for g in ds.meta["ghosts"]] == [2] and ds.meta["repressed"] == [5, 8]
    assert list(ds.status) == list(ref.dataset.status)
    # the double, the ghost and the lost lift change nothing: up to the first press made again
    # the records are the very ones of the fault-free run (the same moments, to evdev's 1 us)
    first = min(ds.meta["repressed"])
    for col in ("c_r", "j_r", "j_s", "target_px"):
        np.testing.assert_array_equal(ds.columns[col][:first], ref.dataset.columns[col][:first])
    np.testing.assert_allclose(ds.t_touch_s[:first], ref.dataset.t_touch_s[:first], atol=1e-6)
    # from there on the twin's touch-noise draws differ (a press made again draws too): every
    # record is still there (matched by index, set and target, not by where it landed) and no
    # touch moved beyond that noise (SAME_TOUCH_PX, 8.5 px = 2.1 mm)
    s = score(ds, ref.dataset)
    assert (s["lost"], s["changed"]) == (0, 0), s


def test_a_resume_names_the_setting_that_differs(tmp_path):
    from jaxcal.calib.journal import check_same_meta

    saved = {"float64": True, "software_version": "0.1.0", "backend": "twin"}
    check_same_meta(tmp_path / "j", saved, dict(saved))  # the same: nothing raised
    with pytest.raises(J.JournalError) as exc:
        check_same_meta(tmp_path / "j", saved, {**saved, "float64": False})
    msg = str(exc.value)
    assert "float64: True in the run, False now" in msg and "jax_enable_x64" in msg
    assert "software_version" not in msg  # only what differs

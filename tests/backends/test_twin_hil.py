"""The twin as hardware (issue 3): the Dynamixel backend over the virtual bus (real dynamixel_sdk)
and the evdev backend over the twin's touch FIFO (evdev's own reader) give the same touches and
joint read-backs as ``make_twin``'s in-process arm and screen; ``jaxcal twin serve``; Protocol 2.0.
"""

import os
import pickle
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from support.nico_right import TICK_RAD
from support.touch_step import touch_step

import jaxcal
from jaxcal.backends.dynamixel import DynamixelArm, ServoModel
from jaxcal.backends.twin import default_profile, make_twin
from jaxcal.backends.twin import serve as twin_serve
from jaxcal.backends.twin.serve import TwinServer, open_touchscreen
from jaxcal.backends.twin.servos import TwinServos, bus_command
from jaxcal.robot.servo_table import MotorConfig

SEED = 3
ROOT = Path(__file__).resolve().parents[2]
#: Screen points of the step [m]: the default profile's screen surface is about 1 cm above them,
#: so each target presses into the glass.
POINTS = np.array(
    [
        [0.40, -0.02, 0.060],
        [0.37, -0.05, 0.060],
        [0.43, 0.01, 0.060],
        [0.37, 0.01, 0.060],
        [0.43, -0.05, 0.060],
    ]
)
ABOVE_M = 0.03
#: In the "move" clock the servos say "moving" until the whole move has run, then show its end at
#: once; a wide tolerance lets the driver see that end at once instead of waiting out the 2-s
#: duration in wall time for joints that stop short of their goal (gravity on r_arm_x, the glass).
#: It changes nothing in the physics.
DRIVER = {"tolerance_ticks": 32, "poll_interval_s": 0.001}
#: The driver ends a move that has not moved for ``settle_s`` of wall time once its duration has
#: passed, and any move at its duration plus ``timeout_margin_s``: rules for servos that move in
#: wall time. Where simulated time runs by packets, or the physics is made slow, these make the
#: move end when the servos have arrived and stopped, never on the machine's speed.
PATIENT = {"settle_s": 30.0, "timeout_margin_s": 60.0}


@pytest.fixture(scope="module")
def goals():
    """Joint goals on the targets and 3 cm above them (IK in the finger-down family of home)."""
    robot = jaxcal.load_nico()
    home = robot.keyframe("home")
    solver = jaxcal.IKSolver(
        jaxcal.ForwardKinematics(robot), jaxcal.IKOptions(rest_gain=0.2), rest_q=home
    )
    xyz = np.concatenate([POINTS, POINTS + [0.0, 0.0, ABOVE_M]])
    res = solver.solve(xyz, q_init=np.tile(home, (len(xyz), 1)))
    assert np.all(np.asarray(res.converged))
    q = np.asarray(res.q, dtype=float)
    return q[: len(POINTS)], q[len(POINTS) :]


@pytest.fixture(scope="module")
def in_process(goals):
    arm, screen = make_twin(default_profile(), seed=SEED)
    touches, joints = touch_step(arm, screen, goals)
    assert all(t is not None for t in touches), touches  # every target touches the screen
    return touches, joints, arm.sim_time


def test_step_over_the_bus_and_the_event_stream_matches_the_in_process_twin(goals, in_process):
    ref_touches, ref_joints, ref_time = in_process
    with TwinServer(default_profile(), seed=SEED, protocol=1.0, time_mode="move") as server:
        with DynamixelArm(server.serial_port, protocol=1.0, **DRIVER) as arm:
            screen = server.touchscreen()
            try:
                touches, joints = touch_step(arm, screen, goals)
                stats = screen.stats
            finally:
                screen.close()
        sent, sim_time = server.touch_log(), server.sim_time()

    assert all(t is not None for t in touches), touches
    assert stats.touches == len(POINTS) and stats.bounces == 0
    # the twin behind the bus produced exactly the in-process touches ...
    assert [(px, py) for px, py, _ in sent] == [(t.px, t.py) for t in ref_touches]
    assert sim_time == pytest.approx(ref_time, abs=1e-9)  # ... on the same simulated timeline
    # ... and they came through the FIFO and evdev's reader within 1 px
    d_px = np.array([[t.px - r.px, t.py - r.py] for t, r in zip(touches, ref_touches)])
    assert np.max(np.abs(d_px)) <= 1.0, d_px
    # read-backs: within 1 tick in joint space; the same servo ticks. (The elbow's servo tick grid
    # is 0.38 tick away from the twin encoder's: NICO's -136 deg elbow offset.)
    d_tick = (joints - ref_joints) / np.asarray(TICK_RAD)
    assert np.max(np.abs(d_tick)) <= 1.0, d_tick
    cfg = MotorConfig.default()
    np.testing.assert_array_equal(cfg.joints_to_ticks(joints), cfg.joints_to_ticks(ref_joints))


def _record_polls(arm, seen: list) -> None:
    """Make ``arm`` note each goal write ("w") and whether each poll said moving ("m") or not
    ("s")."""
    send_goals, poll = arm._send_goals, arm._poll

    def noted_send_goals(*args):
        seen.append("w")
        return send_goals(*args)

    def noted_poll():
        state = poll()
        seen.append("m" if state.moving.any() else "s")
        return state

    arm._send_goals, arm._poll = noted_send_goals, noted_poll


def test_slow_physics_does_not_hold_up_the_bus(goals, monkeypatch):
    """Each move's physics takes about 0.5 s of wall time, far past what the driver waits for a
    reply (about 34 ms, 4 attempts; the bus used to answer only once the move had run): the bus
    answers the polls while the physics runs (the servos say they move), and the result is still
    exactly the in-process twin's."""
    from support.slow_twin import SlowTwinServos

    sub = tuple(g[:2] for g in goals)  # two targets: four slow moves
    arm, screen = make_twin(default_profile(), seed=SEED)
    ref_touches, ref_joints = touch_step(arm, screen, sub)
    ref_time = arm.sim_time
    tests_dir = str(Path(__file__).resolve().parents[1])  # the bus process unpickles SlowTwinServos
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(filter(None, [tests_dir, os.getenv("PYTHONPATH")]))
    )
    monkeypatch.setattr(twin_serve, "TwinServos", SlowTwinServos)
    seen: list[str] = []
    with TwinServer(default_profile(), seed=SEED, protocol=1.0, time_mode="move") as server:
        with DynamixelArm(server.serial_port, protocol=1.0, **DRIVER, **PATIENT) as arm:
            _record_polls(arm, seen)
            screen = server.touchscreen()
            try:
                touches, joints = touch_step(arm, screen, sub)
            finally:
                screen.close()
        sent, sim_time = server.touch_log(), server.sim_time()

    # each move: its goal write, polls answered "moving" while the physics ran, then the end
    moves = "".join(seen).split("w")[1:]
    assert len(moves) == 4 and all(m.startswith("m") and "ms" in m for m in moves), moves
    assert all(t is not None for t in touches), touches
    assert [(px, py) for px, py, _ in sent] == [(t.px, t.py) for t in ref_touches]
    assert sim_time == pytest.approx(ref_time, abs=1e-9)
    cfg = MotorConfig.default()
    np.testing.assert_array_equal(cfg.joints_to_ticks(joints), cfg.joints_to_ticks(ref_joints))


def test_twin_moves_are_quantised_like_the_bus():
    q = np.array([0.6, 0.5, 0.5, 2.0, 1.1, 0.5])
    goal, speed = bus_command(q, np.array([0.3, 0.0, 1e-4, 0.5, 0.2, 0.1]))
    cfg = MotorConfig.default()
    np.testing.assert_array_equal(cfg.joints_to_ticks(goal), cfg.joints_to_ticks(q))
    np.testing.assert_allclose(cfg.ticks_to_joints(cfg.joints_to_ticks(q)), goal, atol=1e-15)
    unit = 0.114 * 2 * np.pi / 60 / cfg.deg_scales  # one P1.0 speed unit at the joint [rad/s]
    np.testing.assert_allclose(speed / unit, np.round(speed / unit), atol=1e-9)
    assert np.all(speed >= unit * (1 - 1e-12))  # never 0 ("maximum" to a Dynamixel)


def test_twin_servos_are_a_picklable_servo_model():
    servos = TwinServos(default_profile(), seed=1)
    assert isinstance(servos, ServoModel)
    copy = pickle.loads(pickle.dumps(servos))
    assert copy.ids() == tuple(m.id for m in MotorConfig.default().motors)
    assert {copy.model_number(i) for i in copy.ids()} == {310, 29}  # MX-64; Seed boards as MX-28
    assert not any(copy.moving(i) for i in copy.ids())  # powers on holding, torque on
    copy.advance(0.1)
    assert copy.sim_time() > 0.5


def test_touches_become_presses_and_lifts(goals):
    """Each touch-down is a press at its simulated time; the lift follows once the finger has left
    the glass (stamped with the time it left), at least the debounce time before the next press."""
    from jaxcal.backends.twin.reality import DEBOUNCE_S

    targets, above = goals
    events = []

    class Sink:
        def press(self, px, py, t):
            events.append(("press", t))

        def release(self, t):
            events.append(("release", t))

    servos = TwinServos(default_profile(), seed=SEED, touch_sink=Sink())
    cfg = MotorConfig.default()
    servos.advance(0.0)  # powered on
    for q in (above[0], targets[0], above[0], targets[1], above[1]):
        for m, tick in zip(cfg.motors, cfg.joints_to_ticks(q)):
            servos.set_goal(m.id, int(tick), 300.0)
        servos.advance(4.0)
    assert [kind for kind, _ in events] == ["press", "release", "press", "release"], events
    times = [t for _, t in events]
    assert times == sorted(times) and times[2] - times[1] > DEBOUNCE_S
    assert [t for _, _, t in servos.touch_log()] == [times[0], times[2]]


def test_protocol_2_over_the_bus_with_a_packet_clock(goals):
    _, above = goals
    with TwinServer(protocol=2.0, time_mode="packet", dt_per_packet=0.01) as server:
        t0 = server.sim_time()
        with DynamixelArm(server.serial_port, protocol=2.0, **DRIVER, **PATIENT) as arm:
            assert arm.bus.read(arm.config.ids[0], arm.table.torque_enable) == 1
            arm.move_to(above[0], 2.0)
            err = np.abs(arm.read_joints() - above[0]) / np.asarray(TICK_RAD)
        assert server.sim_time() - t0 >= 2.0  # the ramps ran in simulated time, packet by packet
    assert np.max(err) <= 32, err


def _lines(stream, out: queue.Queue):
    for line in stream:
        out.put(line.rstrip("\n"))


#: how long a server may take to start before the test calls it hung [s]: a hang guard only
#: (a busy machine can take minutes to import the stack), not a speed check
START_GUARD_S = 600.0


def _next_line(proc: subprocess.Popen, lines: queue.Queue) -> str:
    """The server's next line of output; fails at once if the server exited instead."""
    deadline = time.monotonic() + START_GUARD_S
    while time.monotonic() < deadline:
        try:
            return lines.get(timeout=1.0)
        except queue.Empty:
            assert proc.poll() is None, f"the server exited with {proc.returncode}"
    raise AssertionError(f"the server printed nothing in {START_GUARD_S} s")


def test_cli_twin_serve_prints_the_paths_and_the_fifo_carries_touches(goals, tmp_path):
    targets, above = goals
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxcal.cli", "twin", "serve", "--dir", str(tmp_path)]
        + ["--seed", str(SEED), "--time", "move"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        lines: queue.Queue = queue.Queue()
        reader = threading.Thread(target=_lines, args=(proc.stdout, lines), daemon=True)
        reader.start()
        info = dict(_next_line(proc, lines).split(": ", 1) for _ in range(3))
        port, events, axes = info["serial port"], info["touch events"], info["touch axes"]
        assert port.startswith("/dev/") and Path(events).parent == tmp_path
        assert Path(events).is_fifo() and Path(axes).is_file()
        screen = open_touchscreen(events, axes)
        assert screen.resolution_px == (1920, 1080)
        with DynamixelArm(port, **DRIVER) as arm:
            arm.move_to(above[0], 2.0)
            arm.move_to(targets[0], 2.0)
            touch = screen.wait_touch(60.0)  # returns with the touch; 60 s guards a hang only
        screen.close()
        assert touch is not None and 0 <= touch.px <= 1919 and 0 <= touch.py <= 1079
    finally:
        proc.terminate()
        rc = proc.wait(20)
        reader.join(5)
        proc.stdout.close()
    assert rc == 0
    assert not Path(events).exists() and not Path(axes).exists()  # cleaned up on SIGTERM

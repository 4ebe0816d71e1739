"""Fleets: many robots refined in one vmapped, sharded call. Each robot's result equals its fit
alone (padding rows and padding robots change nothing); 8 CPU devices under a one-process
``jax.distributed`` global mesh give the answers of one device; the synthetic fleet's truth is
the twin profile's geometry."""

import dataclasses
import json
import os
import socket
import subprocess
import sys

import jax
import numpy as np
import pytest

from jaxcal.backends.twin.random_profile import random_profile
from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.fleet.fit import FLEET_GROUPS, fit_fleet, robot_mesh, stack_touches
from jaxcal.fleet.synth import (
    fleet_touches,
    profile_theta,
    screen_frame_of,
    true_screen_frame,
    truth_model,
)
from jaxcal.refine import Refinement, SolverSettings, TouchModel
from jaxcal.refine.noise import fit_with_noise
from jaxcal.refine.touch_model import ResidualSettings
from jaxcal.robot.nominal_scene import nominal_screen_frame

ROWS = 24
#: the fitted per-axis touch noise of the fixture's three robots [mm] (measured, seed 4)
NOISE_MM_SEED4 = (0.377, 0.653, 0.733)
#: the fleet benchmark's groups: the default ones, the joints' gains, the links' origins
GROUPS = FLEET_GROUPS


@pytest.fixture(scope="module")
def fleet(nico):
    guess = nominal_screen_frame()
    gen = truth_model(nico, guess)
    profiles = [random_profile(seed, severity=s) for seed, s in ((1, 1.0), (2, 2.0), (3, 1.5))]
    truths = [profile_theta(gen, p) for p in profiles]
    thetas = jax.tree.map(lambda *a: np.stack(a), *truths)
    data, counts = fleet_touches(gen, thetas, ROWS, noise_mm=0.3, readback_rad=2e-4, seed=4)
    assert counts.tolist() == [ROWS] * 3, counts
    robots = [jax.tree.map(lambda a, i=i: a[i], data) for i in range(3)]
    ref = Refinement(TouchModel(nico, guess, groups=GROUPS))
    return guess, robots, ref, truths, profiles


def out_theta(out, i):
    return {g: v[i] for g, v in out.fit.theta.items()}


def test_the_fleet_fit_equals_each_robots_fit_alone(nico, fleet):
    guess, robots, ref, truths, _ = fleet
    batch = stack_touches(robots)
    assert batch.q.shape == (3, ROWS, 6)
    out = fit_fleet(ref, batch, mesh=robot_mesh([jax.devices()[0]]))
    assert out.fit.converged.shape == (3,)
    for i, d in enumerate(robots):
        one_ref, one = fit_with_noise(nico, guess, GROUPS, d, ResidualSettings())
        np.testing.assert_allclose(float(out.noise_mm[i]), one_ref.model.settings.noise_mm)
        assert bool(out.fit.converged[i]) == bool(one.converged)
        # the same fit: what it predicts to a nanometre on the glass; its parameters to the
        # solver's reach (rtol = atol = 1e-10 on the steps; measured: 1.4e-9 rad / m at most,
        # and 2e-8 for servo_blend, a fraction of a goal - read-back gap of about 5 mrad that
        # moves the prediction by 1e-10 mm)
        glass = [one_ref.model.row_residuals(th, d)[0] for th in (out_theta(out, i), one.theta)]
        np.testing.assert_allclose(glass[0], glass[1], rtol=0, atol=1e-6)  # [mm]
        for g in ref.model.groups:
            tol = 1e-7 if g == "servo_blend" else 1e-8  # [-]; [rad], [m], [-]
            np.testing.assert_allclose(out.fit.theta[g][i], one.theta[g], rtol=0, atol=tol)
        # and the fit explains the touches: its scatter is the generator's 0.3 mm noise plus
        # what the fleet's model leaves of the generator's kinematics (measured on noise-free
        # touches of the same robots: 0.29, 0.65, 0.66 mm), not the 0.3 mm alone. Measured
        # 0.38, 0.65, 0.73 mm here (noise seed 4); five other noise seeds (5-9) gave 0.36-0.44,
        # 0.62-0.79, 0.72-0.73 mm. The band is seed 4's figure -35 % .. +35 %: an estimate half
        # or twice as large fails
        lo, hi = 0.65 * NOISE_MM_SEED4[i], 1.35 * NOISE_MM_SEED4[i]
        assert lo < float(out.noise_mm[i]) < hi, (i, float(out.noise_mm[i]), lo, hi)


def test_padding_rows_add_nothing_to_a_robots_residuals(fleet):
    """A shorter dataset padded to the fleet's row count: its residual vector is the unpadded
    one's with zeros for the padding rows, so its fit is the unpadded fit."""
    _, robots, ref, _, _ = fleet
    short = jax.tree.map(lambda a: a[:18], robots[1])
    padded = jax.tree.map(lambda a: a[1], stack_touches([robots[0], short]))
    assert padded.n_rows == ROWS and float(padded.weight[18:].sum()) == 0.0
    m = ref.model
    start = ref.initial()  # the prior means: the touches leave residuals there
    free = {g: start[g] for g in m.groups}
    fixed = {g: v for g, v in start.items() if g not in m.groups}
    a = np.asarray(m.residuals(free, short, ref.prior_arrays(), fixed))
    b = np.asarray(m.residuals(free, padded, ref.prior_arrays(), fixed))
    assert len(b) > len(a)
    np.testing.assert_allclose(np.sort(np.abs(b))[-len(a) :], np.sort(np.abs(a)), rtol=1e-12)
    np.testing.assert_allclose(np.sum(b**2), np.sum(a**2), rtol=1e-12)


def test_profile_truth_reproduces_the_twins_screen(nico):
    """The generator's screen for a profile is the twin's own pixel frame (the twin registers a
    touch at the pixel of its contact point in that frame)."""
    guess = nominal_screen_frame()
    gen = truth_model(nico, guess)
    prof = random_profile(7, severity=2.0)
    theta = profile_theta(gen, prof)
    want = true_screen_frame(prof)
    for frame in (gen.screen_frame(theta), screen_frame_of(prof)):
        np.testing.assert_allclose(frame.origin, want.origin, atol=1e-12)
        np.testing.assert_allclose(frame.u, want.u, atol=1e-15)
        np.testing.assert_allclose(frame.v, want.v, atol=1e-15)
    nominal = profile_theta(gen, random_profile(7, severity=0.0))
    for g in ("joint_offset", "joint_gain_error", "fingertip", "screen_rotation"):
        np.testing.assert_allclose(nominal[g], 0.0, atol=1e-12)  # severity 0: the scene itself
    # the nominal profile's panel (0.2286 mm pitch) differs from the scene's active area by
    # 0.015 % in pitch and 0.02 mm in place
    np.testing.assert_allclose(nominal["pixel_pitch"], 0.0, atol=2e-4)
    np.testing.assert_allclose(nominal["screen_position"], 0.0, atol=3e-5)


@pytest.mark.slow
def test_eight_devices_under_a_global_mesh_give_the_answers_of_one(fleet, tmp_path):
    """A fresh process with 8 CPU devices (the XLA flag set before JAX starts) and
    ``jax.distributed.initialize`` for one process: the global mesh over all 8, the batch
    assembled from process-local data (the 3 robots three times: 9, padded to 16, two a
    device, run one a device a call), every copy's result that of one device here."""
    guess, robots, ref, _, _ = fleet
    one = fit_fleet(ref, stack_touches(robots), mesh=robot_mesh([jax.devices()[0]]))
    batch = stack_touches(robots * 3)
    fields = {f.name: np.asarray(getattr(batch, f.name)) for f in dataclasses.fields(batch)}
    np.savez(tmp_path / "batch.npz", **fields)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=8"
    ).strip()
    script = f"""
import json, sys
import jaxcal  # the jaxlib CPU flag joins ours before JAX starts
import jax
jax.distributed.initialize("127.0.0.1:{port}", num_processes=1, process_id=0)
jax.config.update("jax_enable_x64", True)
import numpy as np
from jaxcal.fleet.fit import FLEET_GROUPS, fit_fleet, robot_mesh
from jaxcal.refine import Refinement, TouchData, TouchModel
from jaxcal.robot import load_nico
from jaxcal.robot.nominal_scene import nominal_screen_frame
z = np.load(sys.argv[1])
batch = TouchData(**{{k: z[k] for k in z.files}})
mesh = robot_mesh()
ref = Refinement(TouchModel(load_nico(), nominal_screen_frame(), groups=FLEET_GROUPS))
out = fit_fleet(ref, batch, mesh=mesh, local=True)
off = np.asarray(jax.device_get(out.fit.theta["joint_offset"]))
print(json.dumps({{"devices": mesh.devices.size, "processes": jax.process_count(),
    "shards": len(out.fit.theta["joint_offset"].addressable_shards),
    "joint_offset": off[:9].tolist(), "noise": np.asarray(out.noise_mm)[:9].tolist()}}))
"""
    run = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "batch.npz")],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["devices"] == 8 and got["processes"] == 1 and got["shards"] == 8
    want = np.tile(np.asarray(one.fit.theta["joint_offset"]), (3, 1))
    np.testing.assert_allclose(got["joint_offset"], want, atol=1e-8)
    np.testing.assert_allclose(got["noise"], np.tile(np.asarray(one.noise_mm), 3), rtol=1e-7)


def test_bad_fleets_are_refused(fleet):
    _, robots, ref, _, _ = fleet
    with pytest.raises(InvalidValueError, match="at least one robot"):
        stack_touches([])
    with pytest.raises(ShapeError, match="more than the 10"):
        stack_touches(robots, rows=10)
    with pytest.raises(ShapeError, match="robots, rows, joints"):
        fit_fleet(ref, robots[0])
    with pytest.raises(InvalidValueError, match="stack_touches"):
        fit_fleet(ref, robots)
    with pytest.raises(InvalidValueError, match="robot 1: ndarray is not touches"):
        stack_touches([robots[0], np.zeros((3, 6))])
    with pytest.raises(InvalidValueError, match="linear solver.*qr"):
        SolverSettings(linear_solver="lu")


def test_the_cholesky_step_gives_the_qr_fit(nico, fleet):
    """The fleet benchmark's cheaper linear solver (normal equations, Cholesky) reaches the
    same optimum as the default QR: the predicted touches to a micrometre."""
    guess, robots, ref, _, _ = fleet
    d = robots[0]
    chol = Refinement(ref.model, solver=SolverSettings(linear_solver="cholesky"))
    a, b = ref.fit(d), chol.fit(d)
    assert bool(a.converged) and bool(b.converged)
    ga, gb = (ref.model.row_residuals(f.theta, d)[0] for f in (a, b))
    np.testing.assert_allclose(ga, gb, rtol=0, atol=1e-3)  # [mm]
    np.testing.assert_allclose(float(b.cost), float(a.cost), rtol=1e-8)

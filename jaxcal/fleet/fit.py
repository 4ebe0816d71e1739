"""Many robots refined at once: their touches stacked, one vmapped fit, sharded over devices.

A fleet is robots of one design calibrated against one station's screen guess (each robot's
own screen pose, pitch and arm parameters are fitted, as for one robot). Each robot's result is
what :func:`jaxcal.refine.noise.fit_with_noise` gives for it alone: a first Levenberg-Marquardt
fit at the model's touch noise, the noise set to that fit's own per-axis rms residual (at least
:data:`~jaxcal.refine.noise.MIN_NOISE_MM`), and the fit again from there at that noise. Here the
two stages of every robot are one jitted function, ``jax.vmap``-ed over robots and sharded over
a 1-D device mesh (axis ``"robots"``, :func:`robot_mesh`): on one host every visible device (a
GPU's, or ``XLA_FLAGS=--xla_force_host_platform_device_count=8`` CPU devices); across hosts the
global mesh of ``jax.distributed`` (each process passes its own robots, :func:`fit_fleet`'s
``local``).

Datasets of different lengths are padded to a common row count with rows of weight 0 (they add
nothing to the cost); robot counts that do not divide among the devices are padded with
all-zero-weight robots (fitted to their priors and dropped).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.refine.groups import DEFAULT_GROUPS
from jaxcal.refine.noise import TwoStageFit as FleetFit
from jaxcal.refine.noise import two_stage
from jaxcal.refine.solve import Refinement
from jaxcal.refine.touch_model import TouchData

AXIS = "robots"
#: what a fleet refines by default: the refinement's default groups, the joints' gains and the
#: links' origins (a production arm's errors include both; what M4 fits, read-backs included)
FLEET_GROUPS = (*DEFAULT_GROUPS, "joint_gain_error", "body_offset")


def _pad(data: TouchData, extra: int) -> TouchData:
    """``data`` with ``extra`` more entries along its first axis (rows of one robot, or robots
    of a batch): copies of the first entry's joints, goals and torques, with no pixel, no touch
    and weight 0 (they add nothing to any cost)."""
    if extra == 0:
        return data

    def pad(a, blank: bool):
        rest = jnp.broadcast_to(a[:1], (extra, *a.shape[1:]))
        return jnp.concatenate([a, jnp.zeros_like(rest) if blank else rest], axis=0)

    return TouchData(
        q=pad(data.q, False),
        px=pad(data.px, True),
        touched=pad(data.touched, True),
        weight=pad(data.weight, True),
        q_goal=pad(data.q_goal, False),
        tau=pad(data.tau, False),
    )


def stack_touches(datasets: Sequence[TouchData], rows: int | None = None) -> TouchData:
    """One robot's :class:`TouchData` per entry, stacked (R, m, ...) with ``m`` = ``rows``
    (default: the longest). Padding rows repeat the robot's first row's joints with weight 0
    and no touch: they leave its cost unchanged."""
    if not datasets:
        raise InvalidValueError("a fleet needs at least one robot's touches")
    for i, d in enumerate(datasets):
        if not isinstance(d, TouchData):
            raise InvalidValueError(
                f"robot {i}: {type(d).__name__} is not touches; make them with "
                "jaxcal.refine.data.touches_of(dataset) or TouchData.from_arrays"
            )
    m = max(d.n_rows for d in datasets) if rows is None else int(rows)
    n = {d.q.shape[-1] for d in datasets}
    if len(n) != 1:
        raise ShapeError(f"the robots' joint counts differ: {sorted(n)}")
    out = []
    for i, d in enumerate(datasets):
        k = d.n_rows
        if k > m:
            raise ShapeError(f"robot {i} has {k} rows, more than the {m} asked for")
        if k == 0:
            raise InvalidValueError(f"robot {i} has no touches")
        out.append(_pad(jax.tree.map(jnp.asarray, d), m - k))
    return jax.tree.map(lambda *a: jnp.stack(a), *out)


def robot_mesh(devices=None) -> Mesh:
    """A 1-D mesh over ``devices`` (default: every device of every process), axis
    ``"robots"``."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.asarray(devices), (AXIS,))


def fleet_function(ref: Refinement, mesh: Mesh | None = None):
    """The jitted fleet fit of ``ref``: ``f(batch, init, priors)`` with ``batch`` a stacked
    :class:`TouchData` (R, m, ...) whose robot count divides among ``mesh``'s devices, ``init``
    and ``priors`` shared (:meth:`Refinement.initial`, :meth:`Refinement.prior_arrays`).
    Pure: it composes in a user's own ``jit``. On a mesh of several CPU devices give it one
    robot a device per call (:func:`robots_per_call`; :func:`fit_fleet` does)."""
    batched = jax.vmap(two_stage(ref), in_axes=(0, None, None))
    if mesh is None:
        return jax.jit(batched)
    rows = NamedSharding(mesh, PartitionSpec(AXIS))
    return jax.jit(batched, in_shardings=(rows, None, None), out_shardings=rows)


def _pad_robots(batch: TouchData, multiple: int) -> tuple[TouchData, int]:
    """``batch`` padded to a multiple of ``multiple`` robots, and its own robot count."""
    r = int(batch.q.shape[0])
    return _pad(batch, (-r) % multiple), r


def robots_per_call(mesh: Mesh) -> int | None:
    """How many robots each device takes in one compiled call on ``mesh``: all of its share
    (``None``), except on a mesh of several CPU devices, where it is one. Several host-platform
    CPU devices running batched LAPACK factorisations (the LM step's QR or Cholesky) at once
    deadlock in jaxlib 0.10.2's CPU runtime (measured: two devices, 50 QRs each, hang; one
    each does not); one robot a device a call keeps them apart, at no cost on a CPU whose
    cores the devices share."""
    devices = list(mesh.devices.flat)
    if len(devices) > 1 and all(d.platform == "cpu" for d in devices):
        return 1
    return None


def fit_fleet(
    ref: Refinement,
    batch: TouchData,
    mesh: Mesh | None = None,
    init: dict | None = None,
    local: bool = False,
) -> FleetFit:
    """Refine every robot of ``batch`` (see :func:`stack_touches`) in one call, sharded over
    ``mesh`` (default :func:`robot_mesh`: every device). Returns each robot's
    :class:`FleetFit` (leading axis: robots; on one process, host-readable arrays).

    ``local=True`` (several processes under ``jax.distributed``): ``batch`` holds this
    process's robots only, every process passing the same count; the global batch is assembled
    from them (:func:`jax.make_array_from_process_local_data`) and each process gets back the
    whole fleet's result as a global array (read its own shards with
    ``addressable_shards``). On a mesh of several CPU devices the devices' shares run one robot
    a device at a time (:func:`robots_per_call`); the result is the same."""
    if not isinstance(batch, TouchData):
        raise InvalidValueError(
            f"fit_fleet takes the robots' touches stacked into one TouchData, got "
            f"{type(batch).__name__}: pass stack_touches([touches_1, touches_2, ...])"
        )
    if batch.q.ndim != 3:
        raise ShapeError(f"a fleet batch has q (robots, rows, joints); got {batch.q.shape}")
    mesh = robot_mesh() if mesh is None else mesh
    n_dev = mesh.devices.size
    init = ref.initial() if init is None else {**ref.initial(), **init}
    priors = ref.prior_arrays()
    rows = NamedSharding(mesh, PartitionSpec(AXIS))
    if local:
        per = n_dev // jax.process_count()
        batch, r = _pad_robots(batch, max(per, 1))
        glob = jax.tree.map(
            lambda a: jax.make_array_from_process_local_data(rows, np.asarray(a)), batch
        )
        return _run(ref, mesh, glob, init, priors)
    batch, r = _pad_robots(batch, n_dev)
    out = _run(ref, mesh, jax.device_put(batch, rows), init, priors)
    return jax.tree.map(lambda a: a[:r], out)


def _run(ref: Refinement, mesh: Mesh, batch: TouchData, init: dict, priors: dict) -> FleetFit:
    """The fleet fit of a global ``batch`` sharded over ``mesh``: one call, or (see
    :func:`robots_per_call`) one call per robot of each device's share, every device taking
    the next robot of its own share (shard-local slicing and stacking: no data moves)."""
    fns = _functions(ref, mesh)
    share = int(batch.q.shape[0]) // mesh.devices.size
    if robots_per_call(mesh) is None or share == 1:
        return fns["fit"](batch, init, priors)
    outs = [fns["fit"](fns["take"](batch, i), init, priors) for i in range(share)]
    return fns["stack"](outs)


def _functions(ref: Refinement, mesh: Mesh) -> dict:
    """Compiled once per refinement and mesh (kept on the refinement): the fleet fit
    (:func:`fleet_function`), the shard-local slicing of robot ``i`` of every device's share,
    and the stacking of per-call results back into the batch's robot order."""
    cache = ref.__dict__.setdefault("_fleet_functions", {})
    key = (tuple(d.id for d in mesh.devices.flat), mesh.axis_names)
    if key not in cache:
        n_dev = mesh.devices.size
        rows = NamedSharding(mesh, PartitionSpec(AXIS))

        def take(batch, i):
            def one(a):
                shares = a.reshape(n_dev, -1, *a.shape[1:])
                return jax.lax.dynamic_index_in_dim(shares, i, axis=1, keepdims=False)

            return jax.tree.map(one, batch)

        def stack(outs):
            return jax.tree.map(lambda *a: jnp.stack(a, axis=1).reshape(-1, *a[0].shape[1:]), *outs)

        cache[key] = {
            "fit": fleet_function(ref, mesh),
            "take": jax.jit(take, out_shardings=rows),
            "stack": jax.jit(stack, out_shardings=rows),
        }
    return cache[key]

"""``python -m jaxcal.bench training``: the held-out error of M1, M2 and M3 on the real NICO 2-s
runs with each of the 12 runs held out in turn (``cross_session_m1_mm`` .. ``_m3_mm``: the mean
of the runs' means; :mod:`jaxcal.experiments.sessions` adds M4 and the refinement), and a
5-fold cross-validation of M2 and M3 (the paper's
schedule: 200 epochs, batch 16, Adam) on the real NICO 2-s rows, as jaxcal runs it (a jitted
``lax.scan`` over epochs and steps, ``vmap`` over folds, called once per tenth of the epochs),
beside a plain per-step Python loop of the same
model and optimiser (a jitted step called from Python, fold after fold), in the same run.

Reported: compile time, then the median of repeated runs; the loop's jitted step is compiled
once per model (a first fold, timed apart) and then all folds are timed, one after another.
``python_loop_train`` is also the reference the tests compare the scan's parameters with.
"""

from __future__ import annotations

import argparse
import functools
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxcal.bench._common import add_real_data_robot, check_real_data_robot, emit
from jaxcal.data.dataset import from_nico
from jaxcal.experiments.sessions import leave_one_run_out, session_summary
from jaxcal.models.m2_m3 import network
from jaxcal.models.train import TrainConfig, assemble, cross_validate, fold_of, normalisation
from jaxcal.runs.training import nico_grid


@functools.cache
def _loop_step(kind: str, dtype, lr: float, b1: float, b2: float, eps: float):
    """The loop's optimiser and its one jitted training step (data passed in, so that it is
    compiled once per model and shape, not once per fold)."""
    _, static = eqx.partition(network(kind, jax.random.PRNGKey(0), dtype), eqx.is_array)
    opt = optax.adam(lr, b1=b1, b2=b2, eps=eps)

    @jax.jit
    def step(params, state, Xn, Yn, idx, valid):
        def loss_fn(p):
            pred = jax.vmap(eqx.combine(p, static))(Xn[idx])
            se = jnp.sum((pred - Yn[idx]) ** 2, axis=-1) / Yn.shape[-1]
            return jnp.sum(se * valid) / jnp.maximum(valid.sum(), 1)

        grads = jax.grad(loss_fn)(params)
        updates, state = opt.update(grads, state, params)
        return eqx.apply_updates(params, updates), state

    return opt, step


def python_loop_train(kind, X, Y, cfg, seed=0, mask=None, grid=None, key=None):
    """The same training as ``jaxcal.models.train`` for one task, step by step from Python
    (``key``: the task's PRNG key, default ``PRNGKey(seed)``)."""
    X, Y = jnp.asarray(X), jnp.asarray(Y)
    n = X.shape[0]
    mask = jnp.ones(n, bool) if mask is None else jnp.asarray(mask)
    dtype = X.dtype
    k_init, k_shuffle = jax.random.split(jax.random.PRNGKey(seed) if key is None else key)
    params = eqx.filter(network(kind, k_init, dtype), eqx.is_array)
    st = normalisation(X, Y, mask)
    Xn, Yn = (X - st["in_mean"]) / st["in_std"], (Y - st["out_mean"]) / st["out_std"]
    opt, step = _loop_step(kind, dtype, cfg.lr, cfg.b1, cfg.b2, cfg.eps)
    state = opt.init(params)

    n_train = int(mask.sum())
    for ek in jax.random.split(k_shuffle, cfg.epochs):
        order = jnp.argsort(jnp.where(mask, jax.random.uniform(ek, (n,)), 2.0))
        for s in range(-(-n_train // cfg.batch)):
            pos = s * cfg.batch + jnp.arange(cfg.batch)
            idx = order[jnp.minimum(pos, n - 1)]
            valid = (pos < n_train).astype(dtype)
            params, state = step(params, state, Xn, Yn, idx, valid)
    stacked = jax.tree.map(lambda a: a[None], params)
    return assemble(kind, stacked, {k: v[None] for k, v in st.items()}, grid, 0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench training")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="2 epochs, 1 repeat (a smoke run)")
    add_real_data_robot(ap)
    args = ap.parse_args(argv)
    check_real_data_robot(ap, args.robot)
    jax.config.update("jax_enable_x64", False)  # float32, as a controller would run it
    ds = from_nico()
    grid = nico_grid(ds)
    cfg = TrainConfig(epochs=2) if args.quick else TrainConfig()
    repeats = 1 if args.quick else args.repeats
    figures = {"rows": len(ds), "config": cfg.__dict__, "quick": args.quick}
    for kind in ("m2", "m3"):
        Y = ds.c_s[:, :2] if kind == "m2" else ds.c_s
        t = time.perf_counter()
        res = cross_validate(kind, ds.c_r, Y, cfg, grid=grid)
        compile_s = time.perf_counter() - t
        runs = []
        for _ in range(repeats):
            t = time.perf_counter()
            cross_validate(kind, ds.c_r, Y, cfg, grid=grid)
            runs.append(time.perf_counter() - t)
        folds = fold_of(len(ds), cfg.folds, 0)
        t = time.perf_counter()
        python_loop_train(kind, ds.c_r, Y, cfg, mask=folds != 0, grid=grid)  # compiles the step
        loop_first = time.perf_counter() - t
        t = time.perf_counter()
        for k in range(cfg.folds):
            python_loop_train(kind, ds.c_r, Y, cfg, mask=folds != k, grid=grid)
        loop_cv = time.perf_counter() - t
        # each of the 12 runs held out in turn (the headline: sessions the model never saw)
        by_run = cross_validate(kind, ds.c_r, Y, cfg, grid=grid, groups=ds.set)
        held = session_summary(by_run.heldout_err_m[0] * 1e3, np.asarray(ds.set))
        figures[f"cross_session_{kind}_mm"] = held["mean_mm"]
        figures[kind] = {
            "cross_session_mm": held["mean_mm"],
            "cross_session_per_run_mm": held["per_session_mm"],
            "cv_heldout_err_mm": res.mean_err_m * 1e3,
            "scan_vmap_first_call_s": compile_s,
            "scan_vmap_cv_s": float(np.median(runs)),
            "python_loop_cv_s": loop_cv,
            "python_loop_first_fold_s": loop_first,
            "speedup": loop_cv / float(np.median(runs)),
        }
        print(
            f"# {kind}: 5-fold CV {np.median(runs):.3f} s (scan+vmap, after a {compile_s:.1f} s "
            f"first call) vs {loop_cv:.1f} s (per-step Python loop)",
            flush=True,
        )
    m1 = leave_one_run_out(ds, kinds=("m1",), log=lambda *_: None)["m1"]
    figures["cross_session_m1_mm"] = m1["mean_mm"]
    figures["m1"] = {
        "cross_session_mm": m1["mean_mm"],
        "cross_session_per_run_mm": m1["per_session_mm"],
    }
    print(
        "# held out one run at a time (mean of the 12 runs' means): "
        + ", ".join(
            f"{k.upper()} {figures[f'cross_session_{k}_mm']:.2f} mm" for k in ("m1", "m2", "m3")
        ),
        flush=True,
    )
    emit("training", figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

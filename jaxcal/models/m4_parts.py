"""M4's learned parts: the residual network on what the physics leaves (:func:`fit_residual`)
and the data-driven part beside the physics with the weight of their mix (:func:`data_part`,
:func:`mix_of`), each with its 5-fold cross-validation. :func:`jaxcal.models.m4_fit.fit_m4`
puts them together."""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxcal.errors import InvalidValueError
from jaxcal.models.m4 import HIDDEN, residual_mlp
from jaxcal.models.train import TrainConfig, cross_validate_and_fit, fold_of


@dataclasses.dataclass(frozen=True)
class ResidualConfig:
    """The residual network (2 -> ``hidden`` -> 3, tanh) and its training: ``steps`` full-batch
    Adam steps at ``lr`` with decoupled weight decay (toward zero), the decay chosen among
    ``weight_decays`` by a ``folds``-fold cross-validation (all of it one vmapped run);
    ``data_model``: whether M4 holds the data-driven part (an M3) beside the physics."""

    steps: int = 1000
    lr: float = 3e-3
    weight_decays: tuple[float, ...] = (0.01, 0.1, 1.0, 10.0)
    folds: int = 5
    hidden: int = HIDDEN
    data_model: bool = True  # the data-driven part (an M3) mixed in; False: physics alone

    def __post_init__(self):
        bad_wd = not self.weight_decays or min(self.weight_decays) < 0
        if self.steps < 1 or self.folds < 2 or self.lr <= 0 or bad_wd:
            raise InvalidValueError(
                f"ResidualConfig: steps >= 1, folds >= 2, lr > 0, weight_decay >= 0; got {self}"
            )


@functools.partial(jax.jit, static_argnames=("cfg",))
def _train(cfg: ResidualConfig, keys, Xn, Yn, masks, decays):
    """One residual network per task: keys (T, 2), inputs Xn (n, 2), outputs Yn (n, 3) (both
    normalised), masks (T, n) of the rows each task trains on, decays (T,) its weight decay.
    Returns the stacked networks' parameters and each task's loss per step (T, steps): a
    full-batch step is one epoch over its rows."""
    dtype = Xn.dtype
    static = eqx.partition(residual_mlp(jax.random.PRNGKey(0), dtype, cfg.hidden), eqx.is_array)[1]

    def task(key, mask, decay):
        opt = optax.adamw(cfg.lr, weight_decay=decay)
        params = eqx.partition(residual_mlp(key, dtype, cfg.hidden), eqx.is_array)[0]
        # start from zero output: the last layer's weights and bias at zero (the physics alone)
        params = eqx.tree_at(
            lambda p: (p.layers[-1].weight, p.layers[-1].bias),
            params,
            replace_fn=jnp.zeros_like,
        )

        def loss(p):
            pred = jax.vmap(eqx.combine(p, static))(Xn)
            return jnp.sum(mask[:, None] * (pred - Yn) ** 2) / jnp.maximum(mask.sum(), 1.0)

        def step(carry, _):
            p, s = carry
            value, g = eqx.filter_value_and_grad(loss)(p)
            u, s = opt.update(g, s, p)
            return (eqx.apply_updates(p, u), s), value

        (params, _), history = jax.lax.scan(
            step, (params, opt.init(params)), None, length=cfg.steps
        )
        return params, history

    return jax.vmap(task)(keys, masks, decays)


def fit_residual(cfg: ResidualConfig, px, r, seed: int, progress=None, curves=None) -> dict:
    """The residual network on touches ``px`` (n, 2) [px] and residuals ``r`` (n, 3) [m]: every
    weight decay's folds and its all-row network in one vmapped run, the decay of least held-out
    x, y error kept. Returns ``net`` (the deployed network), ``in_mean``, ``in_std``,
    ``out_scale``, ``cv_xy`` (n, 2) [m] each touch's held-out x, y error, ``cv_mm`` (its per-axis
    rms), ``decay`` and ``scores`` (mean held-out error per decay [m])."""
    n = len(r)
    in_mean, in_std = px.mean(0), np.maximum(px.std(0), 1.0)
    out_scale = np.maximum(np.sqrt((r**2).mean(0)), 1e-4)
    Xn = (px - in_mean) / in_std
    Yn = r / out_scale
    folds = fold_of(n, cfg.folds, seed)
    wds = np.asarray(cfg.weight_decays, float)
    one = [folds != f for f in range(cfg.folds)] + [np.ones(n, bool)]  # the folds, then all
    masks = np.array([m for _ in wds for m in one], float)
    decays = np.repeat(wds, len(one))
    keys = jax.random.split(jax.random.PRNGKey(seed), len(masks))
    tasks = f"residual network ({len(wds)} decays x {len(one)})"
    if progress is not None:
        progress(tasks, 0, 1)
    params, history = _train(
        cfg, keys, jnp.asarray(Xn), jnp.asarray(Yn), jnp.asarray(masks), decays
    )
    if progress is not None:
        jax.block_until_ready(params)  # JAX dispatches ahead: done once it has run
        progress(tasks, 1, 1)
    static = eqx.partition(residual_mlp(jax.random.PRNGKey(0), Xn.dtype, cfg.hidden), eqx.is_array)
    static = static[1]

    def net(k):
        return eqx.combine(jax.tree.map(lambda a: a[k], params), static)

    cv_err = []
    for i in range(len(wds)):
        held = np.zeros_like(r)
        for f in range(cfg.folds):
            sel = folds == f
            k = i * len(one) + f
            held[sel] = np.asarray(jax.vmap(net(k))(jnp.asarray(Xn[sel]))) * out_scale
        cv_err.append(r[:, :2] - held[:, :2])
    scores = [float(np.linalg.norm(e, axis=1).mean()) for e in cv_err]
    best = int(np.argmin(scores))
    if curves is not None:
        chosen = np.asarray(history)[best * len(one) : (best + 1) * len(one)]
        curves.update({f"fold {f + 1}": h for f, h in enumerate(chosen[:-1])})
        curves["all rows"] = chosen[-1]
    return {
        "net": net(best * len(one) + cfg.folds),
        "in_mean": in_mean,
        "in_std": in_std,
        "out_scale": out_scale,
        "cv_xy": cv_err[best],
        "cv_mm": float(np.sqrt((cv_err[best] ** 2).mean()) * 1e3),  # per-axis rms
        "decay": float(wds[best]),
        "scores": scores,
    }


def data_part(px, target, seed: int) -> dict:
    """The data-driven part: an M3 on touches ``px`` (n, 2) -> ``target`` (n, 3) and its 5-fold
    cross-validation: ``model``, ``held`` (n, 2) [m] each touch's held-out x, y error and
    ``cv_mm`` (its per-axis rms)."""
    cv, model, _ = cross_validate_and_fit("m3", px, target, TrainConfig(), seed=seed)
    held = np.zeros((len(px), 2))
    for f, m in enumerate(cv.models[0]):
        sel = cv.folds == f
        held[sel] = target[sel, :2] - np.asarray(m(px[sel]))[:, :2]
    return {"model": model, "held": held, "cv_mm": float(np.sqrt(np.mean(held**2)) * 1e3)}


def mix_of(data: dict, physics_err, physics_mm: float) -> dict:
    """The mix's weight at the touches, with the physics' held-out errors ``physics_err``
    (n, 2) [m] (per-axis rms ``physics_mm``): the ``b`` in [0.001, 0.999] of least held-out
    squared error of ``b physics + (1 - b) data`` (closed form), and the effective per-axis error
    ``mix_mm`` of the data part that gives it at a touch against ``physics_mm``
    (:mod:`jaxcal.models.m4`); with the held-out errors of the parts and the mix [mm]."""
    held = data["held"]
    gap = held - physics_err
    b = float(np.clip(np.sum(held * gap) / max(float(np.sum(gap**2)), 1e-30), 1e-3, 1 - 1e-3))
    mixed = b * physics_err + (1 - b) * held
    return {
        "mix_mm": physics_mm * float(np.sqrt(b / (1 - b))),
        "data_cv_xy_error_mm": float(np.linalg.norm(held, axis=1).mean() * 1e3),
        "physics_weight_at_touches": b,
        "mixed_cv_xy_error_mm": float(np.linalg.norm(mixed, axis=1).mean() * 1e3),
    }

"""Training M2 / M3 as the paper did: MSE, Adam (lr 1e-3, beta1 0.9, beta2 0.999, eps 1e-7),
200 epochs, batch 16, 5-fold cross-validation (Gavura et al., Sec. 3).

The whole of a cross-validation -- every fold and every seed -- is one jitted function: a
``lax.scan`` over the optimisation steps inside a ``vmap`` over (seed, fold) tasks. Each task
shuffles its own training rows every epoch (the last batch of an epoch may be short; steps past
a task's epoch end are skipped, so every task makes exactly ``ceil(n_train / 16)`` Adam steps per
epoch). The loss is the MSE of the standardised outputs (the model's own normalisation, from
the task's training rows).

Eagerly the training runs as few compiled programs as it can: the rows are padded to their fine
shape class (:func:`~jaxcal.kinematics.batching.batch_class`; padded rows are in no task's
training rows: no step, statistic or loss sees them), the step count and the chunk of epochs are
arguments of the compiled programs, not constants, and everything else happens on the host.
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxcal.errors import InvalidValueError, ShapeError, check_choice
from jaxcal.geometry.heights import HeightGrid
from jaxcal.kinematics.batching import batch_class
from jaxcal.models.inputs import host_array, pad_rows, to_device
from jaxcal.models.m2_m3 import OUT, _build, network, with_params


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    epochs: int = 200
    batch: int = 16
    lr: float = 1e-3
    b1: float = 0.9
    b2: float = 0.999
    eps: float = 1e-7
    folds: int = 5

    def __post_init__(self):
        for k in ("epochs", "batch", "folds"):
            if int(getattr(self, k)) < 1:
                raise InvalidValueError(f"TrainConfig.{k} must be >= 1, got {getattr(self, k)}")
        if self.folds == 1:
            raise InvalidValueError("TrainConfig.folds must be >= 2 (or use fit_final)")


def normalisation(X, Y, mask):
    """The standardisation of inputs ``X`` and outputs ``Y`` over the rows ``mask`` selects
    (weights): their means and standard deviations (at least 1e-9)."""
    w = mask[:, None] / jnp.maximum(mask.sum(), 1)
    xm, ym = (X * w).sum(0), (Y * w).sum(0)
    xs = jnp.sqrt(((X - xm) ** 2 * w).sum(0))
    ys = jnp.sqrt(((Y - ym) ** 2 * w).sum(0))
    return {
        "in_mean": xm,
        "in_std": jnp.maximum(xs, 1e-9),
        "out_mean": ym,
        "out_std": jnp.maximum(ys, 1e-9),
    }


def _task_key(seed, fold):
    """``fold_in(PRNGKey(seed), fold)``, or ``PRNGKey(seed)`` itself where ``fold < 0``."""
    base = jax.random.PRNGKey(seed)
    return jnp.where(fold >= 0, jax.random.fold_in(base, jnp.maximum(fold, 0)), base)


@functools.partial(jax.jit, static_argnames=("kind", "cfg"))
def _init_tasks(kind, cfg: TrainConfig, seeds, folds, X, Y, train_mask):
    """Each task's start: MLP parameters, optimiser state, its rows' stats, and one shuffle key
    per epoch (T, epochs, 2); task t's key is :func:`_task_key` of (seeds[t], folds[t])."""
    opt = optax.adam(cfg.lr, b1=cfg.b1, b2=cfg.b2, eps=cfg.eps)

    def one_task(seed, fold, mask):
        k_init, k_shuffle = jax.random.split(_task_key(seed, fold))
        params = eqx.partition(network(kind, k_init, X.dtype), eqx.is_array)[0]
        stats = normalisation(X, Y, mask)
        return params, opt.init(params), stats, jax.random.split(k_shuffle, cfg.epochs)

    return jax.vmap(one_task)(seeds, folds, train_mask)


@functools.partial(jax.jit, static_argnames=("kind", "cfg", "chunk"))
def _run_epochs(kind, cfg: TrainConfig, chunk, params, state, st, keys, start, n_steps, X, Y, mask):
    """Every task on, for the ``chunk`` epochs of ``keys`` (T, epochs, 2) from epoch
    ``start``, ``n_steps`` steps an epoch (the steps past them skipped). Returns (parameters,
    optimiser states, loss per epoch (T, chunk))."""
    dtype = X.dtype
    static = eqx.partition(network(kind, jax.random.PRNGKey(0), dtype), eqx.is_array)[1]
    opt = optax.adam(cfg.lr, b1=cfg.b1, b2=cfg.b2, eps=cfg.eps)
    n = X.shape[0]
    max_steps = -(-n // cfg.batch)
    epoch_keys = jax.lax.dynamic_slice_in_dim(keys, start, chunk, axis=1)

    def one_task(params, state, st, keys, mask):
        Xn = (X - st["in_mean"]) / st["in_std"]
        Yn = (Y - st["out_mean"]) / st["out_std"]
        n_train = mask.sum()

        def loss_fn(p, idx, valid):
            net = eqx.combine(p, static)
            pred = jax.vmap(net)(Xn[idx])
            se = jnp.sum((pred - Yn[idx]) ** 2, axis=-1) / Yn.shape[-1]
            return jnp.sum(se * valid) / jnp.maximum(valid.sum(), 1)

        def epoch(carry, ek):
            # this task's training rows in random order first, the rest after
            order = jnp.argsort(jnp.where(mask, jax.random.uniform(ek, (n,)), 2.0))

            def step(carry, s):
                params, state = carry
                pos = s * cfg.batch + jnp.arange(cfg.batch)
                idx = order[jnp.minimum(pos, n - 1)]
                valid = (pos < n_train).astype(dtype)
                loss, grads = eqx.filter_value_and_grad(loss_fn)(params, idx, valid)
                updates, new_state = opt.update(grads, state, params)
                new_params = eqx.apply_updates(params, updates)
                run = valid.sum() > 0  # past this task's epoch end: no step at all
                params = jax.tree.map(lambda a, b: jnp.where(run, a, b), new_params, params)
                state = jax.tree.map(lambda a, b: jnp.where(run, a, b), new_state, state)
                return (params, state), jnp.where(run, loss, 0.0)

            def maybe_step(carry, s):  # the steps past every task's epoch end: none
                skip = lambda c: (c, jnp.zeros((), dtype))  # noqa: E731
                return jax.lax.cond(s < n_steps, lambda c: step(c, s), skip, carry)

            carry, losses = jax.lax.scan(maybe_step, carry, jnp.arange(max_steps))
            n_run = jnp.ceil(n_train / cfg.batch)
            return carry, losses.sum() / n_run

        (params, state), history = jax.lax.scan(epoch, (params, state), keys)
        return params, state, history

    return jax.vmap(one_task)(params, state, st, epoch_keys, mask)


def epoch_chunk(epochs: int) -> int:
    """Epochs per compiled call: the largest divisor of ``epochs`` up to a tenth of them (so a
    progress display moves ten times; one compiled program for every call)."""
    top = max(1, epochs // 10)
    return max(d for d in range(1, top + 1) if epochs % d == 0)


def _train_rows(n: int) -> int:
    """The rows a training of ``n`` runs on: their fine shape class
    (:func:`~jaxcal.kinematics.batching.batch_class`), where padding changes no shuffle
    (partitionable threefry: a row's random number is the same in a longer draw)."""
    return batch_class(n, fine=True) if jax.config.jax_threefry_partitionable else n


def _train_tasks(kind, cfg: TrainConfig, tasks, X, Y, train_mask, progress=None):
    """Train one MLP per task. tasks: (seed, fold) of each task (its PRNG key
    :func:`_task_key`); X (n, 2); Y (n, k); train_mask (T, n) bool, host arrays; each epoch
    ``ceil(n_train / batch)`` steps. Returns (stacked MLP parameters, stacked stats, loss
    history (T, epochs), host). The epochs run in :func:`epoch_chunk` sized jitted calls;
    ``progress(epochs_done, epochs)`` after each."""
    if progress is not None:
        progress(0, cfg.epochs)
    rows = _train_rows(X.shape[0])
    X, Y = (jax.device_put(pad_rows(a, rows)) for a in (X, Y))
    mask = jax.device_put(pad_rows(np.asarray(train_mask, bool).T, rows).T)
    seeds, folds = (host_array(np.asarray(tasks, np.int64)[:, i]) for i in (0, 1))
    n_steps = int(np.ceil(np.asarray(train_mask).sum(1).max() / cfg.batch))
    params, state, st, epoch_keys = _init_tasks(kind, cfg, seeds, folds, X, Y, mask)
    chunk, history = epoch_chunk(cfg.epochs), []
    for start in range(0, cfg.epochs, chunk):
        params, state, h = _run_epochs(
            kind, cfg, chunk, params, state, st, epoch_keys, start, n_steps, X, Y, mask
        )
        history.append(h)
        if progress is not None:
            h.block_until_ready()  # JAX dispatches ahead: tell of epochs that have run
            progress(start + chunk, cfg.epochs)
    return params, st, np.concatenate([np.asarray(h) for h in history], axis=1)


def _check(kind, X, Y, grid):
    check_choice("model", kind, ("m2", "m3"))
    X = host_array(X)
    Y = host_array(Y)
    if X.ndim != 2 or X.shape[1] != 2 or Y.shape != (X.shape[0], OUT[kind]):
        raise ShapeError(
            f"{kind} training needs X (n, 2) px and Y (n, {OUT[kind]}) m; got {X.shape}, {Y.shape}"
        )
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise InvalidValueError("training data contain NaN (drop missed touches first)")
    if kind == "m2" and grid is None:
        raise InvalidValueError("m2 needs the height grid (its z comes from it)")
    return X, Y


def fold_of(n: int, folds: int, seed: int) -> np.ndarray:
    """Fold number of each of ``n`` rows: a seeded shuffle cut into ``folds`` near-equal parts."""
    perm = np.random.default_rng(seed).permutation(n)
    out = np.empty(n, int)
    out[perm] = np.arange(n) % folds
    return out


@dataclasses.dataclass
class CVResult:
    """Per (seed, fold): the held-out rows' error |model xy - target xy| [m] and the training loss
    history; ``models[s][f]`` the fitted modules."""

    seeds: tuple[int, ...]
    folds: np.ndarray  # (n,) fold of each row
    heldout_err_m: np.ndarray  # (S, n): error of each row in the fold that held it out
    history: np.ndarray  # (S, F, epochs)
    models: list

    @property
    def mean_err_m(self) -> float:
        return float(self.heldout_err_m.mean())


def assemble(kind, static_params, st, grid, index):
    """The model of ``kind`` from entry ``index`` of stacked network parameters and
    normalisations ``st`` (the stacked training's tasks), on the height ``grid``."""
    params = jax.tree.map(lambda a: to_device(np.asarray(a)[index]), static_params)
    stats = {k: np.asarray(v)[index] for k, v in st.items()}
    dtype = stats["in_mean"].dtype
    return _build(kind, with_params(kind, params, dtype), stats, grid, dtype)


def _heldout(kind, params, st, grid, X, Y, folds, seeds, cfg, hist) -> CVResult:
    """The cross-validation's result from its tasks (seed-major, fold-minor) in ``params``;
    X, Y, hist host arrays."""
    params, st = jax.tree.map(np.asarray, (params, st))  # one copy to the host, not per task
    models, err = [], np.zeros((len(seeds), X.shape[0]))
    for si in range(len(seeds)):
        row = []
        for f in range(cfg.folds):
            m = assemble(kind, params, st, grid, si * cfg.folds + f)
            held = folds == f
            pred = np.asarray(m(X))[held]  # all rows: the program of any batch of n rows
            err[si, held] = np.linalg.norm(pred[:, :2] - Y[held, :2], axis=1)
            row.append(m)
        models.append(row)
    history = hist[: len(seeds) * cfg.folds].reshape(len(seeds), cfg.folds, -1)
    return CVResult(seeds, folds, err, history, models)


def cross_validate(
    kind: str,
    X,
    Y,
    cfg: TrainConfig = TrainConfig(),
    seeds=(0,),
    grid: HeightGrid | None = None,
    fold_seed: int = 0,
    groups=None,
) -> CVResult:
    """``cfg.folds``-fold cross-validation of ``kind`` on touch pixels X -> targets Y, for each
    seed, every fold of every seed in one vmapped training. ``groups`` (n,): a label per row
    (e.g. its session) instead of random folds: each label's rows are one fold (in the order
    the labels first appear), held out together."""
    X, Y = _check(kind, X, Y, grid)
    n = X.shape[0]
    if groups is None:
        folds = fold_of(n, cfg.folds, fold_seed)
    else:
        groups = np.asarray(groups)
        if groups.shape != (n,):
            raise ShapeError(f"groups must have one label per row ({n},), got {groups.shape}")
        labels = list(dict.fromkeys(groups.tolist()))
        if len(labels) < 2:
            raise InvalidValueError("groups must hold at least 2 labels (one is held out)")
        folds = np.array([labels.index(g) for g in groups.tolist()])
        cfg = dataclasses.replace(cfg, folds=len(labels))
    seeds = tuple(int(s) for s in seeds)
    masks = np.array([[folds != f for f in range(cfg.folds)] for _ in seeds]).reshape(-1, n)
    tasks = [(s, f) for s in seeds for f in range(cfg.folds)]
    params, st, hist = _train_tasks(kind, cfg, tasks, X, Y, masks)
    return _heldout(kind, params, st, grid, X, Y, folds, seeds, cfg, hist)


def fit_final(
    kind: str, X, Y, cfg: TrainConfig = TrainConfig(), seed: int = 0, grid: HeightGrid | None = None
):
    """The deployed model: trained on every row (same schedule as a fold)."""
    X, Y = _check(kind, X, Y, grid)
    mask = np.ones((1, X.shape[0]), bool)
    params, st, hist = _train_tasks(kind, cfg, [(seed, -1)], X, Y, mask)
    return assemble(kind, params, st, grid, 0), hist[0]


def cross_validate_and_fit(
    kind: str,
    X,
    Y,
    cfg: TrainConfig = TrainConfig(),
    seed: int = 0,
    grid: HeightGrid | None = None,
    progress=None,
):
    """:func:`cross_validate` (one seed, folds of seed 0) and :func:`fit_final` in one vmapped
    training: each fold and the deployed model are the same tasks as there (a fold's steps past
    its own epoch end are skipped, so the longer step count of the all-rows task changes
    nothing). ``progress(epochs_done, epochs)`` as the training goes. Returns (CV result,
    deployed model, its loss history)."""
    X, Y = _check(kind, X, Y, grid)
    n = X.shape[0]
    folds = fold_of(n, cfg.folds, 0)
    masks = np.array([folds != f for f in range(cfg.folds)] + [np.ones(n, bool)])
    tasks = [(seed, f) for f in range(cfg.folds)] + [(seed, -1)]
    params, st, hist = _train_tasks(kind, cfg, tasks, X, Y, masks, progress)
    res = _heldout(kind, params, st, grid, X, Y, folds, (seed,), cfg, hist)
    return res, assemble(kind, params, st, grid, cfg.folds), hist[cfg.folds]

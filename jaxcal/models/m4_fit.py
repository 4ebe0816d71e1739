"""Training M4 from a calibration dataset: refine, invert the physics, learn its residual.

1. The kinematic refinement (:func:`jaxcal.refine.noise.fit_with_noise`) on the dataset's touches
   as functions of the joint *goals* by default (M4 aims from goals: what a controller knows
   before the move), with its posterior covariance (:func:`jaxcal.refine.observe.observe`) and
   the scatter it leaves (:func:`jaxcal.refine.errormap.fit_scatter_mm`).
2. The physics' target ``C_phys(px)`` at every touch (:meth:`M4Physics.invert`), and the residual
   ``r = C_S - C_phys`` against the target that produced the touch.
3. The residual network: MLP 2-32-3 (tanh), full-batch Adam with decoupled weight decay toward
   zero (Optax ``adamw``), outputs in units of the residual's rms per axis; its error ``e`` from a
   5-fold cross-validation (every fold in one vmapped, jitted run).
"""

from __future__ import annotations

import dataclasses
import functools
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from scipy.spatial import cKDTree

from jaxcal.data.dataset import CalibrationDataset
from jaxcal.errors import InvalidValueError, require_float64
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.kinematics.reach import PRESS_M
from jaxcal.models.m4 import HIDDEN, M4, Physics, residual_mlp
from jaxcal.models.train import fold_of
from jaxcal.refine.data import screen_guess_of, touches_of, usable_rows
from jaxcal.refine.errormap import fit_scatter_mm
from jaxcal.refine.groups import DEFAULT_GROUPS
from jaxcal.refine.iterations import IterationLog
from jaxcal.refine.noise import fit_with_noise
from jaxcal.refine.observe import observe
from jaxcal.refine.touch_model import ResidualSettings, TouchModel
from jaxcal.robot.description import RobotDescription, load_recorded


@dataclasses.dataclass(frozen=True)
class ResidualConfig:
    """The residual network (2 -> ``hidden`` -> 3, tanh) and its training: ``steps`` full-batch
    Adam steps at ``lr`` with
    decoupled weight decay (toward zero), the decay chosen among ``weight_decays`` by a
    ``folds``-fold cross-validation (all of it one vmapped run)."""

    steps: int = 1000
    lr: float = 3e-3
    weight_decays: tuple[float, ...] = (0.01, 0.1, 1.0, 10.0)
    folds: int = 5
    hidden: int = HIDDEN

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


#: the physics (and its compiled inversion) per model structure in this process: refits of the
#: same structure (cross-validation folds, repeated collections) reuse them
_PHYSICS: dict = {}


#: what M4's physics fits unless told otherwise: the refinement's groups, and the joints' gains
#: and the links' origins too. A calibrated robot's own errors include both, and the twin's
#: profiles draw them: with them, M4 on 40 touches of the default twin measured 3.05 mm
#: against 3.38 mm without, and 5.08 / 7.24 mm against 5.54 / 8.48 mm on two severity-2
#: profiles (seeds 12, 13), closed loop on 250 new targets.
M4_GROUPS = (*DEFAULT_GROUPS, "joint_gain_error", "body_offset")


def m4_groups(joints: str = "goal", groups=None) -> tuple[str, ...]:
    """The groups M4's refinement fits: ``groups`` (default :data:`M4_GROUPS`), without
    ``servo_blend`` when it aims from the joint goals (``joints="goal"``)."""
    groups = tuple(groups or M4_GROUPS)
    return tuple(g for g in groups if g != "servo_blend") if joints == "goal" else groups


@functools.cache
def _robot(description: RobotDescription):
    """The robot model of every M4 fit of one robot in this process: the fits of one screen
    guess on one robot share their compiled refinement (a cross-validation's folds;
    :mod:`jaxcal.refine.solve`)."""
    return description.model()


def _physics(model: TouchModel, guess: ScreenFrame, press_m: float):
    key = (
        model.groups,
        json.dumps(guess.to_dict(), sort_keys=True),
        float(press_m),
    )  # the residual settings (touch noise) do not change the physics
    if key not in _PHYSICS:
        physics = Physics(model, guess, press_m=press_m)
        _PHYSICS[key] = (physics, jax.jit(physics.invert))
    return _PHYSICS[key]


def _rows(ds: CalibrationDataset) -> np.ndarray:
    """Touched rows with a pixel and a full target (the residual's training rows)."""
    return (
        (ds.status == "touch")
        & np.all(np.isfinite(ds.c_r), axis=1)
        & np.all(np.isfinite(ds.c_s), axis=1)
    )


def fit_m4(
    ds: CalibrationDataset,
    *,
    groups=None,
    joints: str = "goal",
    seed: int = 0,
    press_m: float = PRESS_M,
    cfg: ResidualConfig = ResidualConfig(),
    print_fn=None,
    curves: dict | None = None,
    progress=None,
    iterations: IterationLog | None = None,
) -> tuple[M4, dict]:
    """(the M4 model, a report) from a calibration dataset with read-back joints (a jaxcal
    collection, or the real NICO 2-s runs through :func:`jaxcal.data.dataset.from_nico`).

    ``curves``: a dict filled with the residual network's loss per step (full batch: one step
    is one epoch) of the chosen weight decay's folds (``"fold 1"`` ..) and of the deployed
    network (``"all rows"``). ``progress(step, done, total)``: told of the refinement's
    iterations and the residual training. ``iterations``: an
    :class:`~jaxcal.runs.refine_job.IterationLog` that gets every refinement iteration (to record
    them). With either, the refinement's second fit is driven step by step
    (:meth:`~jaxcal.refine.solve.Refinement.iterate`, the same fit: its parameters agree with
    the one-call fit's to 1e-6, tests/refine/test_refine_job.py)."""
    require_float64("fitting m4 (its refinement)")
    rows = _rows(ds) & usable_rows(ds)
    if rows.sum() < 10:
        raise InvalidValueError(
            f"m4 needs >= 10 touches with pixels, targets and read-back joints; these data have "
            f"{int(rows.sum())}"
        )
    robot = _robot(load_recorded(ds.meta))
    guess = screen_guess_of(ds)
    groups = m4_groups(joints, groups)
    data = touches_of(ds, usable_rows(ds), robot=robot, joints=joints)
    if iterations is None and progress is not None:
        iterations = IterationLog(data, progress=progress)
    ref, fit = fit_with_noise(robot, guess, groups, data, ResidualSettings(), iterations)
    theta = {g: jnp.asarray(v) for g, v in fit.theta.items()}
    obs = observe(ref, theta, data)
    scatter = fit_scatter_mm(ref, theta, data)
    physics, invert = _physics(ref.model, guess, press_m)

    px = jnp.asarray(ds.c_r[rows], jnp.float64)
    target = np.asarray(ds.c_s[rows], float)
    P = physics.points(theta, px)
    C0, _, miss0, _ = invert(theta, P, jnp.zeros(3))
    settled = np.asarray(miss0) < 1e-4
    offset = np.median(np.asarray(C0 - P)[settled], axis=0) if settled.any() else np.zeros(3)
    C, _, miss, _ = invert(theta, P, jnp.asarray(offset))
    r = target - np.asarray(C)

    n = len(r)
    in_mean, in_std = np.asarray(px).mean(0), np.maximum(np.asarray(px).std(0), 1.0)
    out_scale = np.maximum(np.sqrt((r**2).mean(0)), 1e-4)
    Xn = (np.asarray(px) - in_mean) / in_std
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
    static = eqx.partition(residual_mlp(jax.random.PRNGKey(0), px.dtype, cfg.hidden), eqx.is_array)[
        1
    ]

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
    cv_xy = cv_err[best]
    final = net(best * len(one) + cfg.folds)
    if curves is not None:
        chosen = np.asarray(history)[best * len(one) : (best + 1) * len(one)]
        curves.update({f"fold {f + 1}": h for f, h in enumerate(chosen[:-1])})
        curves["all rows"] = chosen[-1]
    cv_mm = float(np.sqrt((cv_xy**2).mean()) * 1e3)  # per-axis rms
    tree = cKDTree(np.asarray(px))
    d, _ = tree.query(np.asarray(px), k=2)
    length_px = float(np.median(d[:, 1]))

    model = M4(
        theta=theta,
        cov=jnp.asarray(obs.covariance),
        physics_mm=jnp.asarray(float(np.sqrt((r[:, :2] ** 2).mean())) * 1e3),
        mlp=final,
        in_mean=jnp.asarray(in_mean),
        in_std=jnp.asarray(in_std),
        out_scale=jnp.asarray(out_scale),
        touch_px=px,
        offset_m=jnp.asarray(offset),
        length_px=jnp.asarray(length_px),
        cv_mm=jnp.asarray(cv_mm),
        physics=physics,
    )
    phys_xy = np.linalg.norm(r[:, :2], axis=1) * 1e3
    report = {
        "kind": "m4",
        "n_train": int(n),
        "refinement": {
            "groups": list(ref.model.groups),
            "joints": joints,
            "converged": bool(fit.converged),
            "steps": int(fit.steps),
            "noise_mm": ref.model.settings.noise_mm,
            "scatter_mm": scatter,
            "condition_number": obs.condition_number,
        },
        "physics_xy_error_mm": float(phys_xy.mean()),
        "physics_unsettled": int((np.asarray(miss) > 1e-3).sum()),
        "residual_cv_xy_error_mm": float(np.linalg.norm(cv_xy, axis=1).mean() * 1e3),
        "residual_cv_mm_per_axis": cv_mm,
        "length_px": length_px,
        "offset_mm": (np.asarray(offset) * 1e3).tolist(),
        "weight_decay": float(wds[best]),
        "residual_cv_xy_error_mm_per_decay": dict(
            zip([f"{w:g}" for w in wds], [x * 1e3 for x in scores], strict=True)
        ),
        "hyper": {**dataclasses.asdict(cfg), "activation": "tanh"},
    }
    if print_fn:
        print_fn(
            f"m4: physics {report['physics_xy_error_mm']:.2f} mm on its touches, residual "
            f"cross-validated {report['residual_cv_xy_error_mm']:.2f} mm"
        )
    return model, report

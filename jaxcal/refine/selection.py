"""The selection step of an active collection (:mod:`jaxcal.runs.active`): which screen point
to touch next, so that its touch teaches the current fit the most (optimal experimental design
on the identification Jacobian).

The step (:func:`score_candidates`, pure and jitted) sees the current fit through the
posterior covariance ``C`` of its fitted parameters and, at each candidate pixel, the Jacobian
``G_c`` (2, p) of the touch it would make [mm] (:func:`jaxcal.refine.errormap.touch_jacobian`,
the error map's). A touch there adds the rows ``G_c / s`` (``s`` the fit's touch noise [mm]) to
the information:

- ``"d_optimal"`` (default): the gain ``log det(I + G_c C G_c' / s^2)`` [nats] of
  ``log det`` of the information (the matrix determinant lemma turns the p x p determinant into
  this 2 x 2 one). It weighs both touch axes and every parameter the touch moves, does not
  depend on the parameters' units, and shrinks the volume of the posterior: the classical
  criterion of identification. The default for these reasons.
- ``"max_error"``: the largest predicted 95 % error of the candidate's touch (``G_c C G_c'``
  plus the fit's scatter) [mm]: touch where the fit knows least where the finger will land.
  For 2-row candidates both rank alike where one direction of ``G_c C G_c'`` dominates
  (``log(1 + l1 / s^2)`` and ``l1`` grow together); D-optimal also rewards a second uncertain
  direction, and weighs a direction by how far it stands above the noise rather than in mm.
- ``"mean_error"`` (I-optimal): how much the touch lowers the error map's mean predicted
  variance ``mean_k tr(G_k C G_k')`` [mm^2] over the reachable candidates: the figure a
  closed-loop evaluation measures, rather than the parameters' volume (D-optimal spends
  touches on parameters, such as the servo terms, that move the map little).

A touch at ``c`` brings ``G_c C G_c'`` below ``s^2`` once the refit sees its rows, so ``c``
scores lower from then on; but once the fit is good to about its noise, the same few points
stay the most informative and are chosen again and again (optimal designs replicate their
support points), while what the model does not explain repeats at a spot (on the twin,
targets 7 mm apart differ in their residual by 2.8 mm only, BENCHMARKS.md) and a second touch
there teaches less than the model believes. :mod:`jaxcal.runs.active` therefore leaves out
candidates within ``min_gap_mm`` of an earlier touch.

Two postures per candidate: the rows a touch adds are predicted at the joint goals the
procedure will touch it with (its finger-down IK of the located point, known before the touch)
with the servo shortfall of the nearest earlier touch (:meth:`ActiveSelector.touch_rows`); the
error map is taken at the posture the refined model would aim there with. The arm has more
joints than a point has coordinates and the two postures can differ by several degrees, which
changes how the fingertip and the joint offsets show in a touch; and without the shortfall a
touch would seem to pin the joint offsets apart from the servo terms, which one touch cannot
(the same spot would then be chosen again and again).
"""

from __future__ import annotations

import functools
import hashlib

import jax
import jax.numpy as jnp
import numpy as np

from jaxcal.errors import InvalidValueError, check_choice
from jaxcal.refine.errormap import (
    glass_postures,
    posture_rows,
    predicted_error,
    scatter_mm,
    touch_jacobian,
)
from jaxcal.refine.noise import refit_at_noise
from jaxcal.refine.solve import FitOutput, Refinement
from jaxcal.refine.touch_model import TouchData, TouchModel, gravity_torques

CRITERIA = ("d_optimal", "max_error", "mean_error")


@functools.partial(jax.jit, static_argnames="criterion")
def score_candidates(
    G_touch, G_map, valid, allowed, covariance, noise_mm, scatter, criterion: str = "d_optimal"
):
    """Score every candidate and pick the best. ``G_touch`` (k, 2, p): d touch [mm] /
    d parameters at the posture each candidate would be touched with (the rows its touch adds);
    ``G_map`` (k, 2, p): the same at the posture the refined model would aim there with (the
    error map's); ``valid`` (k,) bool: the map's points; ``allowed`` (k,) bool: those that may
    be chosen; ``covariance`` (p, p) of the parameters; the fit's touch noise ``noise_mm`` and
    scatter ``scatter`` [mm].

    Returns (best index, score (k,) (``-inf`` where not allowed; nats or mm, see the module
    docstring), the predicted 95 % error (k,) [mm] now, and after the best candidate's touch:
    with ``C - C g' (g C g' + s^2 I)^-1 g C``, the posterior with its rows ``g`` added, no
    refit)."""
    check_choice("selection criterion", criterion, CRITERIA)
    _, p95 = predicted_error(G_map, covariance, scatter)
    if criterion == "d_optimal":
        A = jnp.einsum("kip,pq,kjq->kij", G_touch, covariance, G_touch)  # [mm^2]
        score = jnp.linalg.slogdet(jnp.eye(2) + A / noise_mm**2)[1]
    elif criterion == "max_error":
        score = predicted_error(G_touch, covariance, scatter)[1]
    else:  # the mean over the map of tr(G C G'), and how much the touch's rows lower it
        w = valid / jnp.maximum(jnp.sum(valid), 1)
        M = jnp.einsum("k,kip,kiq->pq", w, G_map, G_map)
        CG = jnp.einsum("pq,kiq->kpi", covariance, G_touch)  # C g' (k, p, 2)
        inno_k = jnp.einsum("kip,kpj->kij", G_touch, CG) + noise_mm**2 * jnp.eye(2)
        drop = jnp.linalg.solve(inno_k, jnp.einsum("kpi,pq,kqj->kij", CG, M, CG))
        score = jnp.trace(drop, axis1=1, axis2=2)
    score = jnp.where(valid & allowed, score, -jnp.inf)
    best = jnp.argmax(score)
    g = G_touch[best]
    gain = covariance @ g.T  # (p, 2)
    inno = g @ gain + noise_mm**2 * jnp.eye(2)
    after = covariance - gain @ jnp.linalg.solve(inno, gain.T)
    _, p95_after = predicted_error(G_map, after, scatter)
    return best, score, p95, p95_after


def candidate_pixels(resolution_px, shape: tuple[int, int], margin_px: float) -> np.ndarray:
    """A ``shape`` = (gx, gy) pixel grid over a panel of ``resolution_px``, ``margin_px``
    inside its edges: (gx * gy, 2) [px], row by row."""
    gx, gy = (int(n) for n in shape)
    if gx < 2 or gy < 2:
        raise InvalidValueError(f"the candidate grid needs at least 2 x 2 points, got {shape}")
    w, h = resolution_px
    X, Y = np.meshgrid(
        np.linspace(margin_px, w - margin_px, gx), np.linspace(margin_px, h - margin_px, gy)
    )
    return np.c_[X.ravel(), Y.ravel()]


def candidate_grid(ws, frame, shape: tuple[int, int], margin_px: float):
    """The candidates: :func:`candidate_pixels` over ``frame``'s panel, and which of them lie
    ``margin_px`` inside the located workspace ``ws`` (gx * gy,) bool. The grid keeps its size
    whatever is reachable (a fixed shape to compile)."""
    px = candidate_pixels(frame.resolution_px, shape, margin_px)
    valid = np.asarray(ws.contains(px, margin_px), bool)
    if not valid.any():
        raise InvalidValueError(
            f"no point of the {shape[0]} x {shape[1]} candidate grid lies {margin_px:g} px "
            "inside the workspace: use a finer grid (candidates)"
        )
    return px, valid


def fingerprint(px) -> str:
    """A short hash of a candidate set (what a resumed run checks its own against)."""
    return hashlib.sha256(np.ascontiguousarray(np.asarray(px, np.float64)).tobytes()).hexdigest()[
        :16
    ]


def padded(data: TouchData, size: int) -> TouchData:
    """``data`` with rows appended up to ``size`` (copies of its first row, weight 0: they add
    nothing to a fit), so that fits of growing data sets share one compiled shape."""
    n = data.n_rows
    if n > size:
        raise InvalidValueError(f"{n} rows do not fit the padded size {size}")

    def pad(a):
        return jnp.concatenate([a, jnp.repeat(a[:1], size - n, axis=0)])

    return TouchData(
        q=pad(data.q),
        px=pad(data.px),
        touched=pad(data.touched),
        weight=jnp.concatenate([data.weight, jnp.zeros(size - n)]),
        q_goal=pad(data.q_goal),
        tau=pad(data.tau),
    )


#: refinements compiled in this process, per screen guess and groups (a fit compiles in tens
#: of seconds; runs on the same located screen, e.g. a resumed one, reuse it)
_REFINEMENTS: dict = {}


def _refinement(robot, guess, groups) -> Refinement:
    key = (
        str(getattr(robot, "source", "")),
        np.asarray(guess.origin, float).tobytes(),
        np.asarray(guess.u, float).tobytes(),
        np.asarray(guess.v, float).tobytes(),
        tuple(guess.resolution_px),
        tuple(groups) if groups is not None else None,
    )
    if key not in _REFINEMENTS:
        _REFINEMENTS[key] = Refinement(TouchModel(robot, guess, groups=groups))
    return _REFINEMENTS[key]


def information(refinement: Refinement, theta: dict, data: TouchData, priors: dict) -> jax.Array:
    """``J' J`` (p, p) of the fit's whole residual vector (touch and prior rows, in noise and
    prior units) over the fitted groups at ``theta``: the information whose inverse is the
    posterior covariance. Pure JAX (:meth:`Refinement.residual_jacobian` is its host form)."""
    m = refinement.model
    fixed = {g: theta[g] for g in theta if g not in m.groups}

    def residuals(x):
        return m.residuals(refinement.unflatten(x), data, priors, fixed)

    J = jax.jacfwd(residuals)(refinement.flatten(theta))
    return J.T @ J


class ActiveSelector:
    """The per-touch step of an active collection, compiled once: refit the touches so far,
    the posterior covariance, the candidates' postures and Jacobians, the scores.

    The covariance is ``(J' J)^-1`` with the touches in units of the fit's own noise estimate,
    without :func:`jaxcal.refine.observe.observe`'s reduced chi-square factor: its degrees of
    freedom (rows less parameters) leave the priors out, and while the touches are fewer than
    the parameters the factor grows with every touch, so that a touched point would look no
    better known than before.

    Args:
        robot: the simulator's robot model; ``guess``: the located screen (the refinement's
            screen guess, :func:`jaxcal.refine.data.screen_guess_of`); ``groups``: what to fit.
        size: the most rows a step will see (the budget): the data are padded to it with zero
            weights, so that nothing recompiles as the touches grow.
        candidates_px (k, 2), valid (k,): the candidate grid (:func:`candidate_grid`);
            ``q_touch`` (k, n) [rad]: the joint goals the procedure would touch each with
            (its finger-down IK of the located point): the touch's rows are taken there.
    """

    def __init__(
        self, robot, guess, groups, size: int, candidates_px, valid, q_touch, criterion: str
    ):
        self.criterion = check_choice("selection criterion", criterion, CRITERIA)
        self.refinement = ref = _refinement(robot, guess, groups)
        self.size = int(size)
        self.px = np.asarray(candidates_px, float)
        self.valid = np.asarray(valid, bool)
        self.q_touch = np.asarray(q_touch, float)
        self.tau = gravity_torques(robot, self.q_touch)
        self.jacobian = jax.jit(functools.partial(touch_jacobian, ref))
        self.information = jax.jit(functools.partial(information, ref))
        self.scatter = jax.jit(functools.partial(scatter_mm, ref.model))

    def fit(self, data: TouchData) -> tuple[Refinement, FitOutput, TouchData]:
        """(refinement at the estimated noise, its fit, the padded data): a fit at 1 mm from
        the prior means, then again at the fit's own rms residual (as
        :func:`jaxcal.refine.noise.refit_at_noise`, on the one compiled fit). Always from the
        prior means, so a step depends on its touches only (a resumed run refits alike)."""
        data = padded(data, self.size)
        ref, fit = refit_at_noise(self.refinement, data, scatter=self.scatter)
        return ref, fit, data

    def touch_rows(self, data: TouchData) -> TouchData:
        """The rows each candidate's touch would add, as far as they are known before it: at
        its joint goals, with the servo shortfall (goal less read-back) of the touch of
        ``data`` nearest to it in joint goals (the shortfall follows the posture and the load,
        which change smoothly), and the gravity torques at the goals."""
        goal, read = np.asarray(data.q_goal), np.asarray(data.q)
        near = np.argmin(((self.q_touch[:, None] - goal[None]) ** 2).sum(axis=2), axis=1)
        q = self.q_touch - (goal - read)[near]
        ones = np.ones(len(q))
        return TouchData(
            q=jnp.asarray(q),
            px=jnp.zeros((len(q), 2)),
            touched=jnp.asarray(ones),
            weight=jnp.asarray(ones),
            q_goal=jnp.asarray(self.q_touch),
            tau=jnp.asarray(self.tau),
        )

    def step(self, data: TouchData, allowed=None) -> dict:
        """Refit on ``data`` and score the candidates (those of ``allowed`` (k,) bool, default
        all valid ones). Returns the step's figures (JSON-ready):
        ``candidate`` (index) and ``px`` of the best, its ``value``; the map's predicted 95 %
        error [mm] now and after that touch (``p95_before_mm``, ``p95_after_mm``: median and
        worst over the reachable candidates) and per candidate (``map_p95_mm``, None where not
        reachable); ``noise_mm``, ``scatter_mm``, ``converged``."""
        rows = self.touch_rows(data)
        ref, fit, data = self.fit(data)
        theta = fit.theta
        info = np.asarray(self.information(theta, data, ref.prior_arrays()))
        cov = np.linalg.pinv(info, hermitian=True)
        scatter = float(self.scatter(theta, data))
        q, reached = glass_postures(ref, theta, self.px)
        ok = self.valid & reached
        if not ok.any():
            raise InvalidValueError("the refined model reaches none of the candidates")
        allowed = ok if allowed is None else np.asarray(allowed, bool) & ok
        allowed = allowed if allowed.any() else ok
        G_map = self.jacobian(theta, posture_rows(q))
        G_touch = self.jacobian(theta, rows)
        noise = ref.model.settings.noise_mm
        masks = jnp.asarray(ok), jnp.asarray(allowed)
        out = score_candidates(G_touch, G_map, *masks, cov, noise, scatter, self.criterion)
        best, score, before, after = (np.asarray(a) for a in out)
        best = int(best)
        if not (np.isfinite(score[best]) and np.all(np.isfinite(before[ok]))):
            raise InvalidValueError(
                f"the refit of {int(np.sum(np.asarray(data.weight) > 0))} touches gave no finite "
                f"scores (converged: {bool(fit.converged)}): nothing to choose from"
            )
        return {
            "candidate": best,
            "px": self.px[best].tolist(),
            "criterion": self.criterion,
            "value": float(score[best]),
            "p95_before_mm": _summary(before[ok]),
            "p95_after_mm": _summary(after[ok]),
            "map_p95_mm": [float(v) if k else None for v, k in zip(before, ok)],
            "noise_mm": float(noise),
            "scatter_mm": scatter,
            "converged": bool(fit.converged),
        }


def _summary(p95) -> dict:
    return {"median": float(np.median(p95)), "worst": float(np.max(p95))}

"""The touch noise a refinement weighs its residuals by, estimated by the fit itself: a first fit
at the model's ``noise_mm`` (1 mm by default), then the fit again from there at the per-axis rms
of its own touch residuals, so that the priors weigh against the data as they should, whatever
the robot's repeatability. One rule, in two forms: :func:`fit_with_noise` on the host (the
refinement job, M4, the online selection) and :func:`two_stage` as a pure function (``vmap``-ed
over a fleet)."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxcal.refine.errormap import scatter_mm
from jaxcal.refine.solve import FitOutput, Refinement
from jaxcal.refine.touch_model import TouchData, TouchModel

#: the noise estimate never goes below this [mm] (a noise-free twin would make it 0)
MIN_NOISE_MM = 0.05


def noise_estimate_mm(model: TouchModel, theta: dict, data: TouchData) -> jax.Array:
    """The touch noise [mm] a fit at ``theta`` shows on ``data``: its per-axis rms touch
    residual, at least :data:`MIN_NOISE_MM`. Pure JAX."""
    return jnp.maximum(scatter_mm(model, theta, data), MIN_NOISE_MM)


def second_start(model: TouchModel, init: dict, first_theta: dict) -> dict:
    """Where the second fit starts: ``init`` with the first fit's values of the fitted groups."""
    return {**init, **{g: first_theta[g] for g in model.groups}}


def refit_at_noise(refinement: Refinement, data: TouchData, scatter=None, iterations=None):
    """(refinement at the estimated noise, its fit) on the host: ``refinement`` fitted once,
    then again from there at the noise its fit shows (``scatter(theta, data)``: a jitted
    :func:`~jaxcal.refine.errormap.scatter_mm` of the caller's, else the eager one), driven
    step by step into ``iterations`` (an :class:`~jaxcal.runs.refine_job.IterationLog`) if given.
    The second fit reuses the first's compiled program (the noise is one of its arguments)."""
    first = refinement.fit(data)
    scatter = functools.partial(scatter_mm, refinement.model) if scatter is None else scatter
    noise = max(float(scatter(first.theta, data)), MIN_NOISE_MM)
    ref = refinement.with_noise(noise)
    init = second_start(ref.model, {}, first.theta)
    if iterations is None:
        return ref, ref.fit(data, init=init)
    fit = ref.iterate(data, init=init, callback=iterations(ref))
    iterations.finished(fit)
    return ref, fit


def fit_with_noise(robot, guess, groups, data, settings, iterations=None):
    """(refinement, fit) of ``groups`` on ``robot`` and the screen ``guess``, with the touch
    noise set to the fit's own (:func:`refit_at_noise` from a first fit at ``settings``'
    ``noise_mm``)."""
    first = Refinement(TouchModel(robot, guess, groups=groups, settings=settings))
    return refit_at_noise(first, data, iterations=iterations)


class TwoStageFit(eqx.Module):
    """A two-stage fit's result (arrays; batched under ``vmap``): the second fit, the noise it
    ran at [mm] and whether the first converged."""

    fit: FitOutput
    noise_mm: jax.Array
    first_converged: jax.Array


def two_stage(ref: Refinement):
    """The two fits as one pure function ``f(data, init, priors) -> TwoStageFit`` (the first at
    ``priors['noise_mm']``, the second at the noise its fit shows): it composes in ``jit`` and
    ``vmap`` (the fleet's)."""

    def both(data: TouchData, init: dict, priors: dict) -> TwoStageFit:
        first = ref.pure(data, init, priors)
        noise = noise_estimate_mm(ref.model, first.theta, data)
        start = second_start(ref.model, init, first.theta)
        second = ref.pure(data, start, {**priors, "noise_mm": noise})
        return TwoStageFit(second, noise, first.converged)

    return both

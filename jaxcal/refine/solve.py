"""The refinement's solver: Levenberg-Marquardt (optimistix) on the stacked touch residuals and
prior terms of a :class:`~jaxcal.refine.touch_model.TouchModel`, in float64.

:meth:`Refinement.fit` is the host entry; :attr:`Refinement.pure` is the same fit as one jitted
function of ``(data, init, priors)`` (pytrees of arrays) that ``jax.vmap`` maps over many robots,
bootstrap resamples (row weights) or priors in one call. The Jacobians are ``jax.jacfwd``
through our kinematics (optimistix's forward-mode default).
"""

from __future__ import annotations

import collections
import copy
import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx

from jaxcal.errors import InvalidValueError, check_choice, require_float64
from jaxcal.refine.groups import GROUPS, Prior, priors_of
from jaxcal.refine.touch_model import TouchData, TouchModel, prior_arrays
from jaxcal.robot.description import load_robot

#: how each Levenberg-Marquardt step solves its damped least-squares system
LINEAR_SOLVERS = ("qr", "cholesky")


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """Levenberg-Marquardt's stopping rule (relative and absolute, on the parameters and the
    cost), its step budget, and its linear solver: ``"qr"`` (QR of the damped Jacobian, the
    default) or ``"cholesky"`` (Cholesky of the damped normal equations: fewer operations per
    step, the condition number squared; the priors keep it bounded)."""

    rtol: float = 1e-10
    atol: float = 1e-10
    max_steps: int = 200
    linear_solver: str = "qr"

    def __post_init__(self):
        check_choice("linear solver", self.linear_solver, LINEAR_SOLVERS)

    def levenberg_marquardt(self) -> optx.LevenbergMarquardt:
        linear = lx.QR() if self.linear_solver == "qr" else lx.Normal(lx.Cholesky())
        return optx.LevenbergMarquardt(rtol=self.rtol, atol=self.atol, linear_solver=linear)


class FitOutput(eqx.Module):
    """What one fit gives (arrays; batched under ``vmap``). ``theta``: every group's value
    (fitted ones and the fixed ones at their prior mean); ``converged``: the solver met its
    tolerances within its step budget; ``cost``: half the squared norm of the residual vector
    (noise and prior units); ``steps``: LM steps taken."""

    theta: dict
    converged: jax.Array
    cost: jax.Array
    steps: jax.Array


#: the jitted programs (fit, residual Jacobian) of this process, shared by refinements that
#: would compile the same ones (the folds of a cross-validation each build their own, on one
#: robot and one screen guess): key -> (the robot, the programs); the oldest go first
_FITS: collections.OrderedDict = collections.OrderedDict()
SHARED_FITS_MAX = 16


def _fit_key(ref: Refinement) -> tuple:
    """What the compiled fit of ``ref`` depends on: its model's structure and constants (the
    robot, by identity, and the screen guess, by value) and the solver; not the touch noise,
    which is an argument (``priors['noise_mm']``)."""
    m = ref.model
    return (
        id(m.robot),
        type(m),
        m.structure_key(),
        dataclasses.replace(m.settings, noise_mm=1.0),  # any: the noise is an argument
        ref.solver,
    )


def _shared_programs(ref: Refinement) -> dict:
    """The jitted fit and residual Jacobian of ``ref``: those of an earlier refinement of the same
    key, or new ones (whose programs close over ``ref``'s model, equal to every later one's)."""
    key = _fit_key(ref)
    hit = _FITS.get(key)
    if hit is not None and hit[0] is ref.model.robot:
        _FITS.move_to_end(key)
        return hit[1]
    template = copy.copy(ref)  # its own model object: later changes to ``ref``'s do not reach it
    template.model = copy.copy(ref.model)
    programs = {"fit": jax.jit(template._fit), "jacobian": jax.jit(template._jacobian)}
    _FITS[key] = (ref.model.robot, programs)
    while len(_FITS) > SHARED_FITS_MAX:
        _FITS.popitem(last=False)
    return programs


class Refinement:
    """Fits ``model``'s groups to touches, with ``priors`` (default: the ``nico-right``
    description's, :func:`~jaxcal.refine.groups.priors_of`, for the model's joints and
    bodies)."""

    def __init__(
        self,
        model: TouchModel,
        priors: dict[str, Prior] | None = None,
        solver: SolverSettings | None = None,
    ):
        require_float64("the refinement")
        self.model = model
        if priors is None:  # the robot description's (a bare model: nico-right's)
            desc = model.robot.description or load_robot()
            priors = priors_of(desc, model.robot.n_joints, len(model.bodies))
        self.priors = priors
        model.check_priors(self.priors)
        self.solver = solver or SolverSettings()
        self._programs = _shared_programs(self)
        self.pure = self._programs["fit"]

    def _fit(self, data: TouchData, init: dict, priors: dict) -> FitOutput:
        m, s = self.model, self.solver
        fixed = {g: init[g] for g in GROUPS if g not in m.groups}
        y0 = {g: init[g] for g in m.groups}

        def fn(y, args):
            return m.residuals(y, *args)

        sol = optx.least_squares(
            fn,
            s.levenberg_marquardt(),
            y0,
            args=(data, priors, fixed),
            max_steps=s.max_steps,
            throw=False,
        )
        r = fn(sol.value, (data, priors, fixed))
        return FitOutput(
            theta={**fixed, **sol.value},
            converged=sol.result == optx.RESULTS.successful,
            cost=0.5 * jnp.sum(r * r),
            steps=sol.stats["num_steps"],
        )

    def iterate(self, data: TouchData, init: dict | None = None, callback=None) -> FitOutput:
        """The same fit as :meth:`fit`, its Levenberg-Marquardt steps driven from the host (each
        one jitted) so that ``callback(step, cost, theta)`` sees every iteration (progress,
        Rerun); step 0 is the start. Slower than :meth:`fit` by a host round trip a step."""
        if data.n_rows == 0:
            raise InvalidValueError("no touches to fit")
        init = self.initial() if init is None else {**self.initial(), **init}
        step_fns = self._steppers()
        priors = self.prior_arrays()
        fixed = {g: init[g] for g in GROUPS if g not in self.model.groups}
        args = (data, priors, fixed)
        y = {g: init[g] for g in self.model.groups}
        state = step_fns["init"](y, args)
        n, (done, result) = 0, step_fns["terminate"](y, args, state)
        if callback is not None:
            callback(0, float(step_fns["cost"](y, args)), {**fixed, **y})
        while not bool(done) and result == optx.RESULTS.successful and n < self.solver.max_steps:
            # as optimistix's own loop: the stopping test sees the new state and the old point
            y_new, state = step_fns["step"](y, args, state)
            done, result = step_fns["terminate"](y, args, state)
            y, n = y_new, n + 1
            if callback is not None:
                callback(n, float(step_fns["cost"](y, args)), {**fixed, **y})
        y = step_fns["postprocess"](y, args, state, result)
        converged = bool(done) and result == optx.RESULTS.successful
        return FitOutput(
            theta={**fixed, **y},
            converged=jnp.asarray(converged),
            cost=step_fns["cost"](y, args),
            steps=jnp.asarray(n),
        )

    def _steppers(self) -> dict:
        """The LM solver's init / step / terminate / postprocess, jitted: built once for every
        refinement that shares this one's compiled fit (:func:`_shared_programs`)."""
        if "steps" not in self._programs:
            s = self.solver
            solver = s.levenberg_marquardt()
            m = self.model
            tags = frozenset()

            def fn(y, args):
                return m.residuals(y, *args), None

            def structs(y, args):
                return jax.eval_shape(fn, y, args)

            def init(y, args):
                f_struct, aux_struct = structs(y, args)
                return solver.init(fn, y, args, {}, f_struct, aux_struct, tags)

            def step(y, args, state):
                y, state, _ = solver.step(fn, y, args, {}, state, tags)
                return y, state

            def terminate(y, args, state):
                return solver.terminate(fn, y, args, {}, state, tags)

            def postprocess(y, args, state, result):
                return solver.postprocess(fn, y, None, args, {}, state, tags, result)[0]

            def cost(y, args):
                r = fn(y, args)[0]
                return 0.5 * jnp.sum(r * r)

            self._programs["steps"] = {
                "init": eqx.filter_jit(init),
                "step": eqx.filter_jit(step),
                "terminate": eqx.filter_jit(terminate),
                "postprocess": eqx.filter_jit(postprocess),
                "cost": eqx.filter_jit(cost),
            }
        return self._programs["steps"]

    def initial(self) -> dict:
        """The start of a fit: every group at its prior mean."""
        return {g: jnp.asarray(self.priors[g].mean, jnp.float64) for g in GROUPS}

    def prior_arrays(self) -> dict:
        """The priors and the model's touch noise as the arrays :attr:`pure` takes."""
        return prior_arrays(self.priors, self.model.settings.noise_mm)

    def with_noise(self, noise_mm: float) -> Refinement:
        """The same refinement at another touch noise, sharing the compiled fit and steps (the
        noise is an argument of them, not part of the compiled code)."""
        other = copy.copy(self)
        other.model = copy.copy(self.model)
        other.model.settings = dataclasses.replace(self.model.settings, noise_mm=noise_mm)
        return other

    def fit(self, data: TouchData, init: dict | None = None) -> FitOutput:
        """Fit to ``data`` from ``init`` (default: the prior means)."""
        if data.n_rows == 0:
            raise InvalidValueError("no touches to fit")
        if "gravity_compliance" in self.model.groups and not np.all(np.isfinite(data.tau)):
            raise InvalidValueError(
                "the gravity_compliance group needs the gravity torques: build the touches with "
                "TouchData.from_arrays(..., robot=robot)"
            )
        init = self.initial() if init is None else {**self.initial(), **init}
        return self.pure(data, init, self.prior_arrays())

    def flatten(self, theta: dict) -> jax.Array:
        """The fitted groups of ``theta`` as one vector (:meth:`TouchModel.flatten`)."""
        return self.model.flatten(theta)

    def unflatten(self, x) -> dict:
        """The inverse of :meth:`flatten` (:meth:`TouchModel.unflatten`)."""
        return self.model.unflatten(x)

    def residual_jacobian(self, theta: dict, data: TouchData) -> np.ndarray:
        """d residuals / d (the fitted groups, flattened by :meth:`flatten`) at ``theta``."""
        return np.asarray(self._programs["jacobian"](theta, data, self.prior_arrays()))

    def _jacobian(self, theta: dict, data: TouchData, priors: dict) -> jax.Array:
        m = self.model
        fixed = {g: theta[g] for g in GROUPS if g not in m.groups}

        def f(x):
            return m.residuals(self.unflatten(x), data, priors, fixed)

        return jax.jacfwd(f)(self.flatten(theta))

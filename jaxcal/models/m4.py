"""M4: the refined physics of the arm and the screen, plus a small learned residual.

The physics (a kinematic refinement, :mod:`jaxcal.refine`) says where the real fingertip goes for
given joint goals and where the screen is. M4 turns it around into what M1-M3 are, a map from a
wanted touch ``px`` to the simulator target ``C_S`` that the *nominal* simulator IK (the one the
user already runs) turns into joints that land the real finger there:

1. ``P(px)``: the refined screen's point, the pad's centre one pad radius above the glass and
   pressed ``press_m`` in (the procedure's touch targets are so);
2. ``C_S``: the root of ``FK_refined(IK_nominal(C)) = P``, by Newton steps whose Jacobian comes
   from the IK's implicit derivative, starting from ``C = P`` and keeping the best iterate. The
   nominal IK picks among postures by its start table, so its answer can jump between postures
   for nearby targets; where it does, the equation may have no exact root, and the best
   iterate's remaining miss (``miss_m``) counts in the predicted error;
3. a residual ``r(px)`` (an MLP 2-32-3, tanh, trained with Optax on what the physics leaves on the
   calibration touches, weight decay toward zero), blended by the physics' own uncertainty;
4. the data-driven part ``D(px)``: an M3 (px -> C_S, no physics) trained on the same touches,
   averaged with the physics' answer as the touches' held-out errors say.

The blend follows the two error estimates. The physics alone errs with per-axis variance
``V_p = G C G' / 2 + s^2`` (``C`` the parameters' posterior covariance, ``G`` how the touch
moves with them at that pixel, ``s`` the per-axis rms of what the physics leaves on the
calibration touches, in the targets' space). The residual network's own uncertainty grows away
from the touches, ``V_m = e^2 (exp(d^2 / 2 l^2) - 1)`` (``e`` its cross-validated per-axis
error, ``d`` the distance to the nearest calibration touch, ``l`` their typical spacing). The
residual's weight is ``w = V_p / (V_p + V_m)``: 1 at the touches, falling to 0 where the network
knows less than the physics; the predicted variance ``w e^2 + (1 - w) V_p`` runs from the
network's cross-validated error near the touches to the physics' own far from them, plus the
squared miss of the inversion.

The mix: the physics' answer gets the weight ``b = V_x / (V_x + V)`` (``V`` the variance
above), the data-driven part ``D`` the rest, with ``V_x = m^2 exp(h^2 / 2 l^2)``: ``h`` the
distance outside the convex hull of the touches, 0 inside it, where a network interpolates
between its touches as well as it does at them (it is outside, where it extrapolates, that it
fails). ``m`` is set by the touches' own evidence:
the weight ``b_0`` at the touches is the one of least held-out squared error of the mix over the
5-fold cross-validation of both parts (closed form; in [0.001, 0.999]), and ``m`` the value that
gives ``b_0`` at a touch. So what decides is the two parts' held-out errors on the calibration
touches (and how they correlate) and the refinement's posterior: over the calibrated area
their evidence sets the mix, beyond it the physics, which extrapolates, takes over. Where the
physics is wrong in a way the touches show, its held-out errors grow and the mix moves to the
data, never beyond it (``b >= 0``); where the data part adds nothing, ``b_0`` goes to 1.
Averaging cannot err by more than the worse part at a point (the error's norm is convex). On
the real NICO 2-s runs, each held out in turn (:mod:`jaxcal.experiments.sessions`), this M4
scored 4.40 mm against M3's 4.49 (the physics and residual alone, through the earlier IK:
4.40 as well, worse than M3 by 0.61 mm on its worst run against 0.31 with the mix through the
same IK; BENCHMARKS.md). The predicted error
``b sqrt(V) + (1 - b) e_d exp(h^2 / 4 l^2)`` (``e_d`` the data part's cross-validated
per-axis error) bounds the mix's rms (Minkowski's inequality: the two parts' errors are not
independent, both learnt from the same touches).
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxcal.errors import InvalidValueError, check_choice
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.kinematics import IKSolver
from jaxcal.kinematics.reach import IK_METHODS, PRESS_M, reach_for
from jaxcal.models.inputs import check_px_shape, outside_distance
from jaxcal.models.m2_m3 import M3
from jaxcal.models.m2_m3 import skeleton as net_skeleton
from jaxcal.refine.touch_model import ResidualSettings, TouchModel
from jaxcal.robot.description import load_recorded

#: the residual network's default width: 2 -> HIDDEN -> 3, tanh (real NICO 2-s rows, 5-fold held
#: out: 4.81 mm at 32 wide and 1000 steps, 4.9 mm at 64 and 2000)
HIDDEN = 32
#: Newton iterations of the physics inversion (each one nominal IK solve and its Jacobian)
ITERATIONS = 5
#: a Newton step is cut to this length [m] (the refined and nominal arms differ by centimetres)
MAX_STEP_M = 0.03
#: groups whose effect needs host computations (MuJoCo gravity torques): not in M4
HOST_GROUPS = ("gravity_compliance",)


class Physics:
    """The host-built, static part of M4: the refined touch model's structure, the nominal IK
    and the press depth. Its methods are pure JAX functions of ``theta`` (the refined
    parameters, leaves of :class:`M4`).

    The nominal IK is the solver ``ik`` of the procedure's
    :class:`~jaxcal.kinematics.reach.FingerReach` (:data:`~jaxcal.kinematics.reach.IK_METHODS`,
    the procedure's default first), the one whose targets the model's answers will be given
    to: :meth:`nominal_q`. The procedure also checks on the host that the palm stays above the
    finger and, for the few targets where it does not, solves again; that check cannot run
    inside a jitted function, so for those targets M4's posture (and its target) can differ
    from the procedure's."""

    def __init__(
        self,
        model: TouchModel,
        guess: ScreenFrame,
        press_m: float = PRESS_M,
        iterations: int = ITERATIONS,
        ik: str = IK_METHODS[0],
    ):
        check_choice("IK solver (ik)", ik, IK_METHODS)
        bad = [g for g in model.groups if g in HOST_GROUPS]
        if bad:
            raise InvalidValueError(
                f"m4 cannot use the parameter groups {bad} (their effect needs MuJoCo on the "
                f"host); valid: the other groups of jaxcal.refine.groups.GROUPS"
            )
        self.model, self.guess = model, guess
        self.press_m, self.iterations = float(press_m), int(iterations)
        self.ik = ik
        self.reach = reach_for(model.robot, ik=ik)
        s = self.reach.solver
        # the same solver without compaction: the same answer wherever the procedure's batched
        # solve converges, no answer depending on the rest of the batch, a third of the compile
        self.solver = IKSolver(
            s.fk,
            dataclasses.replace(s.options, compaction=False),
            rest_q=s.rest_q,
            limits=(s.lower, s.upper),
            start_table=self.reach.start_table,
        )
        self._posture = None if ik == "starts" else self.reach.posture_ik

    def nominal_q(self, C):
        """The joints (n, n_joints) the nominal IK gives for targets ``C`` (n, 3), pure JAX: the
        ``"starts"`` solver, or the ``"posture"`` one (also for ``"posture+starts"``, whose
        second try from the other solver's answer is a host step the jitted model cannot take:
        there the two may differ, on the few targets where posture alone keeps no finger
        down)."""
        if self._posture is None:
            return self.solver.solve(C).q
        return self._posture.solve_implicit(C)

    def points(self, theta: dict, px):
        """Where the refined fingertip must be for touches at ``px`` (n, 2): (n, 3) [m]."""
        o, R, pitch, skew = self.model.screen(theta)
        u = R[:, 0] * pitch[0]
        v = R[:, 1] * pitch[1] + R[:, 0] * skew * pitch[1]
        n = jnp.cross(u, v)
        n = n / jnp.linalg.norm(n)
        n = jnp.where(n[2] >= 0, n, -n)
        m = self.model
        return o + px[:, :1] * u + px[:, 1:2] * v + (m.pad_radius_m - self.press_m) * n

    def tip(self, theta: dict, C):
        """(refined fingertip (n, 3), joints (n, n_joints)) when the nominal IK aims at ``C``."""
        q = self.nominal_q(C)
        return self.model.fingertip(theta, q), q

    def invert(self, theta: dict, P, offset):
        """(C (n, 3), q (n, n_joints), miss (n,) [m], J (n, 3, 3)): the targets whose nominal IK
        puts the refined fingertip at ``P`` (n, 3), the best of the Newton iterates from two starts,
        ``C = P`` and ``C = P + offset`` (3,) (the typical ``C - P`` of the calibration
        touches: the nominal IK's start table, hence its posture, depends on where ``C``
        lies), with the Jacobian ``d FK_refined(IK_nominal(C)) / d C`` there. No derivative
        flows through the iterations (:meth:`target` attaches the implicit one)."""

        sg = jax.lax.stop_gradient
        theta, P, offset = sg(theta), sg(P), sg(offset)

        def newton(P, carry, _):
            C, best = carry
            (tip, q), J = _tip_and_jacobian(lambda c: self.tip(theta, c), C)
            miss = P - tip
            e = jnp.linalg.norm(miss, axis=-1)
            better = e < best[2]
            best = (
                jnp.where(better[:, None], C, best[0]),
                jnp.where(better[:, None], q, best[1]),
                jnp.where(better, e, best[2]),
                jnp.where(better[:, None, None], J, best[3]),
            )
            step = jnp.linalg.solve(J, miss[..., None])[..., 0]
            # a singular or wild Jacobian (a posture jump inside the step): the fixed point step
            ok = jnp.all(jnp.isfinite(step), axis=-1) & (jnp.linalg.norm(step, axis=-1) < 3 * e)
            step = jnp.where(ok[:, None], step, miss)
            norm = jnp.linalg.norm(step, axis=-1, keepdims=True)
            step = step * jnp.minimum(1.0, MAX_STEP_M / jnp.maximum(norm, 1e-12))
            return (C + step, best), None

        n = P.shape[0]
        # both starts in one batch (the posture the first finds may jump), the better kept
        P2 = jnp.concatenate([P, P])
        C0 = jnp.concatenate([P, P + offset])
        eye = jnp.broadcast_to(jnp.eye(3, dtype=P.dtype), (2 * n, 3, 3))
        nq = self.model.robot.n_joints
        best = (C0, jnp.zeros((2 * n, nq), P.dtype), jnp.full((2 * n,), jnp.inf), eye)
        (_, best), _ = jax.lax.scan(
            functools.partial(newton, P2), (C0, best), None, length=self.iterations
        )
        second = best[2][n:] < best[2][:n]
        return tuple(
            jnp.where(second.reshape((n,) + (1,) * (b.ndim - 1)), b[n:], b[:n]) for b in best
        )

    def target(self, theta: dict, px, offset):
        """(C (n, 3), q (n, n_joints), miss (n,) [m]) for pixels ``px`` (n, 2), with the implicit
        derivative ``dC = J^-1 (dP - d FK_refined)`` with respect to ``px`` and ``theta`` (the
        exact derivative of the root where the iteration settled, a first-order estimate where
        it did not)."""
        sg = jax.lax.stop_gradient
        P = self.points(theta, px)
        C, q, miss, J = self.invert(theta, P, offset)
        h = jnp.linalg.solve(J, (P - self.model.fingertip(theta, q))[..., None])[..., 0]
        return C + h - sg(h), q, miss

    def glass_mm(self, theta: dict, q):
        """Where the refined fingertip at joints ``q`` (n, n_joints) projects on the glass, in mm
        along the pixel axes (n, 2): what the parameters' covariance is propagated through."""
        px, _ = self.model.predict(theta, q)
        _, _, pitch, _ = self.model.screen(theta)
        return px * pitch * 1e3


def _tip_and_jacobian(f, C):
    """(f(C), d f_i / d C_i (n, 3, 3)) for a row-wise f of C (n, 3): three JVPs."""

    def jvp(e):
        return jax.jvp(f, (C,), (jnp.broadcast_to(e, C.shape),))

    outs, tangents = jax.vmap(jvp, out_axes=(None, -1))(jnp.eye(3, dtype=C.dtype))
    return outs, tangents[0]


class M4(eqx.Module):
    """Touch pixels (..., 2) -> simulator targets (..., 3) [m] (see the module docstring).

    Leaves: ``theta`` (the refined parameters, every group), ``cov`` (their posterior covariance
    over the fitted groups, in the refinement's flatten order), ``physics_mm`` (the per-axis rms
    of what the physics leaves on the calibration touches), the residual network with its input
    normalisation and output scale, ``touch_px`` (the calibration touches), ``offset_m`` (the
    second Newton start), ``length_px``, ``cv_mm``, the data-driven part ``data`` (an M3; None
    in files written before it: the physics' answer alone), its per-axis cross-validated error
    ``data_mm``, the mix's ``mix_mm`` (the module docstring's ``m``) and ``hull_px`` (the
    touches' convex hull, counter-clockwise). Static: the
    :class:`Physics` (rebuilt from the file's header on loading)."""

    theta: dict
    cov: Float[Array, "p p"]
    physics_mm: Float[Array, ""]
    mlp: eqx.nn.MLP
    in_mean: Float[Array, " 2"]
    in_std: Float[Array, " 2"]
    out_scale: Float[Array, " 3"]
    touch_px: Float[Array, "n 2"]
    offset_m: Float[Array, " 3"]
    length_px: Float[Array, ""]
    cv_mm: Float[Array, ""]
    physics: Physics = eqx.field(static=True)
    data: M3 | None = None
    data_mm: Float[Array, ""] | None = None
    mix_mm: Float[Array, ""] | None = None
    hull_px: Float[Array, "k 2"] | None = None

    def residual(self, px):
        """The residual network's correction (n, 3) [m] at pixels (n, 2)."""
        return jax.vmap(self.mlp)((px - self.in_mean) / self.in_std) * self.out_scale

    def physics_variance(self, q):
        """Per-axis variance [mm^2] (n,) of the physics' touch at joints ``q`` (n, n_joints): the
        parameters' posterior propagated to the glass, plus what it leaves on the touches."""
        theta = jax.lax.stop_gradient(self.theta)

        def glass(x, qi):
            th = {**theta, **self.physics.model.unflatten(x)}
            return self.physics.glass_mm(th, qi[None])[0]

        G = jax.vmap(jax.jacfwd(glass), in_axes=(None, 0))(
            self.physics.model.flatten(theta), q
        )  # (n, 2, p)
        cov_glass = jnp.einsum("nip,pq,niq->n", G, self.cov, G) / 2.0
        return cov_glass + self.physics_mm**2

    def predict(self, px, return_std: bool = False):
        """``C_S`` (..., 3) [m]; with ``return_std``, also the predicted per-axis standard
        deviation of the touch around the wanted point (..., ) [m] (the 2-D rms error is
        ``sqrt(2)`` times it) and the blend weight of the residual (..., )."""
        px = check_px_shape(px)
        lead = px.shape[:-1]
        flat = px.reshape(-1, 2).astype(self.in_mean.dtype)
        out, var_mm2, w, _ = self._parts(flat)
        if not return_std:
            return out.reshape(*lead, 3)
        std_m = jnp.sqrt(var_mm2) * 1e-3
        return out.reshape(*lead, 3), std_m.reshape(lead), w.reshape(lead)

    def physics_weight(self, px):
        """The weight ``b`` (..., ) of the physics' answer against the data-driven part (1 where
        the model has none)."""
        px = check_px_shape(px)
        return self._parts(px.reshape(-1, 2).astype(self.in_mean.dtype))[3].reshape(px.shape[:-1])

    def _parts(self, flat):
        """(C_S (n, 3), variance [mm^2] (n,), residual weight w (n,), physics weight b (n,))."""
        C, q, miss = self.physics.target(self.theta, flat, self.offset_m)
        Vp = self.physics_variance(jax.lax.stop_gradient(q))
        d2 = jnp.min(jnp.sum((flat[:, None, :] - self.touch_px[None]) ** 2, axis=-1), axis=1)
        spread = jnp.minimum(d2 / (2.0 * self.length_px**2), 50.0)
        Vm = self.cv_mm**2 * jnp.expm1(spread)
        w = Vp / (Vp + Vm)
        out = C + w[:, None] * self.residual(flat)
        var = w * self.cv_mm**2 + (1 - w) * Vp + (jax.lax.stop_gradient(miss) * 1e3) ** 2 / 2
        if self.data is None:
            return out, var, w, jnp.ones_like(w)
        h = outside_distance(self.hull_px, flat)
        beyond = jnp.minimum(h**2 / (2.0 * self.length_px**2), 50.0)
        Vx = self.mix_mm**2 * jnp.exp(beyond)
        b = Vx / (Vx + var)
        mixed = b[:, None] * out + (1 - b[:, None]) * self.data.raw(flat)
        bound = b * jnp.sqrt(var) + (1 - b) * self.data_mm * jnp.exp(beyond / 2)
        return mixed, bound**2, w, b

    def __call__(self, px):
        return self.predict(px)

    @property
    def screen(self) -> ScreenFrame:
        """The refined screen (host arrays)."""
        return self.physics.model.screen_frame(self.theta)


def physics_header(physics: Physics, n_touches: int, hidden: int, n_hull: int = 0) -> dict:
    """What a model file records to rebuild the :class:`Physics` (``header['m4']``) and whether
    the model holds a data-driven part (``n_hull`` > 0: the vertices of its touches' hull)."""
    m = physics.model
    return {
        "data_model": n_hull > 0,
        "n_hull": int(n_hull),
        "groups": list(m.groups),
        "screen_guess": physics.guess.to_dict(),
        "settings": {k: getattr(m.settings, k) for k in ("noise_mm", "plane_weight", "robust")},
        "press_m": physics.press_m,
        "ik": physics.ik,
        "iterations": physics.iterations,
        "n_touches": int(n_touches),
        "hidden": int(hidden),
    }


def skeleton(header: dict, dtype) -> M4:
    """An M4 of the file's shapes (values to be read from the file's leaves)."""
    h = header["m4"]
    guess = ScreenFrame.from_dict(h["screen_guess"])
    robot = load_recorded(header).model()
    model = TouchModel(robot, guess, groups=h["groups"], settings=ResidualSettings(**h["settings"]))
    # files written before the choice of IK inverted through the earlier solver
    ik = h.get("ik", "starts")
    physics = Physics(model, guess, press_m=h["press_m"], iterations=h["iterations"], ik=ik)
    theta = {g: jnp.zeros(s, dtype) for g, s in model.shapes.items()}
    p = sum(int(np.prod(model.shapes[g])) for g in model.groups)
    z = jnp.zeros((), dtype)
    return M4(
        theta=theta,
        cov=jnp.zeros((p, p), dtype),
        physics_mm=z,
        mlp=residual_mlp(jax.random.PRNGKey(0), dtype, h["hidden"]),
        in_mean=jnp.zeros(2, dtype),
        in_std=jnp.ones(2, dtype),
        out_scale=jnp.ones(3, dtype),
        touch_px=jnp.zeros((h["n_touches"], 2), dtype),
        offset_m=jnp.zeros(3, dtype),
        length_px=z,
        cv_mm=z,
        physics=physics,
        data=net_skeleton("m3", dtype) if h.get("data_model") else None,
        data_mm=z if h.get("data_model") else None,
        mix_mm=z if h.get("data_model") else None,
        hull_px=jnp.zeros((h["n_hull"], 2), dtype) if h.get("data_model") else None,
    )


def residual_mlp(key, dtype, hidden: int = HIDDEN) -> eqx.nn.MLP:
    return eqx.nn.MLP(2, 3, int(hidden), depth=1, activation=jnp.tanh, key=key, dtype=dtype)

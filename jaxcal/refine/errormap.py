"""The predicted touch error over the screen after a refinement (mean and 95 %).

At each point of a grid over the glass, the procedure's finger-down IK on the refined model
gives the joints that put the pad there; the touch it predicts there moves with the parameters,
so the parameters' posterior covariance ``C`` maps to a covariance of the touch on the glass
``G C G'`` (``G``: d touch [mm] / d parameters, ``jax.jacfwd``). Added to it is the scatter the
fit left on its own touches (the mean square residual per axis: repeatability and what the
model does not explain). The error ``e`` of a touch there is taken as Gaussian with that
covariance; the map gives ``E|e|`` and the 95th percentile of ``|e|``. Grid points the arm
cannot reach are NaN.

The map says what the model believes about itself; a bias it does not know of (a wrong model
structure) only shows through the scatter term and through held-out touches.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxcal.kinematics.reach import reach_for
from jaxcal.refine.solve import Refinement
from jaxcal.refine.touch_model import TouchData

#: fixed standard-normal draws (deterministic) for the mean and 95 % of |e|
_DRAWS = np.random.default_rng(0).standard_normal((4096, 2))
#: an IK solution farther than this from its grid point counts as unreachable [m]
REACH_TOL_M = 5e-4


@dataclasses.dataclass
class ErrorMap:
    """``grid_x`` (gx,), ``grid_y`` (gy,) pixel coordinates; ``mean_mm``, ``p95_mm`` (gy, gx) the
    predicted touch error (NaN: unreachable); ``scatter_mm`` the per-axis scatter added."""

    grid_x: np.ndarray
    grid_y: np.ndarray
    mean_mm: np.ndarray
    p95_mm: np.ndarray
    scatter_mm: float

    def summary(self) -> dict:
        ok = np.isfinite(self.p95_mm)
        return {
            "points": int(self.p95_mm.size),
            "reachable": int(ok.sum()),
            "mean_mm": float(np.nanmean(self.mean_mm)) if ok.any() else None,
            "p95_mm_median": float(np.nanmedian(self.p95_mm)) if ok.any() else None,
            "p95_mm_worst": float(np.nanmax(self.p95_mm)) if ok.any() else None,
            "scatter_mm": self.scatter_mm,
        }


def fit_scatter_mm(refinement: Refinement, theta: dict, data: TouchData) -> float:
    """Per-axis rms of the fit's own touch residuals on the glass [mm] (weighted rows)."""
    return float(scatter_mm(refinement.model, theta, data))


def scatter_mm(model, theta: dict, data: TouchData) -> jax.Array:
    """:func:`fit_scatter_mm` of a :class:`~jaxcal.refine.touch_model.TouchModel`, pure JAX."""
    glass, _ = model.row_residuals(theta, data)
    w = data.weight * data.touched
    g2 = (glass**2).sum(axis=1)
    return jnp.sqrt((w * g2).sum() / jnp.maximum(2.0 * w.sum(), 1.0))


def glass_postures(refinement: Refinement, theta: dict, px) -> tuple[np.ndarray, np.ndarray]:
    """The procedure's finger-down IK (its starts, rest posture and the arm's limits) on the
    refined kinematics of ``theta``: the joints (k, n) [rad] that put the pad on the refined
    screen at pixels ``px`` (k, 2), and whether each was reached (within :data:`REACH_TOL_M`,
    as the workspace counts a point reachable): the postures a calibrated robot would touch
    these points with."""
    m = refinement.model
    frame = m.screen_frame(theta)
    centre = frame.to_sim(np.asarray(px, float)) + m.pad_radius_m * frame.normal
    robot = m.robot
    reach = reach_for(robot)
    res = reach.solver.solve(centre, params=m.kinematic_params(theta))
    q = np.asarray(res.q, float)
    reached = np.linalg.norm(np.asarray(m.fingertip(theta, jnp.asarray(q))) - centre, axis=1)
    return q, reached < REACH_TOL_M


def touch_jacobian(refinement: Refinement, theta: dict, rows: TouchData) -> jax.Array:
    """``G`` (k, 2, p): how the touch predicted at each of ``rows`` (their read-back joints,
    goals and torques: the servo and gravity groups act through them) moves with the fitted
    parameters (:meth:`Refinement.flatten` order, physical units), forward mode: the pixel it
    lands on, in millimetres at the fitted pitch, as a touch row of the fit sees it (the
    pitch's own uncertainty included: at a fixed posture a pitch off by a fraction moves the
    pixel by that fraction of its distance from the pixel origin). Pure JAX: jit it with
    ``refinement`` bound."""
    m = refinement.model
    fixed = {g: theta[g] for g in theta if g not in m.groups}
    _, _, pitch_mm, _ = m.screen(theta)
    pitch_mm = jax.lax.stop_gradient(pitch_mm) * 1e3

    def touch_mm(x):
        th = {**fixed, **refinement.unflatten(x)}
        pix, _ = m.predict(th, m.joint_angles(th, rows))
        return pix * pitch_mm

    return jax.jacfwd(touch_mm)(refinement.flatten(theta))


def posture_rows(q) -> TouchData:
    """Rows at the joints ``q`` (k, n) [rad] as reached: no servo shortfall (goal = read-back)
    and no gravity load (the error map's postures)."""
    q = jnp.asarray(q, jnp.float64)
    ones = jnp.ones(q.shape[0])
    z = jnp.zeros(q.shape)
    return TouchData(q=q, px=z[:, :2], touched=ones, weight=ones, q_goal=q, tau=z)


def predicted_error(G, covariance, scatter_mm):
    """(mean (k,), 95th percentile (k,)) of the touch error ``|e|`` [mm] where ``e`` is
    Gaussian with covariance ``G C G' + scatter^2 I`` (``G`` (k, 2, p) from
    :func:`touch_jacobian`, ``C`` (p, p) the parameters' covariance), from fixed draws. Pure
    JAX."""
    cov = jnp.einsum("kip,pq,kjq->kij", G, covariance, G) + scatter_mm**2 * jnp.eye(2)
    L = jnp.linalg.cholesky(cov + 1e-18 * jnp.eye(2))
    e = jnp.linalg.norm(jnp.einsum("kij,dj->kdi", L, jnp.asarray(_DRAWS)), axis=2)  # (k, draws)
    return e.mean(axis=1), jnp.quantile(e, 0.95, axis=1)


def error_map(
    refinement: Refinement,
    theta: dict,
    covariance: np.ndarray,
    scatter_mm: float,
    shape: tuple[int, int] = (16, 10),
    margin: float = 0.04,
) -> ErrorMap:
    """The predicted error on a ``shape`` = (gx, gy) grid over the screen (``margin`` of its
    size left free at each edge), for the fitted ``theta`` and its ``covariance`` (over the
    fitted groups, :meth:`Refinement.flatten` order)."""
    W, H = refinement.model.resolution_px
    gx = np.linspace(margin * W, (1 - margin) * W, shape[0])
    gy = np.linspace(margin * H, (1 - margin) * H, shape[1])
    px = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
    q, ok = glass_postures(refinement, theta, px)
    G = touch_jacobian(refinement, theta, posture_rows(q))
    mean, p95 = (np.asarray(a) for a in predicted_error(G, jnp.asarray(covariance), scatter_mm))
    return ErrorMap(
        grid_x=gx,
        grid_y=gy,
        mean_mm=np.where(ok, mean, np.nan).reshape(len(gy), len(gx)),
        p95_mm=np.where(ok, p95, np.nan).reshape(len(gy), len(gx)),
        scatter_mm=float(scatter_mm),
    )

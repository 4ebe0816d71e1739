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

from jaxcal.backends.dynamixel.motor_config import MotorConfig
from jaxcal.calib.reach import FingerReach
from jaxcal.refine.model import TouchData
from jaxcal.refine.solve import Refinement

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
    glass, _ = refinement.model.row_residuals(theta, data)
    w = np.asarray(data.weight) * np.asarray(data.touched)
    g2 = (np.asarray(glass) ** 2).sum(axis=1)
    return float(np.sqrt((w * g2).sum() / max(2.0 * w.sum(), 1.0)))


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
    m = refinement.model
    frame = m.screen_frame(theta)
    W, H = m.resolution_px
    gx = np.linspace(margin * W, (1 - margin) * W, shape[0])
    gy = np.linspace(margin * H, (1 - margin) * H, shape[1])
    px = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
    centre = frame.to_sim(px) + m.pad_radius_m * frame.normal
    kp = m.kinematic_params(theta)
    # the procedure's finger-down IK (its starts, rest posture and the arm's limits), on the
    # refined kinematics: the postures a calibrated robot would touch these points with
    robot = m.robot
    tick_lo, tick_hi = MotorConfig.default().joint_limits_rad()
    reach = FingerReach(
        robot, np.maximum(robot.lower, tick_lo), np.minimum(robot.upper, tick_hi), 0.004
    )
    res = reach.solver.solve(centre, params=kp)
    q = np.asarray(res.q, float)
    reached = np.linalg.norm(np.asarray(m.fingertip(theta, jnp.asarray(q))) - centre, axis=1)
    ok = reached < REACH_TOL_M  # as the workspace counts a point reachable
    fixed = {g: theta[g] for g in theta if g not in m.groups}

    def touch_mm(x, qi):
        th = {**fixed, **refinement.unflatten(x)}
        pix, _ = m.predict(th, qi[None])
        _, _, pitch, _ = m.screen(th)
        return pix[0] * pitch * 1e3

    G = jax.vmap(jax.jacfwd(touch_mm), in_axes=(None, 0))(refinement.flatten(theta), q)
    G = np.asarray(G)  # (k, 2, p)
    cov = np.einsum("kip,pq,kjq->kij", G, covariance, G) + scatter_mm**2 * np.eye(2)
    L = np.linalg.cholesky(cov + 1e-18 * np.eye(2))
    e = np.linalg.norm(np.einsum("kij,dj->kdi", L, _DRAWS), axis=2)  # (k, draws)
    mean = np.where(ok, e.mean(axis=1), np.nan)
    p95 = np.where(ok, np.quantile(e, 0.95, axis=1), np.nan)
    return ErrorMap(
        grid_x=gx,
        grid_y=gy,
        mean_mm=mean.reshape(len(gy), len(gx)),
        p95_mm=p95.reshape(len(gy), len(gx)),
        scatter_mm=float(scatter_mm),
    )

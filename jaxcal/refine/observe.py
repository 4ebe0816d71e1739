"""Observability and uncertainty of a fit, reported before a result is trusted.

The residuals are in units of the touch noise and each parameter is scaled by its prior standard
deviation, so the data's information along a direction of parameter space is the square of the
column-scaled data Jacobian's singular value ``s``, and the prior's is 1. A direction with
``s < 1`` is one the touches pin down less well than the prior does: its parameters are "left to
their prior", and the report names the combination (e.g. ``joint_offset[r_shoulder_z]`` against
``screen_rotation.z``: on one plane, turning the arm about a vertical axis and turning the screen
the other way move the touches alike).

The posterior covariance is ``(J' J)^-1`` of the whole residual vector (data and prior rows) at
the solution, in physical units, times the data's reduced chi-square when that exceeds 1 (the
touches scatter more than the assumed noise); 95 % intervals are +- 1.96 sd.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxcal.refine.groups import UNITS, parameter_names
from jaxcal.refine.solve import Refinement
from jaxcal.refine.touch_model import TouchData

#: a singular direction whose data information is below the prior's (s < this) is reported
WEAK_SINGULAR_VALUE = 1.0
#: a parameter enters a named combination with at least this weight in its singular vector
COMBINATION_WEIGHT = 0.3


@dataclasses.dataclass
class Observability:
    """What the touches determine. Per parameter (``names``, in the fit's order): ``value``,
    ``sd`` and the 95 % interval ``lower`` / ``upper`` (physical units), ``prior_sd`` and
    ``left_to_prior`` (the posterior sd is more than half the prior's). ``singular_values``:
    of the column-scaled data Jacobian, descending; ``condition_number`` their ratio;
    ``weak``: one entry per direction with ``s < WEAK_SINGULAR_VALUE``, its singular value and
    the parameters that make it (name, weight)."""

    names: list[str]
    units: list[str]
    value: np.ndarray
    sd: np.ndarray
    prior_sd: np.ndarray
    singular_values: np.ndarray
    condition_number: float
    chi2_per_dof: float
    weak: list[dict]
    covariance: np.ndarray

    @property
    def lower(self) -> np.ndarray:
        return self.value - 1.96 * self.sd

    @property
    def upper(self) -> np.ndarray:
        return self.value + 1.96 * self.sd

    @property
    def left_to_prior(self) -> np.ndarray:
        return self.sd > 0.5 * self.prior_sd

    def unidentifiable(self) -> list[str]:
        """The weak combinations in words, e.g. ``'joint_offset[r_shoulder_z] vs
        screen_rotation.z (s = 0.31)'``."""
        return [
            " vs ".join(n for n, _ in w["combination"]) + f" (s = {w['singular_value']:.3g})"
            for w in self.weak
        ]

    def to_dict(self) -> dict:
        return {
            "parameters": [
                {
                    "name": n,
                    "unit": u,
                    "value": float(v),
                    "sd": float(s),
                    "ci95": [float(v - 1.96 * s), float(v + 1.96 * s)],
                    "prior_sd": float(p),
                    "left_to_prior": bool(s > 0.5 * p),
                }
                for n, u, v, s, p in zip(
                    self.names, self.units, self.value, self.sd, self.prior_sd, strict=True
                )
            ],
            "singular_values": self.singular_values.tolist(),
            "condition_number": self.condition_number,
            "chi2_per_dof": self.chi2_per_dof,
            "unidentifiable": self.unidentifiable(),
        }


def observe(refinement: Refinement, theta: dict, data: TouchData) -> Observability:
    """The observability and uncertainty of the fitted groups at ``theta`` given ``data``."""
    m = refinement.model
    value = np.asarray(refinement.flatten(theta), float)
    J = refinement.residual_jacobian(theta, data)
    n_data = m.settings.rows_per_touch * data.n_rows  # the data rows come first
    J_data = J[:n_data]
    prior_sd = np.concatenate([np.asarray(refinement.priors[g].sd).ravel() for g in m.groups])
    names = parameter_names(m.groups, m.joint_names, m.bodies)
    units = [UNITS[g] for g in m.groups for _ in range(int(np.prod(m.shapes[g])))]
    s, Vt = _svd(J_data * prior_sd[None, :])
    weak = []
    for k in np.flatnonzero(s < WEAK_SINGULAR_VALUE):
        v = Vt[k]
        order = np.argsort(-np.abs(v))
        combo = [(names[i], float(v[i])) for i in order if abs(v[i]) >= COMBINATION_WEIGHT]
        combo = combo or [(names[order[0]], float(v[order[0]]))]
        weak.append({"singular_value": float(s[k]), "combination": combo})
    # data residuals' reduced chi-square (rows with weight count as that many rows)
    glass, plane = m.row_residuals(theta, data)
    r = np.c_[np.asarray(glass) / m.settings.noise_mm, np.asarray(plane) / m.settings.noise_mm]
    w = np.asarray(data.weight)
    n_eff = float((w * (2 * np.asarray(data.touched) + 1)).sum())  # 2 glass rows if touched
    dof = max(n_eff - len(value), 1.0)
    chi2 = float((w[:, None] * r * r).sum() / dof)
    info = J.T @ J
    cov = np.linalg.pinv(info, hermitian=True) * max(1.0, chi2)
    return Observability(
        names=names,
        units=units,
        value=value,
        sd=np.sqrt(np.clip(np.diag(cov), 0, None)),
        prior_sd=prior_sd,
        singular_values=s,
        condition_number=float(s[0] / s[-1]) if s[-1] > 0 else float("inf"),
        chi2_per_dof=chi2,
        weak=weak,
        covariance=cov,
    )


def _svd(A: np.ndarray):
    """Singular values (descending, one per column: zeros where the rows are fewer) and right
    singular vectors of ``A``."""
    _, s, Vt = np.linalg.svd(A, full_matrices=True)
    full = np.zeros(A.shape[1])
    full[: len(s)] = s
    return full, Vt


def outliers(refinement: Refinement, theta: dict, data: TouchData, k_sigma: float = 3.0):
    """The touched rows whose error on the glass exceeds ``k_sigma`` times the touch noise at
    ``theta``: (row indices, their errors [mm]), largest first. With a robust loss these are
    the rows the fit discounted."""
    glass, _ = refinement.model.row_residuals(theta, data)
    err = np.linalg.norm(np.asarray(glass), axis=1)
    hit = np.asarray(data.touched) > 0
    idx = np.flatnonzero(hit & (err > k_sigma * refinement.model.settings.noise_mm))
    idx = idx[np.argsort(-err[idx])]
    return idx, err[idx]


def plausibility(ref: Refinement, theta: dict, obs) -> dict:
    """Whether every fitted parameter lies in its physical range and within 3 sigma of its
    prior; the ones that do not, by name."""
    names = parameter_names(ref.model.groups, ref.model.joint_names, ref.model.bodies)
    value = np.asarray(ref.flatten(theta), float)
    p = ref.priors
    cat = {
        k: np.concatenate([np.ravel(getattr(p[g], k)) for g in ref.model.groups])
        for k in ("mean", "sd", "lower", "upper")
    }
    z = (value - cat["mean"]) / cat["sd"]
    out_range = (value < cat["lower"]) | (value > cat["upper"])
    beyond = np.abs(z) > 3
    return {
        "plausible": bool(not out_range.any() and not beyond.any()),
        "outside_range": [names[i] for i in np.flatnonzero(out_range)],
        "beyond_3_sigma": [{"name": names[i], "z": float(z[i])} for i in np.flatnonzero(beyond)],
        "max_abs_z": float(np.abs(z).max()),
    }

"""The refinement's 95 % intervals (:func:`jaxcal.refine.observe.observe`: the ``ci95`` of
``jaxcal refine``'s report and of params.json) against the truth: robots and screens drawn from
the priors, the touches each makes with the noise the fit assumes, fitted; the truth lies inside
about 95 % of the intervals, pooled and parameter by parameter."""

import numpy as np
from scipy import stats
from support.refine_synth import prior_theta, synthetic_touches

import jaxcal
from jaxcal.refine import Refinement, TouchModel
from jaxcal.refine.observe import observe
from jaxcal.robot.nominal_scene import nominal_screen_frame

#: robots drawn, each fitted to its own touches (one compiled fit: the shapes never change)
REPEATS = 30
#: touches a robot makes (40, as the other tests of the default fit: the same program)
TOUCHES = 40
#: a calibrated interval fails each check below with at most this probability
ALPHA = 1e-3


def design_effect(cov: np.ndarray, draws: int = 50_000, seed: int = 0) -> float:
    """How much more the count of p intervals that hold the truth varies than Binomial(p, 0.95)
    when the errors are N(0, ``cov``) (correlated intervals hit and miss together): the variance
    of that count over ``draws`` draws, over the binomial's p * 0.95 * 0.05."""
    sd = np.sqrt(np.diag(cov))
    w, V = np.linalg.eigh(cov / np.outer(sd, sd))
    z = np.random.default_rng(seed).standard_normal((draws, len(w)))
    x = z @ (V * np.sqrt(np.clip(w, 0, None))).T
    hits = (np.abs(x) <= 1.96).sum(axis=1)
    return float(hits.var() / (len(w) * 0.95 * 0.05))


def test_95_percent_intervals_hold_the_truth_95_percent_of_the_time():
    """Bayesian coverage: a truth drawn from the prior, touches with the model's noise (1 mm per
    axis on the glass; the pad's height off by noise / plane_weight, the plane term's noise),
    its posterior 95 % interval holds it with probability 0.95, for every parameter of the
    default groups, those the touches pin down and those left to their prior alike (to the
    linearisation at the fit: an interval that is too narrow or too wide shows as too few or
    too many hits)."""
    model = TouchModel(jaxcal.load_nico(), nominal_screen_frame())
    ref = Refinement(model)
    noise_mm, plane_weight = model.settings.noise_mm, model.settings.plane_weight
    pitch_mm = float(model.pitch0.mean() * 1e3)
    hits, deff = [], []
    for seed in range(REPEATS):
        truth = prior_theta(ref, seed)
        data = synthetic_touches(
            model,
            truth,
            TOUCHES,
            noise_px=noise_mm / pitch_mm,
            seed=1000 + seed,
            height_sd_m=noise_mm / plane_weight * 1e-3,
        )
        fit = ref.fit(data)
        assert bool(fit.converged), seed
        obs = observe(ref, fit.theta, data)
        x = np.asarray(ref.flatten(truth))
        hits.append((obs.lower <= x) & (x <= obs.upper))
        deff.append(design_effect(obs.covariance))
    hits = np.array(hits)  # (repeats, parameters)
    r, p = hits.shape
    # Pooled: each of the r * p intervals holds its truth with probability 0.95; the repeats are
    # independent, but one repeat's p intervals share its noise (joint_offset[r_shoulder_z] and
    # screen_rotation.z are correlated beyond 0.99), so the pooled count varies deff times as
    # much as a binomial's (the mean over the repeats of design_effect, about 1.8): the band is
    # Binomial(n, 0.95)'s central 1 - ALPHA with n = r * p / deff independent trials (about
    # 0.91-0.98 here; intervals 20 % too narrow or 30 % too wide fall outside it). observe()
    # widens the covariance by chi2/dof where that exceeds 1 (about half the repeats, by a few
    # % in sd), which leans the coverage a little above 0.95.
    n = int(round(r * p / np.mean(deff)))
    lo, hi = (stats.binom.ppf(ALPHA / 2, n, 0.95) / n, stats.binom.isf(ALPHA / 2, n, 0.95) / n)
    coverage = hits.mean()
    assert lo <= coverage <= hi, (coverage, (lo, hi), n)
    # Parameter by parameter: each one's r hits are Binomial(r, 0.95) (independent repeats);
    # the lowest of the p stays at or above k with probability >= 1 - ALPHA (union bound over
    # the p parameters, whatever their correlation): one group's intervals about half as wide
    # as they should be (coverage ~ 0.67) would fall below it.
    k = stats.binom.ppf(ALPHA / p, r, 0.95)
    per = hits.sum(axis=0)
    assert per.min() >= k, dict(zip(obs.names, per.tolist(), strict=True))

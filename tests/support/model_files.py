"""Small model files of every kind for the predictor tests: M1, M2 and M3 fitted (2 epochs) to
synthetic touches of a plane, saved with the touches' input domain."""

import numpy as np

from jaxcal.models import M1
from jaxcal.models.inputs import InputDomain
from jaxcal.models.io import save_model
from jaxcal.models.train import TrainConfig, fit_final

RES = (1920, 1080)


def touches(n=60, seed=0, z=lambda px: np.full(len(px), 0.07)):
    """(px (n, 2), simulator targets (n, 3)) of a screen lying flat, ``z(px)`` its height."""
    rng = np.random.default_rng(seed)
    px = rng.uniform([300, 200], [1600, 900], (n, 2))
    xy = np.c_[0.53 - px[:, 1] * 2.5e-4, 0.22 - px[:, 0] * 2.5e-4]
    return px, np.c_[xy, z(px)]


def fitted_models(px, y, grid) -> dict:
    return {
        "m1": M1.fit(px, y[:, :2], grid),
        "m2": fit_final("m2", px, y[:, :2], TrainConfig(epochs=2), grid=grid)[0],
        "m3": fit_final("m3", px, y, TrainConfig(epochs=2))[0],
    }


def save_models(folder, models: dict, px) -> dict:
    """Each model saved as ``folder/KIND.eqx`` with the domain of the touches ``px``."""
    domain = InputDomain.from_touches(px, RES)
    return {k: save_model(folder / f"{k}.eqx", m, domain=domain) for k, m in models.items()}

"""A fit's iterations as the caller sees them: every Levenberg-Marquardt step's cost and
parameters (:class:`IterationLog`, the step callback of a fit), and the touch error a parameter
set leaves (:func:`forward_errors_mm`). The run layer logs them (a recording, a progress
display); nothing here writes a file."""

from __future__ import annotations

import numpy as np

from jaxcal.refine.solve import Refinement
from jaxcal.refine.touch_model import TouchData, TouchModel


def forward_errors_mm(model: TouchModel, theta: dict, data: TouchData) -> np.ndarray:
    """Per touched row: the distance on the glass between predicted and measured touch [mm]."""
    glass, _ = model.row_residuals(theta, data)
    err = np.linalg.norm(np.asarray(glass), axis=1)
    return err[np.asarray(data.touched) > 0]


class IterationLog:
    """Every Levenberg-Marquardt iteration of a fit: ``(step, cost, flattened parameters)`` in
    :attr:`rows`. Given to :func:`fit_with_noise` (``log(refinement)`` is the step callback of
    :meth:`~jaxcal.refine.solve.Refinement.iterate`); each iteration is
    printed with ``print_fn`` (its touch error on ``data``) and reported to ``progress(step,
    done, total)`` (total ``None``: the step count is not known before the fit ends)."""

    def __init__(self, data: TouchData, print_fn=None, progress=None, step: str = "refinement"):
        self.data, self.print_fn, self.progress, self.step = data, print_fn, progress, step
        self.rows: list = []
        self.refinement: Refinement | None = None

    def __call__(self, ref: Refinement):
        self.refinement = ref

        def callback(step, cost, theta):
            self.rows.append((step, cost, np.asarray(ref.flatten(theta), float)))
            if self.print_fn is not None:
                err = forward_errors_mm(ref.model, theta, self.data)
                self.print_fn(
                    f"iteration {step:3d}  cost {cost:12.4f}  touch error {err.mean():6.2f} mm"
                )
            if self.progress is not None:
                self.progress(self.step, step, None)

        return callback

    def finished(self, fit) -> None:
        """The fit ended (after ``fit.steps`` steps): the progress display says so."""
        if self.progress is not None:
            self.progress(self.step, int(fit.steps), int(fit.steps))

"""The screen-moved check of a collection (``CalibrationConfig.check_every``, ``check_mm``;
``jaxcal calibrate --check-every K --check-mm T``).

The real NICO's screen stood elsewhere from one session to the next (the same targets touched
about 200 px apart, nico-2d-calibration README), and a screen can be bumped during a session:
every touch after that lands where the located screen says it should not. So, while the targets
are touched (:meth:`jaxcal.calib.procedure.Calibration.touch_all`: step 5, the spread of
``collect_spread``, an evaluation), the finger checks the screen: before the first target a
reference descent at the pixel of the target nearest the targets' middle (well inside the panel
and the reach), on the located plane (the height grid's descent: from ``start_above_m`` above
down in ``step_m`` steps until a touch), and after every ``check_every``-th target the same
descent again. A check touch more than ``check_mm`` from the reference's in the located screen's
metric, or none at all (the spot is on the bezel now, or the glass lies higher or lower), stops
the collection with :class:`ScreenMovedError`. The height grid (step 3, before the targets) is
not checked.

Why a descent, not the first target's touch again: a touch move is aimed by joint speeds that
the driver derives from the joints read back (as NICO's software does), so the read-back noise
changes which joint arrives when, and where the moving finger meets the glass: with the
default twin's earlier shoulder_z noise (0.31 deg; 0.14 deg now, what the real encoders show at
the same goals) identical touch moves landed within 0.6 mm or 5-7.5 mm apart (two outcomes;
without read-back noise all within 0.6 mm), and 6 of 9 pairs of identical real joint goals
touched within 0.6 mm, 3 pairs 5-9 mm apart (docs/twin_profile.md). A descent meets the glass on
a 1-mm step of an arm that has arrived: that twin repeated it to within 1.7 mm, but after a far
move up to 5.9 mm (``CHECK_MM`` below).

Nothing is lost. Every check descent is a ``check`` record of the journal (``record``: ``role``
``reference`` | ``check`` | ``rebase``, ``after_touch`` = targets touched before it,
``target_px``, ``c_r``, the joints read back, ``distance_mm``, ``moved``), never a ``touch``
record: the dataset, which training (``jaxcal train``) and refinement read, holds the targets'
touches only and lists the checks in its metadata (``meta["checks"]``, without wall-clock
times). The check descents count in the session's touches (``summary.json``: ``check_touches``).

Resume after a stop: the journal ends with the check that found the move. A resumed run replays
every touch and that check without stopping again (it was found and reported), then takes the
reference again (``rebase``) and compares the later checks with it. The targets left are aimed
with the screen the run located; re-locating or recalibrating is the user's call.
"""

from __future__ import annotations

import time

import numpy as np

from jaxcal.errors import JaxcalError

#: The default ``check_mm`` [mm]. Descents of the default twin with no move, each after touching
#: another target, land a median 0.56 mm from the reference, 90 % within 1.02 mm, at most 1.68 mm
#: (192 descents, 24-target spreads); after far moves (4 targets over the whole panel) up to
#: 5.9 mm (7.6 mm with a 2-ms step), from the twin's read-back noise (docs/twin_profile.md, "The
#: time step"). The real screen moved up to 7 mm between the 2-s sessions (one 14 mm;
#: docs/twin_profile.md) and some 50 mm (200 px) between the 1-s and 2-s ones.
CHECK_MM = 5.0


class ScreenMovedError(JaxcalError):
    """A check of the collection did not touch where the session's reference did: the screen
    moved (see :mod:`jaxcal.calib.checks`). The journal keeps every touch; continue with
    ``--resume`` once the screen is re-located or the robot recalibrated.

    Attributes: ``distance_mm`` (None: no touch at all), ``after_touch`` (targets touched when
    the check ran), ``last_ok`` (targets touched at the last check that agreed), ``threshold_mm``.
    """

    def __init__(self, distance_mm, after_touch: int, last_ok: int, threshold_mm: float, ref_px):
        self.distance_mm, self.after_touch = distance_mm, after_touch
        self.last_ok, self.threshold_mm = last_ok, threshold_mm
        what = (
            "found no touch (the spot is off the panel now, or the glass lies higher or lower)"
            if distance_mm is None
            else f"landed {distance_mm:.1f} mm from it (threshold {threshold_mm:g} mm)"
        )
        super().__init__(
            f"the screen moved: the check after touch {after_touch} (a descent where the "
            f"reference touched at ({ref_px[0]:.0f}, {ref_px[1]:.0f}) px) {what}; the touches "
            f"after touch {last_ok} may have been made on the moved screen. Nothing is lost: "
            f"the journal keeps every touch, the checks included. Re-locate the screen "
            f"(jaxcal relocate) or calibrate again, then continue this run with --resume (the "
            f"resumed run takes the reference again and goes on)"
        )


class ScreenCheck:
    """The checks of one ``touch_all`` on ``cal`` (a :class:`~jaxcal.calib.procedure.Calibration`
    with its located screen in ``cal.frame``) at ``target_px`` [px] (one of the targets): call
    :meth:`start` before the targets, :meth:`after_touch` after each."""

    def __init__(self, cal, target_px):
        self.cal, self.target_px = cal, np.asarray(target_px, float)
        self.every, self.threshold_mm = int(cal.cfg.check_every), float(cal.cfg.check_mm)
        self.ref_px: np.ndarray | None = None  # the reference descent's touch [px]
        self.last_ok = 0

    def start(self) -> None:
        """The reference descent."""
        self._descent(0, "reference")

    def after_touch(self, done: int) -> None:
        """After the ``done``-th target: every ``every``-th is followed by a check (or, while no
        reference touched, by another reference descent). Raises :class:`ScreenMovedError`."""
        if done % self.every == 0:
            self._descent(done, "check" if self.ref_px is not None else "reference")

    def _descent(self, done: int, role: str) -> None:
        cal, c = self.cal, self.cal.cfg
        wall_start = time.time()
        point = cal.frame.to_sim(self.target_px)
        # the height grid's descent (Calibration.descend), at the check's pixel
        touch, _, j_r, _ = cal.descend(
            point, np.array([0.0, 0.0, 1.0]), c.start_above_m, c.max_press_m, c.step_m
        )
        px = None if touch is None else np.array([touch.px, touch.py])
        distance = None
        if px is not None and self.ref_px is not None:
            gap = cal.frame.to_sim(px) - cal.frame.to_sim(self.ref_px)
            distance = float(np.linalg.norm(gap) * 1e3)
        moved = role == "check" and (px is None or distance > self.threshold_mm)
        entry = {
            "role": role,
            "after_touch": int(done),
            "target_px": self.target_px.tolist(),
            "c_r": None if px is None else px.tolist(),
            "t_touch_s": None if touch is None else touch.t,
            "distance_mm": distance,
            "moved": bool(moved),
        }
        replayed = cal.io.replaying  # this check's record is in the journal: a resumed run
        j_r = np.full(cal.robot.n_joints, np.nan) if j_r is None else j_r
        record = {
            **entry,
            "j_r": [None if not np.isfinite(x) else float(x) for x in j_r],
            "wall_start": wall_start,
            "wall_end": time.time(),
        }
        cal.io.log("check", durable=True, record=record)
        cal.meta.setdefault("checks", []).append(entry)
        if role != "check":  # the reference from now on (none touched: the next check takes one)
            self.ref_px, self.last_ok = px, done
        elif not moved:
            self.last_ok = done
        elif not replayed:
            raise ScreenMovedError(distance, done, self.last_ok, self.threshold_mm, self.ref_px)
        else:  # the stop was reported before; this run resumes it: take the reference again
            self._descent(done, "rebase")

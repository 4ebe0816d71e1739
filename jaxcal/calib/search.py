"""How the finger gets to the reference points of step 2: the search (auto mode,
:class:`ReferenceSearch`) and the user's hand (teach mode, :func:`taught_points`).

The screen guess is wrong on every real robot: the screen stands centimetres away and turned,
its pixel pitch by a few per cent, and the simulator's kinematics puts the fingertip centimetres
from where the real one is (joint offsets). So at each reference point the finger searches:

1. ``plain``: a descent at the reference pixel through a window of heights. For the first point
   it comes from ``search_max_m`` above the guessed plane (the highest the glass may lie) down to
   ``search_m`` below it; later points search ``search_m`` above and below the plane through the
   points found so far (see :func:`jaxcal.geometry.screen.estimate_frame`).
2. ``inward``: the same window at up to ``INWARD_STEPS`` pixels ``search_inward_px`` apart on the
   line toward the screen's centre pixel (reference points lie near the edge of the reachable
   area: a screen that stands elsewhere puts them on the bezel or beyond it).
3. ``deep``: at the same pixels, the heights the plain window left out: below it where the finger
   met nothing, above it where the finger met the glass on its way down to the window (the
   whole wider window where IK could not reach the plain one). The bound: ``search_max_m``
   below (and above) the guessed plane for the first point, ``2 search_m`` around the
   estimated plane for later ones, never beyond ``search_max_m`` of the guessed plane.
4. ``wide``: the whole bounded window at pixels beside those of 1-2, ``search_inward_px`` to
   either side of the inward line.

Only then does it give up, with a :class:`~jaxcal.errors.HardwareError` that lists every attempt
(pixels, heights in mm above the guessed plane, outcome).

Safety. Every descent comes from above: the finger first goes to the procedure's
``DESCENT_CLEARANCE_M`` (1 cm) above the window's top (a height the glass is assumed below, or was
found free at this pixel), then down in ``search_step_m`` steps (a touch on the first, longer step
is measured again in steps from there). It never goes more than ``search_max_m`` below the guessed
plane (heights count along the estimated plane's normal, a few degrees off the guessed one's: a
millimetre at most). A descent stops at the first touch; a touch on the way to the window's top (the
glass is higher than thought) stops it too, and the finger lifts (such a press goes as deep as the
glass lies above the approach: never for the first point, whose window starts at the highest the
glass may lie; for later ones only where the glass lies more than ``search_m`` + 1 cm above the
plane through the points found). And it stops where the joints read back show that the arm no longer
follows: when the fingertip of the read-back joints lags the commanded one, along the plane's
normal, by ``search_block_m`` more than it did so far in that descent, the finger rests on something
that reports no touch (the bezel, the table, a screen that is off). So a descent presses at most
that lag plus one step past first contact, whether it gives way (the twin's compliant finger) or
presses (a real one).

All of it goes through the run's :class:`~jaxcal.calib.journal.JournaledIO`, and each attempt is
logged (``reference_attempt``): the search is a function of the answers, a killed run resumes
exactly.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

from jaxcal.errors import HardwareError
from jaxcal.geometry.screen import ScreenFrame, estimate_frame

#: inward pixels tried per reference point, at most (they stop at INWARD_MAX_FRACTION of the way
#: to the screen's centre, which keeps the reference points spread)
INWARD_STEPS = 3
INWARD_MAX_FRACTION = 0.6
#: candidate pixels keep this far inside the panel [px] (the finger pad is about 30 px across)
EDGE_PX = 20.0
#: IK batches are padded to one of few sizes (each new size compiles the solver again)
_MIN_BATCH, _PATH_BATCH = 16, 128


@dataclasses.dataclass(frozen=True)
class Attempt:
    """One descent of the search (or a pixel skipped as unreachable).

    Heights are in mm above the guessed screen plane (negative: below it).

    Attributes:
        point: the reference point (0-based).
        stage: ``plain``, ``inward``, ``deep``, ``wide`` (module docstring) or ``refine`` (a
            touch on a descent's first step measured again in steps).
        px: the pixel aimed at, in the estimated screen frame.
        top_mm, bottom_mm: the heights the descent went through.
        outcome: ``touch``; ``above`` (touch on the way down to the top: the glass is higher);
            ``blocked`` (the arm stopped following without a touch); ``free`` (nothing met);
            ``unreachable`` (no motion: IK does not reach the window's heights there).
        at_mm: height of the touch or the block.
    """

    point: int
    stage: str
    px: tuple[float, float]
    top_mm: float
    bottom_mm: float
    outcome: str
    at_mm: float | None = None

    def describe(self) -> str:
        where = f"pixel ({self.px[0]:.0f}, {self.px[1]:.0f})"
        if self.outcome == "unreachable":
            return f"{where}: not reachable, skipped"
        what = {
            "free": "no touch",
            "touch": "touch at {:+.0f}",
            "above": "touched on the way down to the start (the glass lies higher)",
            "blocked": "blocked at {:+.0f}, no touch",
        }[self.outcome].format(self.at_mm)
        return f"{where} {self.top_mm:+.0f} to {self.bottom_mm:+.0f}: {what}"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _padded(a: np.ndarray, floor: int = _MIN_BATCH) -> np.ndarray:
    """``a`` (n, ...) with its last row repeated to one of few batch sizes, at least ``floor``."""
    n = len(a)
    size = floor if n <= floor else max(_PATH_BATCH, 1 << (n - 1).bit_length())
    return np.r_[a, np.repeat(a[-1:], size - n, axis=0)]


@functools.lru_cache(maxsize=8)
def _jit_position(fk):
    """``fk.position`` compiled (a descent asks for it at every step)."""
    return jax.jit(fk.position)


class ReferenceSearch:
    """The search of the module docstring, on a :class:`~jaxcal.calib.procedure.Calibration`
    (its journaled I/O, IK, motion helpers and configuration); descents come from
    ``clearance_m`` above their window, and IK reaches a height within ``tol_m`` [m].
    ``attempts`` lists what it did."""

    def __init__(self, calibration, clearance_m: float, tol_m: float):
        self.cal = calibration
        self.cfg = calibration.cfg
        self.io = calibration.io
        self.guess: ScreenFrame = calibration.guess
        self.clearance_m, self.tol_m = float(clearance_m), float(tol_m)
        self.attempts: list[Attempt] = []
        self._position = _jit_position(calibration.fk)

    def _tip(self, q) -> np.ndarray:
        """Fingertip position(s) [m] of joints ``q`` (n_joints,) or (n, n_joints), nominal
        kinematics (one compiled batch size for both: a path's, at least)."""
        q = np.asarray(q, float)
        rows = np.atleast_2d(q)
        tips = np.asarray(self._position(_padded(rows, _PATH_BATCH)), float)[: len(rows)]
        return tips[0] if q.ndim == 1 else tips

    # -- the search -------------------------------------------------------------------------------
    def find(self, refs) -> tuple[np.ndarray, np.ndarray]:
        """Touch each reference pixel of ``refs`` (n, 2) or the nearest glass the search finds.
        Returns (touch pixels (n, 2), fingertip positions (n, 3) [m], FK of the joints read back
        at each touch)."""
        px, pts = [], []
        for i, ref in enumerate(refs):
            est = estimate_frame(self.guess, px, pts)
            touch, q = self._point(i, np.asarray(ref, float), est, found=len(px))
            px.append([touch.px, touch.py])
            pts.append(self._tip(q))
            self.cal.progress("locate", i + 1, len(refs))
        return np.array(px), np.array(pts)

    def _point(self, i: int, ref: np.ndarray, est: ScreenFrame, found: int):
        """Stages 1-4 for reference point ``i`` at pixel ``ref`` of the estimate ``est`` (from
        ``found`` points); (touch, joints read back) of the first touch, else HardwareError."""
        c = self.cfg
        big = c.search_max_m

        def bounds(px, reach):  # (top, bottom) [m above the guessed plane] around the estimate
            off = float(self.guess.height_above(est.to_sim(px)))
            if found == 0:
                hi, lo = big, -c.search_m if reach == 1 else -big
            else:
                hi, lo = off + reach * c.search_m, off - reach * c.search_m
            return min(hi, big), max(lo, -big)

        line = self._inward_line(ref)
        first = []
        for j, px in enumerate(line):
            a, hit = self._probe(i, "plain" if j == 0 else "inward", est, px, *bounds(px, 1))
            if a.outcome == "above":  # the glass is higher: look there now, not at the next pixel
                a, hit = self._rest(i, est, px, a, bounds(px, 2))
            if hit is not None:
                return hit
            first.append(a)
        for px, a in zip(line, first):
            if a.outcome == "free":
                _, hit = self._rest(i, est, px, a, bounds(px, 2))
            elif a.outcome == "unreachable":  # the wider window may be reachable in part
                _, hit = self._probe(i, "deep", est, px, *bounds(px, 2))
            else:
                continue
            if hit is not None:
                return hit
        for px in self._beside(ref, line):
            _, hit = self._probe(i, "wide", est, px, *bounds(px, 2))
            if hit is not None:
                return hit
        raise HardwareError(self._give_up_message(i, ref))

    def _rest(self, i, est, px, a: Attempt, bounds: tuple[float, float]):
        """The ``deep`` descent at ``px`` through the heights of ``bounds`` that attempt ``a``
        left out: below it where it met nothing, above it where it met the glass on its way
        down. Returns (the new attempt, or ``a`` where nothing is left; hit or None)."""
        hi, lo = bounds
        top, bottom = a.top_mm / 1e3, a.bottom_mm / 1e3
        if a.outcome == "free" and bottom > lo + 1e-9:
            return self._probe(i, "deep", est, px, bottom, lo)
        if a.outcome == "above" and hi > top + 1e-9:
            return self._probe(i, "deep", est, px, hi, top)
        return a, None

    def _inward_line(self, ref: np.ndarray) -> list[np.ndarray]:
        """The reference pixel and up to INWARD_STEPS pixels toward the screen's centre."""
        w, h = self.guess.resolution_px
        to_centre = np.array([w / 2, h / 2]) - ref
        dist = float(np.linalg.norm(to_centre))
        step = self.cfg.search_inward_px
        line = [ref]
        if dist > 1e-9:
            for k in range(1, INWARD_STEPS + 1):
                if k * step > INWARD_MAX_FRACTION * dist + 1e-9:
                    break
                line.append(ref + to_centre / dist * k * step)
        return [p for p in line if self._on_panel(p)] or [ref]

    def _beside(self, ref: np.ndarray, line: list[np.ndarray]) -> list[np.ndarray]:
        """Pixels ``search_inward_px`` to either side of the inward line, nearest first."""
        w, h = self.guess.resolution_px
        to_centre = np.array([w / 2, h / 2]) - ref
        n = np.linalg.norm(to_centre)
        side = np.array([-to_centre[1], to_centre[0]]) / n if n > 1e-9 else np.array([1.0, 0.0])
        step = self.cfg.search_inward_px
        return [
            p + s * step * side
            for p in line
            for s in (1, -1)
            if self._on_panel(p + s * step * side)
        ]

    def _on_panel(self, px: np.ndarray) -> bool:
        w, h = self.guess.resolution_px
        return bool(EDGE_PX <= px[0] <= w - EDGE_PX and EDGE_PX <= px[1] <= h - EDGE_PX)

    # -- one descent ------------------------------------------------------------------------------
    def _probe(self, i, stage, est: ScreenFrame, px, top, bottom, clearance=None):
        """Descend at pixel ``px`` of ``est`` from ``top`` to ``bottom`` [m above the guessed
        plane] along ``est``'s normal, coming from ``clearance`` (default
        ``clearance_m``) above ``top``. A touch on the first step (the glass lies
        between the approach and ``top``) is measured again in steps from the approach down
        (stage ``refine``). Returns (the Attempt; (touch, joints read back) or None)."""
        c, cal, io = self.cfg, self.cal, self.io
        clearance = self.clearance_m if clearance is None else clearance
        base = est.to_sim(px)
        normal = est.normal
        off = float(self.guess.height_above(base))
        heights = np.arange(top, bottom - 1e-9, -c.search_step_m)
        if len(heights) < 2:
            return self._record(i, stage, px, top, bottom, "unreachable"), None
        # every step in one posture, solved from the finger-down one on the estimated plane (no
        # jumps between postures; where the glass lies far from the estimate, the nominal
        # kinematics that says which part of the hand is lowest is off by as much)
        q_glass, _ = cal.reach.solve_glass(base[None])
        q_path, res = self._ik(base + (heights - off)[:, None] * normal, q_glass[0])
        ok = res < self.tol_m
        # the reachable heights from the first reachable one down (a window that starts below
        # its top comes from just above where it starts)
        start = int(np.argmax(ok))
        end = start + (int(np.argmin(ok[start:])) if not ok[start:].all() else len(ok) - start)
        approach = base + (heights[start] + clearance - off) * normal
        q_app, res_app = self._ik(approach[None], q_path[start])
        if not ok.any() or end - start < 2 or res_app[0] >= self.tol_m:
            return self._record(i, stage, px, top, bottom, "unreachable"), None
        heights = heights[start:end]
        qs = np.r_[q_app, q_path[start:end]]
        tips = self._tip(qs)
        io.flush()
        cal.move(qs[0], c.duration_s)
        outcome, at, hit, k = "free", None, None, 0
        if io.wait_touch(c.step_wait_s) is not None:
            outcome = "above"
        else:
            lags = []

            def blocked(k, q) -> bool:  # the finger lags its goal by more than it did so far
                lags.append(float((self._tip(q) - tips[k]) @ normal))
                return lags[-1] - min(lags) > cal.search_block_m

            k, touch, q = cal.step_down(qs, blocked)
            if touch is not None:
                outcome, at, hit = "touch", heights[k - 1], (touch, q)
            elif q is not None:
                outcome, at = "blocked", heights[k - 1]
        cal.move(qs[0], c.step_duration_s * 3)  # lift
        bottom = heights[-1] if outcome == "free" else at if at is not None else heights[0]
        attempt = self._record(i, stage, px, heights[0], bottom, outcome, at)
        if hit is not None and k == 1 and clearance > 1.5 * c.search_step_m:
            step = c.search_step_m
            again, hit2 = self._probe(i, "refine", est, px, at + clearance - step, at, step)
            if hit2 is not None:
                return again, hit2
        return attempt, hit

    def _ik(self, points: np.ndarray, q_init: np.ndarray):
        """IK of ``points`` (n, 3) from ``q_init``, padded to a power-of-two batch."""
        q, res = self.cal.reach.solve(_padded(points), q_init=q_init)
        return q[: len(points)], res[: len(points)]

    def _record(self, i, stage, px, top, bottom, outcome, at=None) -> Attempt:
        mm = lambda x: round(float(x) * 1e3, 1)  # noqa: E731
        a = Attempt(
            i,
            stage,
            (round(float(px[0]), 1), round(float(px[1]), 1)),
            mm(top),
            mm(bottom),
            outcome,
            None if at is None else mm(at),
        )
        self.attempts.append(a)
        self.io.log("reference_attempt", **a.to_dict())
        return a

    def _give_up_message(self, i: int, ref: np.ndarray) -> str:
        mine = [a for a in self.attempts if a.point == i]
        descents = sum(a.outcome != "unreachable" for a in mine)
        blocked = sum(a.outcome == "blocked" for a in mine)
        c = self.cfg
        hint = (
            f" The arm was blocked without a touch in {blocked} of them: the finger met "
            "something that reports no touch (the bezel, or a screen that is off?)."
            if blocked
            else ""
        )
        if self.cal.reach.ik == "posture":
            hint += (
                " The procedure aims with the posture IK, whose one family of postures may not "
                "reach the glass at a corner of a screen that stands far from the guess; the "
                "earlier solver's postures may (ik 'posture+starts', jaxcal calibrate --ik "
                "posture+starts)."
            )
        return (
            f"no touch at reference point {i + 1} (pixel ({ref[0]:.0f}, {ref[1]:.0f})) after "
            f"{descents} descents; heights in mm above the guessed screen plane: "
            f"{'; '.join(a.describe() for a in mine)}.{hint} The search covers "
            f"{c.search_max_m * 1e3:.0f} mm above and below the guessed plane (search_max_m) "
            f"and pixels {c.search_inward_px:.0f} px apart inward and beside the reference point "
            "(search_inward_px): is the screen where the guess says, and on?"
        )


def taught_points(calibration, refs) -> tuple[np.ndarray, np.ndarray]:
    """Teach mode: for each of ``refs`` (a pixel to go near, or None) the user guides the limp
    arm onto the screen and confirms. Returns (touch pixels (n, 2), fingertip positions (n, 3)
    [m], FK of the joints read back)."""
    cal, io = calibration, calibration.io
    px, pts = [], []
    n = len(refs)
    for i, ref in enumerate(refs):
        io.flush()
        with io.teach():
            where = (
                "near an edge of the area it reaches"
                if ref is None
                else f"near pixel ({ref[0]:.0f}, {ref[1]:.0f})"
            )
            io.confirm(
                f"guide the fingertip onto reference point {i + 1}/{n} {where}, "
                "far from the other points, and touch the screen; then confirm",
                cal.confirm,
            )
            touch = io.wait_touch(60.0)
            q = io.read_joints()
        if touch is None:
            raise HardwareError(
                f"no touch at reference point {i + 1}: the screen reported nothing while the "
                "finger was guided onto it (is it on?)"
            )
        px.append([touch.px, touch.py])
        pts.append(np.asarray(cal.fk.position(q), float))
        cal.progress("locate", i + 1, n)
    return np.array(px), np.array(pts)

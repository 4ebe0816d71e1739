"""What a calibration run does: :class:`CalibrationConfig`, saved in the run folder's
``run.json`` (``to_dict`` / ``from_dict``) so that a resumed run uses the same settings."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxcal.calib.checks import CHECK_MM
from jaxcal.errors import InvalidValueError, check_choice
from jaxcal.kinematics.reach import IK_METHODS, PRESS_M


@dataclasses.dataclass(frozen=True)
class CalibrationConfig:
    """What a calibration run does. Lengths [m], times [s], pixels [px]."""

    duration_s: float = 2.0  # move duration of every touch (1, 2 or 3 s in the paper)
    seed: int = 0  # random targets
    #: height grid nodes along simulator x, y (paper: 4 x 9); None: the robot description's
    grid_shape: tuple[int, int] | None = None
    line_counts: tuple[int, ...] = (11, 11, 18, 18, 12, 12, 12)  # see targets.line_targets
    random_per_quadrant: int = 30  # paper: 120 random targets
    n_edge: int = 0  # edge targets (the paper's M1 set has none)
    hover_m: float = 0.05  # approach height above a target (the finger comes down from it)
    step_m: float = 0.001  # height-grid descent step
    start_above_m: float = 0.01  # descents start this far above the located plane
    max_press_m: float = 0.015  # ... and end this far below it (a miss if still no touch)
    #: no goal is sent whose fingertip lies deeper than this under the located screen plane
    #: (a model's target or a wrong pose; refused before it reaches the arm) [m]
    max_depth_m: float = 0.025
    #: a node's height is the contact z minus this (:data:`PRESS_M`)
    press_m: float = PRESS_M
    #: the hand's other parts (NICO: palm, wrist) this far above the tool's pad [m]; None: the
    #: robot description's ``tool.min_clearance_m`` (NICO's: 4 mm)
    min_clearance_m: float | None = None
    step_duration_s: float = 0.2  # one descent step
    step_wait_s: float = 0.1  # wait for a touch after each descent step
    #: reference points (auto mode, jaxcal.calib.search): the first descent's window reaches this
    #: far below the guessed plane, later ones this far above and below the plane found so far
    search_m: float = 0.04
    search_step_m: float = 0.002  # ... in these steps
    #: the farthest the glass may lie from the guessed plane: the search never sends the finger
    #: more than this below (or starts it more than this, plus 1 cm, above) the guessed plane
    search_max_m: float = 0.12
    search_inward_px: float = 120.0  # the search's pixel step inward (and sideways)
    #: a search descent stops when the arm read back lags the command by this much more than it
    #: did before in that descent (the finger rests on something that reports no touch); None:
    #: the robot description's ``procedure.search_block_m`` (NICO: 5 mm)
    search_block_m: float | None = None
    touch_wait_s: float = 0.5  # wait for the touch after a move has ended
    #: a touch farther than this from where the read-back joints put the fingertip on the
    #: located screen is a ghost (an event while the finger was elsewhere): skipped, noted in
    #: the dataset's metadata, and the wait goes on [mm]; None: every touch is taken. The real
    #: NICO lands 1-3 cm from where the simulator puts it (the paper)
    ghost_mm: float | None = 50.0
    reference: str = "auto"  # how the finger reaches the reference points: auto | teach
    #: reference points (auto mode aims at these pixels of the screen guess); empty: three edge
    #: points of the guessed reachable area, as the paper did (the largest triangle in it)
    reference_px: tuple[tuple[float, float], ...] = ()
    n_reference: int = 3  # teach mode: how many points the user touches
    #: the touch move: "vertical": to the pose above the target first, then down onto it in
    #: duration_s; or "direct": from the lift pose above the previous target straight to the
    #: goal in one move (the finger meets the glass while it still travels: on the twin M1's
    #: error grows to about 5 cm)
    approach: str = "vertical"
    #: the IK the touches are aimed with (jaxcal.kinematics.reach.IK_METHODS): "posture", whose
    #: posture follows the target continuously; "starts", the earlier one, from the nearest of
    #: many finger-down postures; "posture+starts", the first where it reaches, else the second
    ik: str = "posture"
    workspace_step_px: float = 40.0
    margin_px: float = 60.0  # targets keep this far inside the workspace and the panel
    #: the screen-moved check (jaxcal.calib.checks): after every check_every target touches a
    #: descent at the first target's pixel, compared with one made before the targets; 0: off
    check_every: int = 0
    #: ... the collection stops when a check touches farther than this from the reference [mm,
    #: located screen] (CHECK_MM: see jaxcal.calib.checks)
    check_mm: float = CHECK_MM

    def __post_init__(self):
        check_choice("reference mode", self.reference, ("auto", "teach"))
        positive = (
            "duration_s",
            "hover_m",
            "step_m",
            "step_duration_s",
            "touch_wait_s",
            "step_wait_s",
            "search_m",
            "search_step_m",
            "search_inward_px",
            "search_block_m",
            "workspace_step_px",
        )
        for name in positive:
            v = getattr(self, name)
            if v is None and name == "search_block_m":  # the robot's
                continue
            if not (np.isfinite(v) and v > 0):
                raise InvalidValueError(f"CalibrationConfig.{name} must be > 0, got {v}")
        if not self.search_max_m >= self.search_m:
            raise InvalidValueError(
                f"search_max_m must be >= search_m ({self.search_m}), got {self.search_max_m}"
            )
        if self.max_press_m < 0 or self.start_above_m < 0 or self.press_m < 0:
            raise InvalidValueError("start_above_m, max_press_m and press_m must be >= 0")
        if not (np.isfinite(self.max_depth_m) and self.max_depth_m > self.max_press_m):
            raise InvalidValueError(
                f"max_depth_m must be more than max_press_m ({self.max_press_m} m: the descents "
                f"go that deep), got {self.max_depth_m}"
            )
        if self.reference_px and len(self.reference_px) < 3:
            raise InvalidValueError("reference_px needs at least 3 pixels (or none: edge points)")
        if self.n_reference < 3:
            raise InvalidValueError(f"n_reference must be >= 3, got {self.n_reference}")
        check_choice("approach", self.approach, ("direct", "vertical"))
        check_choice("IK solver (ik)", self.ik, IK_METHODS)
        if not isinstance(self.check_every, int) or isinstance(self.check_every, bool):
            raise InvalidValueError(f"check_every must be an integer, got {self.check_every!r}")
        if self.check_every < 0:
            raise InvalidValueError(
                f"check_every must be >= 0 (touches between screen checks; 0: no checks), "
                f"got {self.check_every}"
            )
        if self.ghost_mm is not None and not (np.isfinite(self.ghost_mm) and self.ghost_mm > 0):
            raise InvalidValueError(f"ghost_mm must be > 0 mm or None (off), got {self.ghost_mm}")
        if not (np.isfinite(self.check_mm) and self.check_mm > 0):
            raise InvalidValueError(f"check_mm must be > 0 mm, got {self.check_mm}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {
            k: (
                [list(p) for p in v]
                if k == "reference_px"
                else list(v)
                if isinstance(v, tuple)
                else v
            )
            for k, v in d.items()
        }

    @classmethod
    def from_dict(cls, d: dict) -> CalibrationConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - fields
        if unknown:
            raise InvalidValueError(
                f"unknown calibration settings {sorted(unknown)}; valid: {sorted(fields)}"
            )
        d = dict(d)
        for k in ("grid_shape", "line_counts"):
            if d.get(k) is not None:
                d[k] = tuple(d[k])
        if "reference_px" in d:
            d["reference_px"] = tuple(tuple(p) for p in d["reference_px"])
        return cls(**d)

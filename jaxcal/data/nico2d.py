"""Reader of the real NICO touchscreen measurements (nico-2d-calibration, 2-second runs).

Format (dataset README): plain text, one row per touch, rows aligned across the files of one
experiment; ``*_cartesian_targets.txt`` x y z [m], ``*_joint_targets.txt`` / ``*_joint_results.txt``
six NICO degrees, ``*_cartesian_results.txt`` px_x px_y. This module returns arrays in jaxcal's
units (joint angles in radians, in the ``nico-right`` description's joint order). The
calibration dataset type (a later layer) wraps it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.paths import nico_dataset
from jaxcal.robot.description import load_robot

#: the robot description of the arm the recordings are of
ROBOT = "nico-right"


def deg_scales() -> np.ndarray:
    """NICO degrees per joint degree, per joint of the recorded arm (its description's servo
    table: the wrists' gears make wrist_z motor degrees / 2, wrist_x / 4; the dataset README)."""
    return np.array([s.deg_scale for s in load_robot(ROBOT).servos])


def nico_deg_to_rad(deg) -> np.ndarray:
    """NICO (motor) degrees, shape (..., 6), in the recordings' joint order -> joint angles
    [rad]."""
    deg = np.asarray(deg, dtype=float)
    scale = deg_scales()
    if deg.shape[-1:] != scale.shape:
        raise ShapeError(f"expected NICO degrees of shape (..., {len(scale)}), got {deg.shape}")
    return np.deg2rad(deg / scale)


def rad_to_nico_deg(q) -> np.ndarray:
    """Joint angles [rad], shape (..., 6) -> NICO (motor) degrees."""
    q = np.asarray(q, dtype=float)
    scale = deg_scales()
    if q.shape[-1:] != scale.shape:
        raise ShapeError(f"expected joint angles of shape (..., {len(scale)}), got {q.shape}")
    return np.rad2deg(q) * scale


@dataclasses.dataclass(frozen=True)
class Nico2sRuns:
    """The 2-second runs, all sessions stacked (shape (n, ...) each).

    Attributes:
        session: session name per row ('grid', 'line_diagonal_1', ..., 'random_ne', ...).
        target_m: commanded simulator targets C_S [m], (n, 3).
        q_goal: joint goals J_S sent to the motors [rad], (n, 6).
        q_read: joint positions read back after the move J_R [rad], (n, 6).
        touch_px: real touch C_R [px], (n, 2).
    """

    session: np.ndarray
    target_m: np.ndarray
    q_goal: np.ndarray
    q_read: np.ndarray
    touch_px: np.ndarray

    def __len__(self) -> int:
        return len(self.session)

    def select(self, mask: np.ndarray) -> Nico2sRuns:
        return Nico2sRuns(*(getattr(self, f.name)[mask] for f in dataclasses.fields(self)))


def load_2s_runs(root: Path | None = None) -> Nico2sRuns:
    """Read every 2-s session under ``root`` (default: the shared dataset's ``model1/2seconds``)."""
    root = Path(root) if root is not None else nico_dataset() / "model1" / "2seconds"
    prefixes = sorted(
        p.with_name(p.name[: -len("_cartesian_targets.txt")])
        for p in root.rglob("*_cartesian_targets.txt")
    )
    if not prefixes:
        raise InvalidValueError(
            f"no '*_cartesian_targets.txt' files under {root}: not a 2-s run folder"
        )
    cols: dict[str, list] = {k: [] for k in ("session", "target", "goal", "read", "px")}
    for prefix in prefixes:
        target = np.loadtxt(f"{prefix}_cartesian_targets.txt", ndmin=2)
        goal = np.loadtxt(f"{prefix}_joint_targets.txt", ndmin=2)
        read = np.loadtxt(f"{prefix}_joint_results.txt", ndmin=2)
        px = np.loadtxt(f"{prefix}_cartesian_results.txt", ndmin=2)
        if not len(target) == len(goal) == len(read) == len(px):
            raise InvalidValueError(f"files of session {prefix} have different row counts")
        name = prefix.name
        if name == "random":
            name = f"random_{prefix.parent.name}"
        cols["session"] += [name] * len(target)
        cols["target"].append(target)
        cols["goal"].append(goal)
        cols["read"].append(read)
        cols["px"].append(px)
    return Nico2sRuns(
        session=np.asarray(cols["session"]),
        target_m=np.vstack(cols["target"]),
        q_goal=nico_deg_to_rad(np.vstack(cols["goal"])),
        q_read=nico_deg_to_rad(np.vstack(cols["read"])),
        touch_px=np.vstack(cols["px"]),
    )


def load_xy_runs(root: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 1-s or 3-s runs under ``root`` (e.g. ``model1/1second``): (session (n,), target x, y
    (n, 2) [m], touch (n, 2) [px]); their files are comma separated and keep no z or joints."""
    root = Path(root)
    prefixes = sorted(
        p.with_name(p.name[: -len("_position_target.txt")])
        for p in root.rglob("*_position_target.txt")
    )
    if not prefixes:
        raise InvalidValueError(f"no '*_position_target.txt' files under {root}: not a 1-s/3-s run")
    session, xy, px = [], [], []
    for prefix in prefixes:
        t = np.loadtxt(f"{prefix}_position_target.txt", delimiter=",", ndmin=2)
        r = np.loadtxt(f"{prefix}_position_result.txt", delimiter=",", ndmin=2)
        if len(t) != len(r):
            raise InvalidValueError(f"files of session {prefix} have different row counts")
        name = prefix.name if prefix.name != "random" else f"random_{prefix.parent.name}"
        session += [name] * len(t)
        xy.append(t)
        px.append(r)
    return np.asarray(session), np.vstack(xy), np.vstack(px)

"""The two interfaces every backend implements: :class:`Arm` and :class:`Touchscreen`.

Backends speak numpy on the host (joint angles in radians, in the arm's joint order; touches in
screen pixels, origin top-left). The calibration code only ever receives these objects: whatever
truth a backend holds (the twin's hidden profile) stays behind them.
"""

from __future__ import annotations

import abc
import dataclasses

import numpy as np

from jaxcal.errors import HardwareError, LimitError, ShapeError


@dataclasses.dataclass(frozen=True)
class Touch:
    """One press on the screen.

    Attributes:
        px, py: touch-down position [px], origin top-left, x to the right, y down.
        t: time of the touch-down [s] on the backend's clock (simulated time on the twin).
    """

    px: float
    py: float
    t: float


class Arm(abc.ABC):
    """A position-controlled arm.

    Subclasses implement ``_read``, ``_move``, ``_set_torque`` and ``_close``; this class does the
    checks that must hold for every backend (shapes, NaN, joint limits, speed limits) so that no
    backend can be sent an illegal command.

    Attributes:
        joint_names: joint order of every array.
        lower, upper: joint limits [rad], shape (n,).
        max_speed: speed limits [rad/s], shape (n,).
    """

    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    max_speed: np.ndarray

    def __init__(self, joint_names, lower, upper, max_speed):
        self.joint_names = tuple(joint_names)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.max_speed = np.asarray(max_speed, dtype=float)
        self._closed = False
        self._torque = True

    # -- public, checked ------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def read_joints(self) -> np.ndarray:
        """Present joint angles [rad], shape (n,)."""
        self._check_open()
        return np.asarray(self._read(), dtype=float)

    def check_goal(self, q_goal, duration: float, q_from=None) -> tuple[np.ndarray, np.ndarray]:
        """Validate a move; return ``(q_goal, speeds [rad/s])`` or raise LimitError.

        Speeds follow NICO's software: ``|q_goal - q_from| / duration`` per joint."""
        q_goal = np.asarray(q_goal, dtype=float)
        if q_goal.shape != (self.n_joints,):
            raise ShapeError(f"q_goal must have shape ({self.n_joints},) [rad], got {q_goal.shape}")
        if not np.all(np.isfinite(q_goal)):
            raise LimitError(f"q_goal contains NaN or inf: {q_goal}")
        if not (np.isfinite(duration) and duration > 0):
            raise LimitError(f"duration must be a positive number of seconds, got {duration}")
        bad = (q_goal < self.lower) | (q_goal > self.upper)
        if np.any(bad):
            details = ", ".join(
                f"{n}={g:.4f} not in [{lo:.4f}, {hi:.4f}]"
                for n, g, lo, hi, b in zip(self.joint_names, q_goal, self.lower, self.upper, bad)
                if b
            )
            raise LimitError(f"goal outside the joint limits [rad]: {details}")
        q_from = self.read_joints() if q_from is None else np.asarray(q_from, dtype=float)
        speeds = np.abs(q_goal - q_from) / duration
        fast = speeds > self.max_speed * (1 + 1e-9)
        if np.any(fast):
            details = ", ".join(
                f"{n} needs {s:.3f} rad/s > {m:.3f}"
                for n, s, m, f in zip(self.joint_names, speeds, self.max_speed, fast)
                if f
            )
            raise LimitError(f"move too fast for {duration} s: {details}; give a longer duration")
        return q_goal, speeds

    def move_to(self, q_goal, duration: float) -> None:
        """Move to ``q_goal`` [rad] in about ``duration`` [s]; returns when the motion has ended.

        Raises LimitError (nothing moves) for goals outside the joint limits or moves faster than
        the speed limits."""
        self._check_open()
        q_goal, speeds = self.check_goal(q_goal, duration)
        if not self._torque:
            self.set_torque(True)
        self._move(q_goal, speeds, float(duration))

    def set_torque(self, enabled: bool) -> None:
        """Torque on (holds position) or off (limp: the arm can be moved by hand)."""
        self._check_open()
        self._set_torque(bool(enabled))
        self._torque = bool(enabled)

    def teach(self) -> _TeachMode:
        """Context manager: torque off, the user guides the arm and reads joints; torque back on
        (holding the present position) on exit."""
        return _TeachMode(self)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _check_open(self):
        if self._closed:
            raise HardwareError(f"{type(self).__name__} is closed")

    # -- backend hooks --------------------------------------------------------------------------
    @abc.abstractmethod
    def _read(self) -> np.ndarray: ...

    @abc.abstractmethod
    def _move(self, q_goal: np.ndarray, speeds: np.ndarray, duration: float) -> None: ...

    @abc.abstractmethod
    def _set_torque(self, enabled: bool) -> None:
        """Torque on/off. Turning it on must first set the goal to the present position, so that
        nothing jumps (e.g. when teach mode ends)."""

    @abc.abstractmethod
    def _close(self) -> None: ...


class _TeachMode:
    def __init__(self, arm: Arm):
        self.arm = arm

    def __enter__(self) -> Arm:
        self.arm.set_torque(False)
        return self.arm

    def __exit__(self, *exc):
        if not self.arm._closed:
            self.arm.set_torque(True)
        return False


class Touchscreen(abc.ABC):
    """A touchscreen that reports one touch per press.

    Attributes:
        resolution_px: (width, height) [px].
        size_mm: physical (width, height) of the active area [mm], or None when unknown.
    """

    resolution_px: tuple[int, int]
    size_mm: tuple[float, float] | None

    @abc.abstractmethod
    def wait_touch(self, timeout: float) -> Touch | None:
        """The next touch-down within ``timeout`` seconds, or None."""

    @abc.abstractmethod
    def flush(self) -> None:
        """Drop touches that are pending."""

    def events_lost(self) -> int:
        """How many times since the last :meth:`flush` the screen may have lost a press
        (events dropped by the kernel, the device unplugged and back): 0 when it cannot have.
        The procedure presses again after a miss that this says may be a lost touch."""
        return 0

    def close(self) -> None:  # noqa: B027 - optional hook
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

"""The servos of an arm as they are mounted: drive modes and shadow servos (Protocol 2.0).

An X-series servo turns the other way when its ``Drive_Mode`` bit 0 is set (``reverse``), and
a servo whose ``Secondary_ID`` is N executes the writes addressed to servo N without answering
them: a WidowX's shoulder and elbow each have a second servo, mounted mirrored (reversed), that
follows its primary this way. jaxcal's ticks are the registers' values, whatever the drive mode.

:class:`MountedServos` wraps a :class:`~jaxcal.backends.dynamixel.servos.ServoModel` of the
primaries (in register ticks, as the arm's servo table expects them) into one of the physical
servos a virtual bus serves: every servo turns its shaft (physical ticks: the bus applies each
servo's ``Drive_Mode`` register between the two), the shadows sit on their primary's joint, and
each servo powers on with the drive mode and secondary id the servo table says
(:meth:`MountedServos.eeprom`). A servo whose ``Drive_Mode`` register is changed then turns its
joint the wrong way, as a real one would; :meth:`MountedServos.set_slip` makes a shadow read
off its primary (a slipped horn, a stripped gear): what the driver reports as a disagreement.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from jaxcal.robot.motor import TICKS_PER_REV
from jaxcal.robot.servo_table import MotorConfig

#: Drive_Mode bit 0: the servo turns the other way
REVERSE_BIT = 1
#: Secondary_ID of a servo that follows no other (the X series' default)
NO_SECONDARY_ID = 255


def mirror(ticks: float) -> float:
    """Ticks turned the other way about the centre (2048 <-> 2048)."""
    return TICKS_PER_REV - ticks


def reversed_modes(config: MotorConfig) -> dict[int, bool]:
    """Per servo id (primaries and shadows), whether the servo table has it reversed: a shadow
    is reversed relative to its primary when mounted mirrored (direction -1)."""
    out = {}
    for m in config.motors:
        out[m.id] = m.drive_mode == "reverse"
        for sid, direction in m.shadows:
            out[sid] = out[m.id] != (direction < 0)
    return out


def primary_of(config: MotorConfig) -> dict[int, int]:
    """Shadow id -> its primary's id."""
    return {sid: m.id for m in config.motors for sid, _ in m.shadows}


def needs_mounting(config: MotorConfig) -> bool:
    """Whether the servo table has a shadow or a reversed servo."""
    return any(m.shadows or m.drive_mode != "normal" for m in config.motors)


class MountedServos:
    """The physical servos of an arm around ``inner`` (a ServoModel of the primaries in
    register ticks) for the servo table ``config`` (see the module docstring). Picklable as
    long as ``inner`` is."""

    def __init__(self, inner, config: MotorConfig):
        self.inner = inner
        self._reverse = reversed_modes(config)
        self._primary = primary_of(config)
        self._slip: dict[int, float] = {}

    # -- what the bus sets the servos up with --------------------------------------------------
    def eeprom(self, dxl_id: int) -> Mapping[str, int]:
        """The register values (by name) servo ``dxl_id`` powers on with."""
        return {
            "drive_mode": REVERSE_BIT if self._reverse[dxl_id] else 0,
            "secondary_id": self._primary.get(dxl_id, NO_SECONDARY_ID),
        }

    # -- ServoModel, in physical ticks ---------------------------------------------------------
    def ids(self) -> Sequence[int]:
        return (*self.inner.ids(), *self._primary)

    def model_number(self, dxl_id: int) -> int:
        return self.inner.model_number(self._primary.get(dxl_id, dxl_id))

    def set_torque(self, dxl_id: int, enabled: bool) -> None:
        if dxl_id not in self._primary:  # a shadow adds its torque to its primary's joint
            self.inner.set_torque(dxl_id, enabled)

    def set_goal(self, dxl_id: int, goal_ticks: float, speed_ticks_s: float) -> None:
        if dxl_id not in self._primary:  # a shadow's goal is its primary's (Secondary_ID)
            self.inner.set_goal(dxl_id, self._register(dxl_id, goal_ticks), speed_ticks_s)

    def present(self, dxl_id: int) -> float:
        primary = self._primary.get(dxl_id, dxl_id)
        ticks = self.inner.present(primary) + self._slip.get(dxl_id, 0.0)
        return self._register(dxl_id, ticks)  # register <-> physical: the same mirror

    def moving(self, dxl_id: int) -> bool:
        return self.inner.moving(self._primary.get(dxl_id, dxl_id))

    def error_bits(self, dxl_id: int) -> int:
        return 0 if dxl_id in self._primary else self.inner.error_bits(dxl_id)

    def advance(self, dt_s: float) -> None:
        self.inner.advance(dt_s)

    def __getattr__(self, name: str):  # the inner model's test helpers (call_model)
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    # -- faults ---------------------------------------------------------------------------------
    def set_slip(self, dxl_id: int, ticks: float) -> None:
        """Make servo ``dxl_id`` read ``ticks`` off where its joint puts it (0: none)."""
        self._slip[int(dxl_id)] = float(ticks)

    def _register(self, dxl_id: int, ticks: float) -> float:
        """Physical ticks of ``dxl_id`` as the servo table expects its register (or back)."""
        return mirror(ticks) if self._reverse[dxl_id] else ticks


def mounted(inner, config: MotorConfig):
    """``inner`` as mounted on an arm with the servo table ``config``: a :class:`MountedServos`
    where it has shadows or reversed servos, else ``inner`` itself."""
    return MountedServos(inner, config) if needs_mounting(config) else inner


# -- what the driver checks ---------------------------------------------------------------------
def mounting_errors(read, config: MotorConfig, protocol: float) -> list[str]:
    """What differs between the servos on the bus and the servo table ``config``: every
    servo's ``Drive_Mode`` bit 0 and every shadow's ``Secondary_ID``. ``read(id, name)`` reads
    one register of the P2.0 table by name. Protocol 1.0 has neither register: a servo table
    with shadows is refused there, and drive modes are the firmware's (nothing to read)."""
    if float(protocol) != 2.0:
        shadowed = [m.joint for m in config.motors if m.shadows]
        reverse = [m.joint for m in config.motors if m.drive_mode != "normal"]
        return [
            f"{what} of {joints} need Protocol 2.0 (the servo table is on Protocol {protocol:g})"
            for what, joints in (("the shadow servos", shadowed), ("the drive modes", reverse))
            if joints
        ]
    errors = []
    joint_of = {m.id: m.joint for m in config.motors}
    joint_of.update({sid: f"{m.joint}'s shadow" for m in config.motors for sid, _ in m.shadows})
    primary = primary_of(config)
    for dxl_id, reverse in reversed_modes(config).items():
        mode = read(dxl_id, "drive_mode")
        if bool(mode & REVERSE_BIT) != reverse:
            want = "reverse (bit 0 set)" if reverse else "normal (bit 0 clear)"
            errors.append(
                f"servo id {dxl_id} ({joint_of[dxl_id]}) has Drive_Mode {mode}; the servo table "
                f"says {want}: it would turn its joint the wrong way"
            )
        if dxl_id in primary and (got := read(dxl_id, "secondary_id")) != primary[dxl_id]:
            errors.append(
                f"servo id {dxl_id} ({joint_of[dxl_id]}) has Secondary_ID {got}, not "
                f"{primary[dxl_id]}: it would not follow its primary"
            )
    return errors


def disagreements(ticks: Mapping[int, int], config: MotorConfig, tolerance: int) -> dict[int, str]:
    """The shadows (by id, what is wrong) whose present position (register ticks, ``ticks`` by
    id) is more than ``tolerance`` ticks off their primary's."""
    out = {}
    for sid, pid in primary_of(config).items():
        off = int(ticks[sid]) - int(ticks[pid])
        if abs(off) > tolerance:
            out[sid] = f"servo id {sid} reads {off:+d} ticks off its primary, servo id {pid}"
    return out

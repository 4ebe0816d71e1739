"""Dynamixel control tables, model numbers, speed units and error bits (Protocol 1.0 and 2.0).

Sources: ROBOTIS e-manual, MX-28/MX-64/MX-106 (Protocol 1.0) and X-series / MX(2.0) (Protocol 2.0)
control tables. Only what jaxcal reads or writes, plus what the virtual bus needs to answer like a
servo, is listed. Multi-byte registers are little-endian.
"""

from __future__ import annotations

import dataclasses
import math

from jaxcal.errors import check_choice
from jaxcal.robot.servo_models import MODEL_NUMBERS

#: The protocols jaxcal speaks.
PROTOCOLS: tuple[float, ...] = (1.0, 2.0)


@dataclasses.dataclass(frozen=True)
class Register:
    """One control-table entry: ``address`` (byte offset) and ``size`` [bytes]."""

    name: str
    address: int
    size: int

    @property
    def end(self) -> int:
        """First address after this register."""
        return self.address + self.size


@dataclasses.dataclass(frozen=True)
class ControlTable:
    """The registers of one protocol's control table that jaxcal uses.

    Attributes:
        protocol: 1.0 or 2.0.
        size: bytes of table the virtual bus keeps per servo.
        speed_rpm_per_unit: one unit of ``goal_speed`` [rpm] (0 means "maximum / no limit" on both
            protocols, so jaxcal never sends 0).
        speed_max_units: the largest ``goal_speed`` jaxcal sends.
        goal_block: (start address, size) of the one sync write that carries goal and speed.
        state_block: (start address, size) of the block read every poll (position, moving, ...).
    """

    protocol: float
    size: int
    model_number: Register
    id: Register
    baud_rate: Register
    return_delay: Register
    status_return_level: Register
    torque_enable: Register
    goal_position: Register
    goal_speed: Register  # P1.0 "moving speed", P2.0 "profile velocity"
    present_position: Register
    present_speed: Register
    present_voltage: Register
    present_temperature: Register
    moving: Register
    min_position: Register  # P1.0 CW angle limit, P2.0 min position limit
    max_position: Register  # P1.0 CCW angle limit, P2.0 max position limit
    shutdown: Register  # alarm shutdown (which hardware errors turn torque off)
    operating_mode: Register | None  # P2.0 only (3 = position control)
    hardware_error: Register | None  # P2.0 only
    drive_mode: Register | None  # P2.0 only (bit 0: reverse)
    secondary_id: Register | None  # P2.0 only (follow this id's writes; 255: none)
    speed_rpm_per_unit: float
    speed_max_units: int

    @property
    def goal_block(self) -> tuple[int, int]:
        start = min(self.goal_position.address, self.goal_speed.address)
        end = max(self.goal_position.end, self.goal_speed.end)
        if end - start != self.goal_position.size + self.goal_speed.size:
            raise AssertionError("goal position and speed must be adjacent")
        return start, end - start

    @property
    def state_block(self) -> tuple[int, int]:
        regs = (self.present_position, self.moving, self.present_temperature)
        start = min(r.address for r in regs)
        return start, max(r.end for r in regs) - start

    def encode_goal_block(self, goal_ticks: int, speed_units: int) -> list[int]:
        """The bytes of :attr:`goal_block` for one servo (goal and speed in their table order)."""
        start, size = self.goal_block
        out = [0] * size
        for reg, value in ((self.goal_position, goal_ticks), (self.goal_speed, speed_units)):
            out[reg.address - start : reg.end - start] = to_bytes(value, reg.size)
        return out

    def speed_units(self, motor_rad_s: float) -> int:
        """Motor-shaft speed [rad/s] -> ``goal_speed`` units, rounded and clamped to
        [1, speed_max_units]: never 0, which both protocols read as "as fast as possible"."""
        rpm = abs(float(motor_rad_s)) * 60.0 / (2.0 * math.pi)
        return int(min(max(round(rpm / self.speed_rpm_per_unit), 1), self.speed_max_units))

    def units_to_rad_s(self, units: int) -> float:
        """``goal_speed`` units -> motor-shaft speed [rad/s]; 0 (no limit) -> inf."""
        if units == 0:
            return math.inf
        return units * self.speed_rpm_per_unit * 2.0 * math.pi / 60.0


def _r(name: str, address: int, size: int) -> Register:
    return Register(name, address, size)


#: MX-28 / MX-64 / MX-106, Protocol 1.0 (NICO's arm servos).
P1_TABLE = ControlTable(
    protocol=1.0,
    size=74,
    model_number=_r("model_number", 0, 2),
    id=_r("id", 3, 1),
    baud_rate=_r("baud_rate", 4, 1),
    return_delay=_r("return_delay", 5, 1),  # 2 us per unit
    min_position=_r("cw_angle_limit", 6, 2),
    max_position=_r("ccw_angle_limit", 8, 2),
    status_return_level=_r("status_return_level", 16, 1),
    shutdown=_r("alarm_shutdown", 18, 1),
    torque_enable=_r("torque_enable", 24, 1),
    goal_position=_r("goal_position", 30, 2),
    goal_speed=_r("moving_speed", 32, 2),
    present_position=_r("present_position", 36, 2),
    present_speed=_r("present_speed", 38, 2),
    present_voltage=_r("present_voltage", 42, 1),  # 0.1 V per unit
    present_temperature=_r("present_temperature", 43, 1),  # deg C
    moving=_r("moving", 46, 1),
    operating_mode=None,
    hardware_error=None,
    drive_mode=None,
    secondary_id=None,
    speed_rpm_per_unit=0.114,
    speed_max_units=1023,
)
#: P1.0 registers that only the virtual bus needs.
P1_TORQUE_LIMIT = _r("torque_limit", 34, 2)
P1_PRESENT_LOAD = _r("present_load", 40, 2)

#: X-series / MX(2.0), Protocol 2.0.
P2_TABLE = ControlTable(
    protocol=2.0,
    size=147,
    model_number=_r("model_number", 0, 2),
    id=_r("id", 7, 1),
    baud_rate=_r("baud_rate", 8, 1),
    return_delay=_r("return_delay", 9, 1),  # 2 us per unit
    drive_mode=_r("drive_mode", 10, 1),
    operating_mode=_r("operating_mode", 11, 1),
    secondary_id=_r("secondary_id", 12, 1),
    max_position=_r("max_position_limit", 48, 4),
    min_position=_r("min_position_limit", 52, 4),
    shutdown=_r("shutdown", 63, 1),
    torque_enable=_r("torque_enable", 64, 1),
    status_return_level=_r("status_return_level", 68, 1),
    hardware_error=_r("hardware_error_status", 70, 1),
    goal_speed=_r("profile_velocity", 112, 4),
    goal_position=_r("goal_position", 116, 4),
    moving=_r("moving", 122, 1),
    present_speed=_r("present_velocity", 128, 4),
    present_position=_r("present_position", 132, 4),
    present_voltage=_r("present_input_voltage", 144, 2),  # 0.1 V per unit
    present_temperature=_r("present_temperature", 146, 1),  # deg C
    speed_rpm_per_unit=0.229,
    speed_max_units=1023,
)
#: P2.0 operating mode for position control (0..4095 within one turn).
P2_POSITION_MODE = 3
#: P2.0 EEPROM ends here: writes below it are refused while torque is on.
P2_EEPROM_END = 64

#: Status return level that answers every instruction (P1.0 and P2.0).
STATUS_RETURN_ALL = 2


def table_for(protocol: float) -> ControlTable:
    """The control table of ``protocol`` (1.0 or 2.0)."""
    check_choice("Dynamixel protocol", float(protocol), PROTOCOLS)
    return P1_TABLE if float(protocol) == 1.0 else P2_TABLE


def model_name(model_number: int) -> str:
    """A readable name for a model number ("MX-64 (P1.0)"), or "unknown"."""
    for name, by_protocol in MODEL_NUMBERS.items():
        for protocol, number in by_protocol.items():
            if number == model_number:
                return f"{name} (P{protocol})"
    return "unknown"


# -- error bits -----------------------------------------------------------------------------------
#: Protocol 1.0 status-packet error byte.
P1_ERROR_BITS: dict[int, str] = {
    1: "input voltage",
    2: "angle limit",
    4: "overheating",
    8: "range",
    16: "checksum",
    32: "overload",
    64: "instruction",
}
P1_ERR_VOLTAGE, P1_ERR_ANGLE, P1_ERR_OVERHEAT, P1_ERR_RANGE = 1, 2, 4, 8
P1_ERR_CHECKSUM, P1_ERR_OVERLOAD, P1_ERR_INSTRUCTION = 16, 32, 64

#: Protocol 2.0 status-packet error byte: bit 7 = alert (read Hardware Error Status), bits 0-6 =
#: an error number.
P2_ALERT = 0x80
P2_ERROR_NUMBERS: dict[int, str] = {
    1: "result fail",
    2: "instruction",
    3: "CRC",
    4: "data range",
    5: "data length",
    6: "data limit",
    7: "access",
}
P2_ERR_INSTRUCTION, P2_ERR_CRC, P2_ERR_ACCESS = 2, 3, 7
#: Protocol 2.0 Hardware Error Status (address 70) bits.
P2_HW_ERROR_BITS: dict[int, str] = {
    1: "input voltage",
    4: "overheating",
    8: "motor encoder",
    16: "electrical shock",
    32: "overload",
}


def describe_bits(bits: int, names: dict[int, str]) -> list[str]:
    """Names of the set bits (unknown bits as hex)."""
    out = [name for bit, name in names.items() if bits & bit]
    rest = bits & ~sum(names)
    if rest:
        out.append(f"unknown bits 0x{rest:02x}")
    return out


# -- bytes ----------------------------------------------------------------------------------------
def to_bytes(value: int, size: int) -> list[int]:
    """Little-endian bytes of ``value`` (two's complement for negatives)."""
    value = int(value) & ((1 << (8 * size)) - 1)
    return [(value >> (8 * i)) & 0xFF for i in range(size)]


def from_bytes(data, signed: bool = False) -> int:
    """Little-endian integer from ``data``."""
    return int.from_bytes(bytes(data), "little", signed=signed)

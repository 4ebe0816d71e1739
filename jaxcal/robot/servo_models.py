"""The servo models jaxcal knows: which model number each answers with on each Dynamixel
protocol (ROBOTIS e-manual), and Seed Robotics boards (NICO's wrists and hands), which emulate a
Dynamixel. A robot's servo table (:mod:`jaxcal.robot.servo_table`) names its servos' models from
these; the Dynamixel driver checks what each servo answers against them."""

from __future__ import annotations

from jaxcal.errors import InvalidValueError

# -- model numbers --------------------------------------------------------------------------------
#: Model number each motor type answers with, per protocol (ROBOTIS e-manual).
MODEL_NUMBERS: dict[str, dict[float, int]] = {
    "MX-28": {1.0: 29, 2.0: 30},
    "MX-64": {1.0: 310, 2.0: 311},
    "MX-106": {1.0: 320, 2.0: 321},
    "XL430-W250": {2.0: 1060},
    "XM430-W210": {2.0: 1030},
    "XM430-W350": {2.0: 1020},
    "XH430-W350": {2.0: 1010},
    "XM540-W270": {2.0: 1120},
}
#: Prefix of Seed Robotics boards (NICO's wrists and hands): they emulate a Dynamixel and their
#: model number is not documented, so any answer is accepted.
SEED_ROBOTICS_PREFIX = "SR-"


def check_motor_type(motor_type: str) -> str:
    """Return ``motor_type`` if jaxcal knows it, else raise InvalidValueError listing the known."""
    if motor_type in MODEL_NUMBERS or motor_type.startswith(SEED_ROBOTICS_PREFIX):
        return motor_type
    raise InvalidValueError(
        f"unknown motor type {motor_type!r}; valid choices: {sorted(MODEL_NUMBERS)} "
        f"or a Seed Robotics board '{SEED_ROBOTICS_PREFIX}*'"
    )


def expected_model_number(motor_type: str, protocol: float) -> int | None:
    """The model number ``motor_type`` answers with on ``protocol``; None for Seed Robotics
    boards (accepted as they answer). Raises InvalidValueError for unknown types or a type that
    does not speak ``protocol``."""
    check_motor_type(motor_type)
    if motor_type.startswith(SEED_ROBOTICS_PREFIX):
        return None
    by_protocol = MODEL_NUMBERS[motor_type]
    if float(protocol) not in by_protocol:
        raise InvalidValueError(
            f"motor type {motor_type!r} does not speak Protocol {protocol}; "
            f"it speaks {sorted(by_protocol)}"
        )
    return by_protocol[float(protocol)]

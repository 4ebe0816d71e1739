"""NICO's arm on Dynamixel servos (real ``dynamixel_sdk``), and a virtual bus to test it on.

- ``control_table``: Protocol 1.0 / 2.0 registers, speed units, error bits (the servo models
  and their model numbers: :mod:`jaxcal.robot.servo_models`; the arm's servo table, NICO's JSON
  motor config with its joint [rad] <-> tick conversions: :mod:`jaxcal.robot.servo_table`).
- ``client``: retries and error decoding over the SDK (incl. the P1.0 bulk-read fix).
- ``driver``: :class:`DynamixelArm`, an :class:`~jaxcal.backends.base.Arm`.
- ``packets``, ``servos``, ``bus_server``, ``virtual_bus``: the virtual bus on a pty, with a
  pluggable :class:`ServoModel` behind it (:class:`KinematicServos` for tests; the twin's physics
  plugs in the same way).
- ``background``: :class:`BackgroundServos`, a servo model's physics in a process of its own, so
  that a slow model never holds up the bus's replies.
"""

from jaxcal.backends.dynamixel.background import BackgroundServos as BackgroundServos
from jaxcal.backends.dynamixel.bus_server import Instruction as Instruction
from jaxcal.backends.dynamixel.client import CommError as CommError
from jaxcal.backends.dynamixel.client import ServoError as ServoError
from jaxcal.backends.dynamixel.control_table import P1_TABLE as P1_TABLE
from jaxcal.backends.dynamixel.control_table import P2_TABLE as P2_TABLE
from jaxcal.backends.dynamixel.control_table import ControlTable as ControlTable
from jaxcal.backends.dynamixel.control_table import Register as Register
from jaxcal.backends.dynamixel.control_table import table_for as table_for
from jaxcal.backends.dynamixel.driver import DynamixelArm as DynamixelArm
from jaxcal.backends.dynamixel.driver import ServoState as ServoState
from jaxcal.backends.dynamixel.servos import KinematicServos as KinematicServos
from jaxcal.backends.dynamixel.servos import ServoFault as ServoFault
from jaxcal.backends.dynamixel.servos import ServoModel as ServoModel
from jaxcal.backends.dynamixel.virtual_bus import VirtualBus as VirtualBus
from jaxcal.backends.dynamixel.virtual_bus import serve as serve

"""Hardware and simulated backends behind one interface (numpy on the host; never JAX).

Every backend honours ``jaxcal.backends.base``: an :class:`Arm` refuses goals outside its joint
and speed limits before anything moves, and a :class:`Touchscreen` reports one touch per press.

May import (tests/test_architecture.py): kinematics, robot, modelio, data, geometry, errors,
paths, fileio."""

from jaxcal.backends.base import Arm as Arm
from jaxcal.backends.base import Touch as Touch
from jaxcal.backends.base import Touchscreen as Touchscreen

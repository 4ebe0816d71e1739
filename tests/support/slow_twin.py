"""A twin with slow physics, to test the virtual bus when a move costs much more wall time than
the driver's packet timeout. The bus process unpickles it: put this folder on its PYTHONPATH."""

import time

from jaxcal.backends.twin.servos import TwinServos

#: Wall seconds of CPU time burnt per simulated second (a 2-s move then costs about 0.5 s).
WALL_PER_SIM_S = 0.2


class SlowTwinServos(TwinServos):
    """TwinServos whose physics keeps the CPU busy for WALL_PER_SIM_S per simulated second, as a
    loaded machine makes it do, without changing what it computes."""

    def _run(self, seconds: float) -> None:
        super()._run(seconds)
        end = time.perf_counter() + WALL_PER_SIM_S * max(float(seconds), 0.0)
        while time.perf_counter() < end:  # busy, like physics (not a sleep)
            pass

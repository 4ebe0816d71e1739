"""The twin as hardware: a virtual Dynamixel bus on a pty with the twin's physics behind it
(:class:`~jaxcal.backends.twin.servos.TwinServos`), and its touchscreen as an evdev event stream.

What a client sees (printed by ``jaxcal twin serve``):

- ``serial port: /dev/pts/N`` -- open it with ``DynamixelArm(port, protocol=...)``;
- ``touch events: DIR/touch.events`` -- a FIFO of ``struct input_event`` records (multitouch
  protocol B, written with :class:`~jaxcal.backends.evdev.events.TouchEventWriter`);
- ``touch axes: DIR/touch.evemu`` -- an evemu header (no events) giving the axis ranges; its
  device name carries the pixel resolution. :func:`open_touchscreen` reads both and returns an
  :class:`~jaxcal.backends.evdev.touchscreen.EvdevTouchscreen`.

Axes: ``x`` in ``0 .. 16 (width - 1)``, ``y`` in ``0 .. 16 (height - 1)`` (integer pixels map to
axis values and back exactly), resolution 0 (unknown: the panel's size stays hidden, as with
``make_twin``'s touchscreen).

The physics runs in a process of its own beside the bus
(:class:`~jaxcal.backends.dynamixel.background.BackgroundServos`): the bus answers every packet
at once, from the latest simulated state, however long the physics takes (a packet waits at
most 5 ms for the physics of the packets before it, never for its own), and the physics gets
every goal, torque and clock step in the order the packets brought them. A servo whose goal
write the physics has not taken in yet answers "moving".

Simulated time (``time_mode``):

- ``"wall"`` (default of the command): simulated time follows the wall clock times
  ``time_scale``, also while nobody talks to the bus (a ticker advances it every 20 ms); on a
  machine too slow for that the twin falls behind the wall clock;
- ``"packet"``: every instruction packet advances the twin by ``dt_per_packet`` simulated
  seconds, nothing else does (deterministic: the same packets give the same physics, whatever the
  machine's speed; a client that waits in wall time waits for nothing). A reply shows the state
  after the steps of every earlier packet (its own step comes after it) whenever the physics
  keeps up with the packets;
- ``"move"``: packets take no time; a goal write runs that move to its end in simulated time
  (ramps, then the profile's ``settle_s``), exactly as ``make_twin``'s arm does in ``move_to``.
  While the physics runs it, every servo answers "moving" (with its position from before the
  move); the end state comes all at once. The simulated timeline is then the in-process twin's
  whatever the driver's polling, so both give the same touches and read-backs (what the
  hardware-in-the-loop test checks), as long as the driver keeps polling until the servos stop:
  ``DynamixelArm`` ends a move whose servos have not moved for its ``settle_s`` once the move's
  duration has passed in wall time, so each move's physics must take less wall time than the
  move's duration (for a 2-s move it takes about 0.1 s on 2 cores). Nothing else advances time.

The twin powers on holding its start pose with torque on (registers say so too) and, on Protocol
2.0, with return delay 0 (the driver cannot change it while the EEPROM is locked by the torque).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from multiprocessing import Pipe

from jaxcal.backends.dynamixel.background import BackgroundServos
from jaxcal.backends.dynamixel.bus_server import BusServer
from jaxcal.backends.dynamixel.control_table import to_bytes
from jaxcal.backends.dynamixel.mounting import mounted
from jaxcal.backends.dynamixel.virtual_bus import PtyBus, VirtualBus
from jaxcal.backends.twin import default_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.backends.twin.servos import FifoTouchSink, TwinServos
from jaxcal.backends.twin.touch_stream import TOUCH_AXES as TOUCH_AXES
from jaxcal.backends.twin.touch_stream import TOUCH_EVENTS as TOUCH_EVENTS
from jaxcal.backends.twin.touch_stream import (
    TouchFiles,
    open_touchscreen,
)
from jaxcal.backends.twin.touch_stream import touch_axes as touch_axes
from jaxcal.errors import HardwareError, InvalidValueError, check_choice

TIME_MODES = ("wall", "packet", "move")
_TICK_S = 0.02  # the wall-mode ticker's period [s]


def _load_profile(profile, robot=None):
    if profile is None:
        return default_profile(robot)
    return profile if isinstance(profile, TwinProfile) else TwinProfile.load(profile, robot)


def _make_servos(profile, seed, protocol, q_start, files, time_mode, sink):
    """The twin's servos, their physics in a worker thread of the bus process (the bus answers
    every packet at once, however long the physics of a move takes), mounted as the robot's
    servo table says (its shadows, its drive modes)."""
    resolution = tuple(int(v) for v in profile.get("screen", "resolution_px"))
    sink = sink(files.touch_path, files.absinfo, resolution)
    servos = TwinServos(
        profile,
        seed,
        protocol=protocol,
        q_start=q_start,
        touch_sink=sink,
        run_moves=time_mode == "move",
    )
    return mounted(BackgroundServos(servos), servos.config)


def _power_on_registers(protocol: float):
    """(register name, value) the twin's servos are configured with at power-on, in order."""
    regs = [("return_delay", 0)] if float(protocol) == 2.0 else []
    return regs + [("torque_enable", 1)]


def _clock(time_mode, time_scale, dt_per_packet):
    """(time_scale, dt_per_packet) of the bus for a time mode."""
    check_choice("time_mode", time_mode, TIME_MODES)
    if time_mode == "move":
        return 1.0, 0.0
    if time_mode == "packet":
        if not (dt_per_packet and dt_per_packet > 0):
            raise InvalidValueError(f"dt_per_packet must be > 0 s, got {dt_per_packet}")
        return 1.0, float(dt_per_packet)
    if not time_scale > 0:
        raise InvalidValueError(f"time_scale must be > 0, got {time_scale}")
    return float(time_scale), None


def _clock_note(time_mode: str, scale: float, dt) -> str:
    if time_mode == "wall":
        return f" (x{scale:g})"
    if time_mode == "packet":
        return f" ({dt:g} s per packet)"
    return " (each goal write runs its move)"


class TwinServer:
    """The twin served in a separate bus process (for tests and scripts); a context manager.

    Args:
        profile: TwinProfile, a TOML path, or None (default profile).
        seed: the twin's noise seed (default: the profile's).
        protocol: 1.0 or 2.0 (default: the profile's robot's).
        workdir: folder for the FIFO and the evemu header (default: a temporary one, removed
            by :meth:`stop`).
        time_mode, time_scale, dt_per_packet: see the module docstring.
        q_start: initial joints [rad] (default: the ``home`` keyframe).
        touch_sink: what writes the touches into the FIFO, called as ``touch_sink(path,
            absinfo, resolution_px)`` in the bus process (picklable; default FifoTouchSink;
            :class:`~jaxcal.backends.twin.touch_faults.FaultyTouchSink` injects touchscreen faults).
        robot: the arm of a profile given by its path or of the default profile (a
            description, a name or a path; default ``nico-right``).

    Attributes (after :meth:`start`): serial_port, touch_path, absinfo_path, resolution_px, bus
    (the :class:`~jaxcal.backends.dynamixel.VirtualBus`; prefer the methods here while a wall-mode
    ticker runs).
    """

    def __init__(
        self,
        profile=None,
        seed: int | None = None,
        protocol: float | None = None,
        workdir=None,
        *,
        time_mode: str = "move",
        time_scale: float = 1.0,
        dt_per_packet: float | None = 0.005,
        q_start=None,
        touch_sink=FifoTouchSink,
        robot=None,
    ):
        self.profile = _load_profile(profile, robot)
        self._sink = touch_sink
        protocol = self.profile.robot.protocol if protocol is None else protocol
        self.seed, self.protocol, self.workdir = seed, float(protocol), workdir
        self.q_start = q_start
        self.time_mode = time_mode
        self._time_scale, self._dt = _clock(time_mode, time_scale, dt_per_packet)
        self.resolution_px = tuple(int(v) for v in self.profile.get("screen", "resolution_px"))
        self.bus = self._files = self._ticker = None
        self._lock = threading.Lock()
        self._stop = threading.Event()

    def start(self) -> TwinServer:
        if self.bus is not None:
            return self
        self._files = TouchFiles(self.workdir, self.resolution_px)
        try:
            twin = (self.profile, self.seed, self.protocol, self.q_start)
            servos = _make_servos(*twin, self._files, self.time_mode, self._sink)
            bus = VirtualBus(
                servos, self.protocol, time_scale=self._time_scale, dt_per_packet=self._dt
            )
            bus.start()
            self.bus = bus
            for name, value in _power_on_registers(self.protocol):
                for dxl_id in servos.ids():
                    bus.write_register(dxl_id, name, value)
        except BaseException:
            self.stop()
            raise
        if self.time_mode == "wall":
            self._stop.clear()
            self._ticker = threading.Thread(target=self._tick, name="twin-clock", daemon=True)
            self._ticker.start()
        return self

    def _tick(self) -> None:
        while not self._stop.wait(_TICK_S):
            try:
                self.advance(0.0)  # the bus advances the wall time that passed before it
            except HardwareError:
                return

    @property
    def serial_port(self) -> str:
        return self._bus().port

    @property
    def touch_path(self) -> str:
        self._bus()
        return str(self._files.touch_path)

    @property
    def absinfo_path(self) -> str:
        self._bus()
        return str(self._files.absinfo_path)

    def _bus(self):
        if self.bus is None:
            raise HardwareError("TwinServer is not started")
        return self.bus

    def call_model(self, method: str, *args):
        """Call a :class:`TwinServos` method in the physics process (``touch_log``, ``sim_time``),
        once the physics has taken in every packet and call before."""
        with self._lock:
            return self._bus().call_model(method, *args)

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of simulated time pass (the arm holds where its servos hold it). Returns
        at once; :meth:`sim_time`, :meth:`touch_log` and :meth:`call_model` wait for it."""
        with self._lock:
            self._bus().advance(seconds)

    def sim_time(self) -> float:
        return self.call_model("sim_time")

    def touch_log(self) -> list[tuple[float, float, float]]:
        """Every touch the twin has sent: (px, py, t [simulated s])."""
        return self.call_model("touch_log")

    def touchscreen(self, **kwargs):
        """An EvdevTouchscreen reading this server's touch FIFO (see :func:`open_touchscreen`)."""
        return open_touchscreen(self.touch_path, self.absinfo_path, self.resolution_px, **kwargs)

    def stop(self) -> None:
        """Stop the bus process and remove the files (idempotent)."""
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(5.0)
            self._ticker = None
        bus, self.bus = self.bus, None
        if bus is not None:
            with self._lock:
                bus.stop()
        if self._files is not None:
            self._files.remove()
            self._files = None

    def __enter__(self) -> TwinServer:
        return self.start()

    def __exit__(self, *exc) -> bool:
        self.stop()
        return False


def serve_twin(
    profile=None,
    seed: int | None = None,
    protocol: float | None = None,
    workdir=None,
    announce: Callable[[str], None] = print,
    stop_event=None,
    time_mode: str = "wall",
    *,
    time_scale: float = 1.0,
    dt_per_packet: float | None = 0.005,
    q_start=None,
    robot=None,
) -> None:
    """Serve the twin in this process until Ctrl-C (or ``stop_event.is_set()``). ``announce``
    gets one line each: ``serial port: PATH``, ``touch events: PATH``, ``touch axes: PATH``,
    ``resolution: WxH px``, ``protocol: P``, ``time: MODE`` (arguments as :class:`TwinServer`;
    the command's default clock is the wall clock; ``robot``: the arm of a profile given by its
    path or of the default one, whose protocol is the default)."""
    profile = _load_profile(profile, robot)
    protocol = float(profile.robot.protocol if protocol is None else protocol)
    scale, dt = _clock(time_mode, time_scale, dt_per_packet)
    resolution = tuple(int(v) for v in profile.get("screen", "resolution_px"))
    files = TouchFiles(workdir, resolution)
    bus = servos = ticker = None
    done = threading.Event()
    try:
        servos = _make_servos(profile, seed, protocol, q_start, files, time_mode, FifoTouchSink)
        bus = PtyBus(BusServer(servos, protocol, scale, dt))
        t = bus.server.table
        for name, value in _power_on_registers(protocol):
            reg = getattr(t, name)
            for dxl_id in servos.ids():
                bus.server.write(dxl_id, reg.address, bytes(to_bytes(value, reg.size)))
        for line in (
            f"serial port: {bus.path}",
            f"touch events: {files.touch_path}",
            f"touch axes: {files.absinfo_path}",
            f"resolution: {resolution[0]}x{resolution[1]} px",
            f"protocol: {float(protocol)}",
            f"time: {time_mode}" + _clock_note(time_mode, scale, dt),
        ):
            announce(line)
        sys.stdout.flush()
        conn = None
        if dt is None:  # wall clock: a ticker makes the bus advance also while nobody talks
            conn, theirs = Pipe()

            def tick():
                try:
                    while not done.wait(_TICK_S):
                        if stop_event is not None and stop_event.is_set():
                            break
                        theirs.send(("advance", (0.0,), {}))
                        theirs.recv()
                except (EOFError, OSError):
                    pass
                finally:
                    theirs.close()  # the bus loop sees the end and returns

            ticker = threading.Thread(target=tick, name="twin-clock", daemon=True)
            ticker.start()
        bus.serve_forever(conn, stop_event=stop_event)
    except KeyboardInterrupt:
        pass
    finally:
        done.set()
        if ticker is not None:
            ticker.join(5.0)
        if bus is not None:
            bus.close()
        if servos is not None:
            servos.close()
        files.remove()

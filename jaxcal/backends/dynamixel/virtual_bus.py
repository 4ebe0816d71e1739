"""A virtual Dynamixel bus on a pseudo-terminal, for the real ``dynamixel_sdk`` to talk to.

A process owns a pty (slave in raw mode), reads instruction packets from the master and answers
like NICO's servos (see ``bus_server``); the servos behind it are a pluggable
:class:`~jaxcal.backends.dynamixel.servos.ServoModel`. ``VirtualBus`` runs it in its own process
(the SDK busy-waits for replies, so a bus in the same process would starve): a fresh interpreter
that gets the pickled servo model (so its class must be importable, not defined in ``__main__``)
over a socket pair, which then carries the control commands: instruction log, fault injection,
registers, calls into the model.

Usage::

    with VirtualBus(KinematicServos.from_config(cfg), protocol=1.0, time_scale=20) as bus:
        arm = DynamixelArm(bus.port, cfg)

``serve()`` runs a bus in the calling process until interrupted and prints the device path (the
entry point of a ``jaxcal twin serve`` command). While nobody holds the slave open, reading the
master raises EIO: the loop then polls every 2 ms instead of spinning.
"""

from __future__ import annotations

import errno
import os
import select
import subprocess
import time
import tty
from collections.abc import Callable, Iterable
from multiprocessing.connection import Connection

from jaxcal.backends.dynamixel import control_table as ct
from jaxcal.backends.dynamixel.bus_server import BusServer, Instruction
from jaxcal.backends.dynamixel.child import start_child
from jaxcal.backends.dynamixel.mounting import mounted
from jaxcal.backends.dynamixel.servos import KinematicServos, ServoModel
from jaxcal.errors import HardwareError
from jaxcal.robot.servo_table import MotorConfig

_HUP_POLL_S = 0.002  # while no one holds the slave
_STALE_S = 0.05  # an incomplete packet older than this is dropped


class PtyBus:
    """A :class:`BusServer` behind a pty: the loop and the control commands (``rpc_*``)."""

    def __init__(self, server: BusServer):
        self.server = server
        self.master, slave = os.openpty()
        tty.setraw(slave)  # a cooked pty mangles binary data
        self.path = os.ttyname(slave)
        os.close(slave)  # the master reads EIO until a client opens the slave
        os.set_blocking(self.master, False)
        self.held = False
        self._last_rx = time.perf_counter()

    def close(self) -> None:
        if self.master is not None:
            os.close(self.master)
            self.master = None

    def _pump(self) -> None:
        """Read what is there, answer complete packets."""
        try:
            data = os.read(self.master, 65536)
            self.held = True
        except BlockingIOError:
            self.held = True
            data = b""
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self.held = False
            data = b""
        now = time.perf_counter()
        if data:
            self._last_rx = now
            out = b"".join(self.server.handle(f) for f in self.server.parser.feed(data))
            if out:
                self._send(out)
        elif self.server.parser.pending() and now - self._last_rx > _STALE_S:
            self.server.parser.discard()

    def _send(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                view = view[os.write(self.master, view) :]
            except BlockingIOError:
                select.select([], [self.master], [], 0.01)
            except OSError:  # the client went away mid-reply
                return

    def serve_forever(self, conn=None, stop_event=None) -> None:
        """Answer packets (and control commands from ``conn``) until told to stop (a "stop"
        command, ``conn`` closing, or ``stop_event.is_set()``)."""
        while stop_event is None or not stop_event.is_set():
            fds = [conn] if conn is not None else []
            if self.held:
                fds.append(self.master)
            ready, _, _ = select.select(fds, [], [], 0.05 if self.held else _HUP_POLL_S)
            if conn is not None and conn in ready and not self._rpc(conn):
                return
            self._pump()

    def _rpc(self, conn) -> bool:
        try:
            name, args, kwargs = conn.recv()
        except (EOFError, OSError):
            return False
        if name == "stop":
            conn.send(("ok", None))
            return False
        try:
            self.server.tick(packet=False)
            conn.send(("ok", getattr(self, "rpc_" + name)(*args, **kwargs)))
        except Exception as exc:  # reported to the caller
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return True

    # -- control commands -----------------------------------------------------------------------
    def rpc_reset(self, servos=None, protocol=None, time_scale=None, dt_per_packet=False):
        s = self.server
        s.reset(
            s.servos if servos is None else servos,
            s.protocol if protocol is None else protocol,
            s.time_scale if time_scale is None else time_scale,
            s.dt_per_packet if dt_per_packet is False else dt_per_packet,
        )

    def rpc_log(self, clear: bool = False) -> list[Instruction]:
        out = list(self.server.log)
        if clear:
            self.server.log.clear()
        return out

    def rpc_inject(self, corrupt: int = 0, drop: int = 0, reject: int = 0, ids=None) -> None:
        s = self.server
        s.corrupt, s.drop, s.reject = int(corrupt), int(drop), int(reject)
        s.fault_ids = None if ids is None else {int(i) for i in ids}

    def rpc_set_error_bits(self, dxl_id: int, bits: int) -> None:
        self.server.forced_bits[int(dxl_id)] = int(bits)

    def rpc_read_register(self, dxl_id: int, name: str, signed: bool = False) -> int:
        s = self.server
        s.refresh(dxl_id)
        return s.get(dxl_id, getattr(s.table, name), signed)

    def rpc_write_register(self, dxl_id: int, name: str, value: int) -> None:
        reg = getattr(self.server.table, name)
        self.server.write(dxl_id, reg.address, bytes(ct.to_bytes(value, reg.size)))

    def rpc_call_model(self, method: str, *args):
        return getattr(self.server.servos, method)(*args)

    def rpc_advance(self, dt_s: float) -> None:
        self.server.servos.advance(dt_s)

    def rpc_slave_held(self) -> bool:
        self._pump()
        return self.held


def _child_main(fd: int) -> None:
    """Entry point of the bus process: control connection on ``fd``, arguments come first."""
    conn, bus = Connection(fd), None
    try:
        servos, protocol, time_scale, dt_per_packet = conn.recv()
        bus = PtyBus(BusServer(servos, protocol, time_scale, dt_per_packet))
        conn.send(("ready", bus.path))
        bus.serve_forever(conn)
    except (EOFError, KeyboardInterrupt):
        pass
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        if bus is not None:
            bus.close()
            close = getattr(bus.server.servos, "close", None)
            if callable(close):  # e.g. a BackgroundServos ends its physics process
                close()
        conn.close()


class VirtualBus:
    """A virtual Dynamixel bus in its own process.

    Args:
        servos: the ServoModel (pickled into the bus process); default: KinematicServos for
            ``config`` (default NICO's right arm).
        protocol: 1.0 or 2.0.
        time_scale: simulated seconds per wall second (20: a 1 s move takes 50 ms).
        dt_per_packet: if set, a fixed simulated step [s] per instruction packet instead.
    """

    def __init__(
        self,
        servos: ServoModel | None = None,
        protocol: float = 1.0,
        *,
        config: MotorConfig | None = None,
        time_scale: float = 1.0,
        dt_per_packet: float | None = None,
    ):
        ct.table_for(protocol)
        if servos is None:
            config = config or MotorConfig.default()
            servos = mounted(KinematicServos.from_config(config, protocol), config)
        self._args = (servos, float(protocol), float(time_scale), dt_per_packet)
        self._proc = self._conn = None
        self._port: str | None = None

    @property
    def port(self) -> str:
        """The serial device path (the pty slave)."""
        if self._port is None:
            raise HardwareError("VirtualBus is not started")
        return self._port

    def start(self, timeout_s: float = 60.0) -> str:
        """Start the bus process; return the serial device path."""
        if self._proc is not None:
            return self.port
        self._proc, self._conn = start_child(__name__, "_child_main")
        try:
            self._conn.send(self._args)
            ready = self._conn.poll(timeout_s)
            status, value = self._conn.recv() if ready else ("error", f"no answer in {timeout_s} s")
        except (EOFError, OSError) as exc:
            status, value = "error", f"the process ended ({exc!r})"
        if status != "ready":
            self.stop()
            raise HardwareError(f"virtual Dynamixel bus failed to start: {value}")
        self._port = value
        return value

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the bus process (idempotent)."""
        proc, conn = self._proc, self._conn
        self._proc = self._conn = self._port = None
        if conn is not None:
            try:
                conn.send(("stop", (), {}))
                conn.poll(timeout_s)
            except (OSError, EOFError):
                pass
            conn.close()
        if proc is not None:
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout_s)

    def __enter__(self) -> VirtualBus:
        self.start()
        return self

    def __exit__(self, *exc) -> bool:
        self.stop()
        return False

    def _call(self, name: str, *args, **kwargs):
        if self._conn is None:
            raise HardwareError("VirtualBus is not started")
        self._conn.send((name, args, kwargs))
        if not self._conn.poll(30.0):
            raise HardwareError(f"virtual bus did not answer {name!r}")
        status, value = self._conn.recv()
        if status != "ok":
            raise HardwareError(f"virtual bus {name!r} failed: {value}")
        return value

    # -- control --------------------------------------------------------------------------------
    def reset(
        self,
        servos: ServoModel | None = None,
        protocol: float | None = None,
        time_scale: float | None = None,
        dt_per_packet: float | None | bool = False,
    ) -> None:
        """Power-on state (torque off, goal = present, empty log, no faults); optionally with new
        servos / protocol / clock (``dt_per_packet=False`` keeps the current clock mode)."""
        self._call("reset", servos, protocol, time_scale, dt_per_packet)

    def log(self, clear: bool = False) -> list[Instruction]:
        """The instruction packets received since the last clear."""
        return self._call("log", clear)

    def clear_log(self) -> None:
        self._call("log", True)

    def inject(
        self, corrupt: int = 0, drop: int = 0, reject: int = 0, ids: Iterable[int] | None = None
    ) -> None:
        """Fault injection, counted per packet of servos ``ids`` (default every servo); replaces
        earlier injections. ``corrupt``: the next status replies get a wrong checksum / CRC;
        ``drop``: the next replies are not sent (the SDK times out); ``reject``: the next unicast
        instructions are treated as corrupted on arrival (the servo answers with the checksum
        error bit on P1.0, CRC error on P2.0)."""
        self._call("inject", corrupt, drop, reject, None if ids is None else list(ids))

    def set_error_bits(self, dxl_id: int, bits: int) -> None:
        """Force :class:`ServoFault` bits on servo ``dxl_id`` (0 clears), whatever the model
        says; overload / overheating also trip the alarm shutdown (torque off)."""
        self._call("set_error_bits", dxl_id, bits)

    def read_register(self, dxl_id: int, name: str, signed: bool = False) -> int:
        """Register ``name`` (a ``ControlTable`` field, e.g. "torque_enable") of servo
        ``dxl_id``, refreshed from the model."""
        return self._call("read_register", dxl_id, name, signed)

    def write_register(self, dxl_id: int, name: str, value: int) -> None:
        self._call("write_register", dxl_id, name, value)

    def call_model(self, method: str, *args):
        """Call ``method(*args)`` on the servo model in the bus process; returns its result."""
        return self._call("call_model", method, *args)

    def advance(self, dt_s: float) -> None:
        """Advance the model by ``dt_s`` simulated seconds (for ``time_scale=0``)."""
        self._call("advance", dt_s)

    def slave_held(self) -> bool:
        """Whether some process holds the serial device open (False once the driver closed)."""
        return self._call("slave_held")


def serve(
    servos: ServoModel | None = None,
    protocol: float = 1.0,
    *,
    config: MotorConfig | None = None,
    time_scale: float = 1.0,
    dt_per_packet: float | None = None,
    announce: Callable[[str], None] = print,
    stop_event=None,
) -> None:
    """Run a virtual bus in this process until Ctrl-C (or ``stop_event.is_set()``, e.g. a
    ``threading.Event``); ``announce`` gets the serial device path (printed by default)."""
    if servos is None:
        config = config or MotorConfig.default()
        servos = mounted(KinematicServos.from_config(config, protocol), config)
    bus = PtyBus(BusServer(servos, protocol, time_scale, dt_per_packet))
    try:
        announce(bus.path)
        bus.serve_forever(stop_event=stop_event)
    except KeyboardInterrupt:
        pass
    finally:
        bus.close()

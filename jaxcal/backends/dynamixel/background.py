""":class:`BackgroundServos`: a servo model whose physics runs in a process of its own, so that
the virtual bus answers every packet at once however long the physics takes.

A virtual bus calls its :class:`~jaxcal.backends.dynamixel.servos.ServoModel` while it handles a
packet. A model whose ``advance`` is slow (the twin's MuJoCo physics runs a whole 2-s move in one
call in its ``"move"`` clock) would hold the reply back past the driver's packet timeout (about
34 ms in ``dynamixel_sdk``), all the more on a busy machine. Wrapped in a ``BackgroundServos``,
the model lives in a physics process (a fresh interpreter started by the bus process; a thread
would share the interpreter lock with the bus), and:

- ``set_goal``, ``set_torque`` and ``advance`` are sent to it and return at once; it applies them
  in order, so the model sees exactly the calls it would see without the wrapper (same physics,
  whatever the machine's speed).
- ``present``, ``moving`` and ``error_bits`` answer from the latest snapshot of every servo that
  the physics process sends back once it has applied what it got. The bus begins each packet with
  ``advance`` (its clock step); the packet's reads wait, for at most :data:`REPLY_WAIT_S`, until
  the physics has applied every call sent before that step, then they are answered from the
  latest snapshot. On a machine that keeps up, a reply thus shows the state after every earlier
  packet (without the wrapper: after this packet's step too), and a packet never waits for its
  own step's physics. Every read of one packet answers from the same snapshot (the bus calls
  ``end_packet`` when the packet's replies are made), as servos that sample their encoders at
  one instant do: a shadow servo read with its primary in one sync read agrees with it.
- A servo whose goal write has not been applied yet answers ``moving`` (as a real servo does once
  it got a new goal): a driver that polls until the servos stop never mistakes the state before a
  move for its end.
- ``ids`` and ``model_number`` are asked of the wrapper's own copy of the model (they must not
  change). Any other method of the model (e.g. a test helper, through ``VirtualBus.call_model``)
  is called in the physics process after every call sent before it, and its result returned
  (its error raised as a HardwareError); the bus waits for it (and
  :meth:`~BackgroundServos.sync` waits for every call sent).
- An error in the physics (``set_goal``, ``set_torque``, ``advance``, the snapshots) ends the
  physics process and is raised by every later call from the bus; the physics process also ends
  when the bus closes the wrapper or goes away.

The physics process starts on first use (in the bus process: the wrapper pickles without it).
"""

from __future__ import annotations

import pickle
import subprocess
import time
from multiprocessing.connection import Connection

from jaxcal.backends.dynamixel.child import start_child
from jaxcal.backends.dynamixel.servos import ServoModel
from jaxcal.errors import HardwareError

#: Longest a packet waits for the physics of the calls sent before it [s] (well within the SDK's
#: packet timeout of about 34 ms at 1 Mbit/s).
REPLY_WAIT_S = 0.005
#: Longest the bus waits for the physics process to start, or for a method's result [s].
START_TIMEOUT_S = 60.0
CALL_TIMEOUT_S = 60.0
#: A physics process that falls behind the calls still sends a snapshot this often [s].
VIEW_INTERVAL_S = 0.02

View = dict[int, tuple[float, bool, int]]  # id -> (present [ticks], moving, error bits)


class BackgroundServos:
    """A :class:`~jaxcal.backends.dynamixel.servos.ServoModel` that runs ``model``'s physics in
    a process of its own (see the module docstring).

    Args:
        model: the servo model (picklable, as any model of a virtual bus).
        reply_wait_s: how long a packet may wait for the calls sent before it [s].
    """

    def __init__(self, model: ServoModel, reply_wait_s: float = REPLY_WAIT_S):
        if not isinstance(model, ServoModel):
            raise TypeError(f"BackgroundServos needs a ServoModel, got {type(model).__name__}")
        self.model = model
        self.reply_wait_s = float(reply_wait_s)
        self._reset_runtime()

    def _reset_runtime(self) -> None:
        self._proc: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._sent = self._applied = 0  # calls sent / applied by the physics process
        self._goal_sent: dict[int, int] = {}  # id -> number of the call of its last goal
        self._wait_for = 0  # reads wait until this many calls are applied ...
        self._deadline = 0.0  # ... until this perf_counter() at the most
        self._view: View | None = None
        self._packet_view: View | None = None  # the snapshot this packet's reads answer from
        self._results: dict[int, object] = {}
        self._error: str | None = None
        self._closed = False

    def __getstate__(self):
        return {"model": self.model, "reply_wait_s": self.reply_wait_s}

    def __setstate__(self, state) -> None:
        self.__dict__.update(state)
        self._reset_runtime()

    # -- ServoModel ------------------------------------------------------------------------------
    def ids(self):
        return self.model.ids()

    def model_number(self, dxl_id: int) -> int:
        return self.model.model_number(dxl_id)

    def set_torque(self, dxl_id: int, enabled: bool) -> None:
        self._send("apply", "set_torque", (dxl_id, enabled))

    def set_goal(self, dxl_id: int, goal_ticks: int, speed_ticks_s: float) -> None:
        number = self._send("apply", "set_goal", (dxl_id, goal_ticks, speed_ticks_s))
        self._goal_sent[dxl_id] = number

    def advance(self, dt_s: float) -> None:
        self._wait_for = self._sent  # a new packet: its reads wait for the earlier calls
        self._deadline = time.perf_counter() + self.reply_wait_s
        self._packet_view = None
        self._send("apply", "advance", (dt_s,))

    def end_packet(self) -> None:
        """The bus has made the packet's replies: the next read takes a new snapshot."""
        self._packet_view = None

    def present(self, dxl_id: int) -> float:
        return self._servo(dxl_id)[0]

    def moving(self, dxl_id: int) -> bool:
        return self._servo(dxl_id)[1]

    def error_bits(self, dxl_id: int) -> int:
        return self._servo(dxl_id)[2]

    # -- the model's other methods, and the end --------------------------------------------------
    def __getattr__(self, name: str):
        if name.startswith("_") or name in ("model", "reply_wait_s"):
            raise AttributeError(name)  # also while unpickling, before __setstate__
        if not callable(getattr(self.model, name)):
            raise AttributeError(f"{name!r}: BackgroundServos passes on method calls only")

        def call(*args, **kwargs):
            return self.call(name, *args, **kwargs)

        return call

    def call(self, method: str, *args, **kwargs):
        """``model.method(*args, **kwargs)`` in the physics process, after every call sent
        before; returns its result (raises HardwareError if it failed, or after
        CALL_TIMEOUT_S)."""
        number = self._send("ask", method, (args, kwargs))
        self._receive_until(lambda: number in self._results, CALL_TIMEOUT_S, f"answer {method!r}")
        ok, value = self._results.pop(number)
        if not ok:
            raise HardwareError(f"{method} failed in the servo model's physics process: {value}")
        return value

    def sync(self, timeout_s: float = CALL_TIMEOUT_S) -> None:
        """Wait until the physics process has applied every call sent so far and its snapshot of
        that state has come (raises HardwareError after ``timeout_s``)."""
        number = self._send("sync", None, None)
        self._receive_until(lambda: self._applied >= number, timeout_s, "catch up")

    def _receive_until(self, done, timeout_s: float, what: str) -> None:
        """Take in what the physics process sends until ``done()``; a HardwareError saying it
        did not ``what`` after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                raise HardwareError(
                    f"the servo model's physics did not {what} in {timeout_s} s "
                    f"({self._sent - self._applied} calls still to apply)"
                )
            self._receive(left)

    def close(self) -> None:
        """End the physics process (after the calls already sent; it closes the model)."""
        proc, conn = self._proc, self._conn
        self._reset_runtime()
        self._closed = True
        if conn is not None:
            try:
                conn.send(("close", None, None))
                while conn.poll(CALL_TIMEOUT_S):  # what it still sends, until it has ended
                    conn.recv()
            except (OSError, EOFError):
                pass
            conn.close()
        if proc is not None:
            try:
                proc.wait(CALL_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    # -- the bus side ----------------------------------------------------------------------------
    def _start(self) -> None:
        if self._error is not None:
            raise HardwareError(f"the servo model failed: {self._error}")
        if self._proc is not None:
            return
        if self._closed:
            raise HardwareError("BackgroundServos is closed")
        self._proc, self._conn = start_child(__name__, "_physics_main")
        self._conn.send_bytes(pickle.dumps(self.model))
        deadline = time.monotonic() + START_TIMEOUT_S
        while self._view is None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise HardwareError(
                    f"the servo model's physics did not start in {START_TIMEOUT_S} s"
                )
            self._receive(left)

    def _receive(self, timeout: float) -> bool:
        """Take in what the physics process sent, waiting up to ``timeout`` for the first
        message; return whether anything came."""
        got = False
        try:
            while self._error is None and self._conn.poll(0.0 if got else max(timeout, 0.0)):
                got = True
                kind, number, value = self._conn.recv()
                if kind == "view":
                    self._applied, self._view = number, value
                elif kind == "result":
                    self._results[number] = value
                else:
                    self._error = value
        except (EOFError, OSError):
            self._error = self._error or "the physics process ended"
        if self._error is not None:
            raise HardwareError(f"the servo model failed: {self._error}")
        return got

    def _send(self, kind: str, method: str, args: tuple) -> int:
        self._start()
        self._receive(0.0)  # keep the snapshots flowing
        try:
            self._conn.send((kind, method, args))
        except OSError as exc:
            raise HardwareError(f"the servo model's physics process is gone: {exc}") from exc
        self._sent += 1
        return self._sent

    def _servo(self, dxl_id: int) -> tuple[float, bool, int]:
        """(present, moving, error bits) of one servo from the latest snapshot, once the calls
        sent before the packet's clock step have been applied or ``reply_wait_s`` has passed.
        Every read of one packet (from its clock step to :meth:`end_packet`) answers from one
        snapshot, as servos sampled at one instant do (a sync read of a primary and its shadow
        sees one shaft, however long the replies take on a busy machine); a read outside a
        packet takes the latest."""
        self._start()
        if self._packet_view is None:
            self._receive(0.0)
            while self._applied < self._wait_for:
                left = self._deadline - time.perf_counter()
                if left <= 0 or not self._receive(left):
                    break
            self._packet_view = self._view
        present, moving, bits = self._packet_view[dxl_id]
        return present, moving or self._goal_sent.get(dxl_id, 0) > self._applied, bits


# -- the physics process --------------------------------------------------------------------------
def _snapshot(model) -> View:
    return {
        i: (float(model.present(i)), bool(model.moving(i)), int(model.error_bits(i)))
        for i in model.ids()
    }


def _physics_main(fd: int) -> None:
    """Entry point of the physics process: the pickled model, then calls, in order ("apply" a
    ServoModel call, "ask" for a method's result, "sync", "close"). Sends a snapshot whenever it
    has applied every call that has come (and every VIEW_INTERVAL_S while it is behind), then the
    result of an "ask"."""
    conn = Connection(fd)
    model, applied = None, 0
    try:
        model = pickle.loads(conn.recv_bytes())
        conn.send(("view", 0, _snapshot(model)))
        last_view = time.perf_counter()
        while True:
            kind, method, args = conn.recv()
            if kind == "close":
                break
            applied += 1
            result = None
            if kind == "ask":
                a, kw = args
                try:
                    result = True, getattr(model, method)(*a, **kw)
                except Exception as exc:  # the caller's error: the physics goes on
                    result = False, f"{type(exc).__name__}: {exc}"
            elif kind == "apply":
                getattr(model, method)(*args)
            if not conn.poll(0) or time.perf_counter() - last_view >= VIEW_INTERVAL_S:
                conn.send(("view", applied, _snapshot(model)))
                last_view = time.perf_counter()
            if kind == "ask":
                conn.send(("result", applied, result))
    except (EOFError, KeyboardInterrupt):
        pass  # the bus went away
    except Exception as exc:
        try:
            conn.send(("error", applied, f"{type(exc).__name__}: {exc}"))
        except OSError:
            pass
    finally:
        if model is not None and hasattr(model, "close"):
            model.close()
        conn.close()

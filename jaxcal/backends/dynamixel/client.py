"""A thin, checked layer over ``dynamixel_sdk``: retries, error bits decoded into exceptions that
name the servo, and the Protocol 1.0 bulk-read fix.

Retry policy: every call here is idempotent (reads, writes of a value, the goal sync write), so
missing replies (COMM_RX_TIMEOUT), corrupted replies (COMM_RX_CORRUPT), transmit failures and
status packets saying the *servo* received a corrupted instruction (P1.0 checksum bit, P2.0 CRC
error) are retried ``retries`` times after flushing the input; then :class:`CommError`. Any other
error bit in a status packet raises :class:`ServoError` at once.
"""

from __future__ import annotations

import fcntl
import logging
import os
import time
from collections.abc import Callable, Mapping, Sequence

import dynamixel_sdk as sdk
import serial

from jaxcal.backends.dynamixel import control_table as ct
from jaxcal.errors import HardwareError, InvalidValueError

log = logging.getLogger("jaxcal.backends.dynamixel")

RETRYABLE = {sdk.COMM_RX_TIMEOUT, sdk.COMM_RX_CORRUPT, sdk.COMM_TX_FAIL, sdk.COMM_RX_FAIL}


class CommError(HardwareError):
    """A servo did not answer, or its answers stayed corrupted, after the retries."""

    def __init__(self, message: str, dxl_id: int | None = None):
        super().__init__(message)
        self.dxl_id = dxl_id


class ServoError(HardwareError):
    """A servo reported error bits (overload, overheating, angle limit, input voltage, ...).

    Attributes:
        dxl_id: the servo.
        conditions: names of the errors it reported.
    """

    def __init__(self, message: str, dxl_id: int, conditions: Sequence[str]):
        super().__init__(message)
        self.dxl_id = dxl_id
        self.conditions = tuple(conditions)

    @property
    def shutdown(self) -> bool:
        """An overload or overheating: the conditions that make servos cut their torque."""
        return bool({"overload", "overheating"} & set(self.conditions))


class _Protocol1Handler(sdk.Protocol1PacketHandler):
    """dynamixel-sdk 4.x's GroupBulkRead calls ``bulkReadTx(port, param, length, fast_option)`` but
    the Protocol 1.0 handler takes no ``fast_option`` (TypeError). Accept and ignore it."""

    def bulkReadTx(self, port, param, param_length, fast_option=False):  # noqa: N802 (SDK name)
        if fast_option:
            return sdk.COMM_NOT_AVAILABLE
        return super().bulkReadTx(port, param, param_length)


def packet_handler(protocol: float):
    """The SDK packet handler of ``protocol``, with the P1.0 bulk-read fix."""
    ct.table_for(protocol)
    return _Protocol1Handler() if float(protocol) == 1.0 else sdk.Protocol2PacketHandler()


def _check_latency_timer(port_name: str) -> None:
    """USB-serial adapters (FTDI, as in NICO and the U2D2) buffer up to 16 ms per read unless
    their latency timer is 1 ms: warn with the fix."""
    name = os.path.basename(os.path.realpath(port_name))
    path = f"/sys/bus/usb-serial/devices/{name}/latency_timer"
    try:
        with open(path) as f:
            value = int(f.read().strip())
    except (OSError, ValueError):
        return
    if value > 1:
        log.warning(
            "%s: USB latency timer is %d ms; each read may take that long. Fix: "
            "echo 1 | sudo tee %s",
            port_name,
            value,
            path,
        )


class _Retry(Exception):
    def __init__(self, dxl_id: int | None, reason: str):
        super().__init__(reason)
        self.dxl_id, self.reason = dxl_id, reason


class DxlClient:
    """One serial port, one protocol.

    Args:
        port: serial device (``/dev/ttyUSB0``, a pty path, ...).
        protocol: 1.0 or 2.0.
        baudrate: [bit/s].
        retries: extra attempts for failed idempotent calls.
        names: id -> joint name, used in error messages.
    """

    def __init__(
        self,
        port: str,
        protocol: float,
        baudrate: int,
        retries: int = 3,
        names: Mapping[int, str] | None = None,
    ):
        self.port_name = str(port)
        self.table = ct.table_for(protocol)
        self.protocol = float(protocol)
        self.baudrate = int(baudrate)
        self.retries = int(retries)
        self.names = dict(names or {})
        self.port = sdk.PortHandler(self.port_name)
        self.ph = packet_handler(protocol)
        if self.port.getCFlagBaud(self.baudrate) <= 0:
            raise InvalidValueError(
                f"baud rate {baudrate} not supported by dynamixel_sdk; valid choices: "
                "[9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000, ...]"
            )

    # -- port -----------------------------------------------------------------------------------
    def open(self) -> None:
        try:
            ok = self.port.setBaudRate(self.baudrate)  # opens the port
        except (serial.SerialException, OSError) as exc:
            raise CommError(f"cannot open Dynamixel port {self.port_name}: {exc}") from exc
        if not ok:
            raise CommError(f"cannot open {self.port_name} at {self.baudrate} baud")
        try:  # one driver per bus: the lock pyserial's exclusive=True takes too
            fcntl.flock(self.port.ser.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            self.port.closePort()
            raise CommError(
                f"Dynamixel port {self.port_name} is busy: another program holds it "
                f"({exc.strerror}); close that program (another jaxcal run, a servo tool)"
            ) from None
        _check_latency_timer(self.port_name)

    def close(self) -> None:
        if self.port.is_open:
            self.port.closePort()

    @property
    def is_open(self) -> bool:
        return bool(self.port.is_open)

    # -- messages -------------------------------------------------------------------------------
    def who(self, dxl_id: int | None) -> str:
        if dxl_id is None:
            return f"{self.port_name}"
        joint = self.names.get(dxl_id)
        return f"servo id {dxl_id}" + (f" ({joint})" if joint else "") + f" on {self.port_name}"

    def _check(self, dxl_id: int, result: int, error: int, what: str) -> None:
        """Raise _Retry (retryable), CommError or ServoError for one reply."""
        if result != sdk.COMM_SUCCESS:
            reason = self.ph.getTxRxResult(result)
            if result in RETRYABLE:
                raise _Retry(dxl_id, reason)
            raise CommError(f"{self.who(dxl_id)}: {what} failed: {reason}", dxl_id)
        if not error:
            return
        if self.protocol == 1.0:
            if error == ct.P1_ERR_CHECKSUM:
                raise _Retry(dxl_id, "the servo received a corrupted instruction (checksum bit)")
            conditions = ct.describe_bits(error & ~ct.P1_ERR_CHECKSUM, ct.P1_ERROR_BITS)
        else:
            number = error & 0x7F
            if number == ct.P2_ERR_CRC and not error & ct.P2_ALERT:
                raise _Retry(dxl_id, "the servo received a corrupted instruction (CRC error)")
            conditions = [ct.P2_ERROR_NUMBERS.get(number, f"error {number}")] if number else []
            if error & ct.P2_ALERT:
                conditions += self._hardware_error(dxl_id)
        raise ServoError(
            f"{self.who(dxl_id)} reports {', '.join(conditions)} (during {what})",
            dxl_id,
            conditions,
        )

    def _hardware_error(self, dxl_id: int) -> list[str]:
        """P2.0: decode Hardware Error Status after an alert (best effort)."""
        reg = self.table.hardware_error
        for _ in range(self.retries + 1):
            value, result, _ = self.ph.read1ByteTxRx(self.port, dxl_id, reg.address)
            if result == sdk.COMM_SUCCESS:
                return ct.describe_bits(value, ct.P2_HW_ERROR_BITS) or ["hardware alert"]
            self._recover()
        return ["hardware alert (Hardware Error Status unreadable)"]

    def _recover(self, wait_s: float = 0.002) -> None:
        time.sleep(wait_s)  # let stray replies arrive, then drop them
        if self.port.is_open:
            self.port.clearPort()

    def _attempts(self, what: str, dxl_id: int | None, fn: Callable[[], object]):
        reason, failed = "", dxl_id
        for attempt in range(self.retries + 1):
            if attempt:
                log.debug("%s: retry %d of %s (%s)", self.who(failed), attempt, what, reason)
                self._recover()
            try:
                return fn()
            except _Retry as r:
                reason, failed = r.reason, r.dxl_id
        raise CommError(
            f"{self.who(failed)}: {what} failed after {self.retries + 1} attempts: {reason}",
            failed,
        )

    # -- calls ----------------------------------------------------------------------------------
    def ping(self, dxl_id: int) -> None:
        """A bare PING (answered at every status return level; the SDK's P1.0 ``ping`` also
        reads the model number, which a servo at level 0 does not answer)."""

        def once():
            if self.protocol == 1.0:
                packet = [0, 0, dxl_id, 2, sdk.INST_PING, 0]
                _, result, error = self.ph.txRxPacket(self.port, packet)
            else:
                _, result, error = self.ph.ping(self.port, dxl_id)
            self._check(dxl_id, result, error, "ping")

        self._attempts("ping", dxl_id, once)

    def read(self, dxl_id: int, reg: ct.Register, signed: bool = False) -> int:
        """Read one register."""

        def once():
            data, result, error = self.ph.readTxRx(self.port, dxl_id, reg.address, reg.size)
            self._check(dxl_id, result, error, f"read {reg.name}")
            if len(data) != reg.size:
                raise _Retry(dxl_id, f"short reply ({len(data)} of {reg.size} bytes)")
            return ct.from_bytes(data, signed)

        return self._attempts(f"read {reg.name}", dxl_id, once)

    def write(self, dxl_id: int, reg: ct.Register, value: int, reply: bool = True) -> None:
        """Write one register; ``reply=False`` sends it without waiting for a status packet (for
        servos whose status return level does not answer writes)."""
        data = ct.to_bytes(value, reg.size)
        what = f"write {reg.name}={value}"

        def once():
            if reply:
                result, error = self.ph.writeTxRx(self.port, dxl_id, reg.address, reg.size, data)
                self._check(dxl_id, result, error, what)
            else:
                result = self.ph.writeTxOnly(self.port, dxl_id, reg.address, reg.size, data)
                self._check(dxl_id, result, 0, what)
                self._recover(0.005)  # a status reply may still come: drop it, not the next read

        self._attempts(what, dxl_id, once)

    def sync_write(self, start: int, size: int, data: Mapping[int, Sequence[int]]) -> None:
        """One SYNC_WRITE packet carrying ``data[id]`` (``size`` bytes each) to ``start``."""
        group = sdk.GroupSyncWrite(self.port, self.ph, start, size)
        for dxl_id, payload in data.items():
            if len(payload) != size or not group.addParam(dxl_id, list(payload)):
                raise InvalidValueError(f"sync write to id {dxl_id}: need {size} bytes")

        def once():
            self._check(None, group.txPacket(), 0, f"sync write of {size} bytes at {start}")

        self._attempts(f"sync write at address {start}", None, once)

    def group_reader(self, ids: Sequence[int], start: int, size: int) -> GroupRead:
        return GroupRead(self, ids, start, size)


class GroupRead:
    """``size`` bytes from ``start`` of every servo in one round trip: GroupBulkRead on P1.0 (it has
    no sync read), GroupSyncRead on P2.0. Keeps each reply's error byte (the SDK drops it)."""

    def __init__(self, client: DxlClient, ids: Sequence[int], start: int, size: int):
        self.client, self.ids, self.start, self.size = client, tuple(ids), start, size
        c = client
        if c.protocol == 1.0:
            self.group = sdk.GroupBulkRead(c.port, c.ph)
            ok = all(self.group.addParam(i, start, size) for i in self.ids)
        else:
            self.group = sdk.GroupSyncRead(c.port, c.ph, start, size)
            ok = all(self.group.addParam(i) for i in self.ids)
        if not ok:
            raise InvalidValueError(f"duplicate ids in a group read: {self.ids}")

    def _once(self) -> dict[int, bytes]:
        c = self.client
        what = f"group read of {self.size} bytes at {self.start}"
        c._check(None, self.group.txPacket(), 0, what)
        replies = {}
        for dxl_id in self.ids:
            data, result, error = c.ph.readRx(c.port, dxl_id, self.size)
            if result != sdk.COMM_SUCCESS:
                c._check(dxl_id, result, 0, what)
            if len(data) != self.size:
                raise _Retry(dxl_id, f"short reply ({len(data)} of {self.size} bytes)")
            replies[dxl_id] = (bytes(data), error)
        for dxl_id, (_, error) in replies.items():  # all replies are in: now judge error bits
            c._check(dxl_id, sdk.COMM_SUCCESS, error, what)
        return {i: d for i, (d, _) in replies.items()}

    def read(self) -> dict[int, bytes]:
        """id -> bytes; raises CommError (after retries) or ServoError."""
        return self.client._attempts(f"group read at address {self.start}", None, self._once)

"""The virtual bus's servo side: control-table memory per servo, instruction handling, fault
injection. It runs in the bus process (``virtual_bus.py``); the physics lives in a ServoModel.

What it does like NICO's servos: answers PING, READ, WRITE, SYNC_WRITE and BULK_READ (P1.0) or
SYNC_READ / BULK_READ (P2.0) with correct checksums / CRCs and byte stuffing; honours the status
return level and the return delay (2 us per unit); unknown ids stay silent, and in a bulk / sync
read an absent servo silences the ones after it (each waits for the previous reply); a corrupted
instruction gets a checksum (P1.0) or CRC (P2.0) error status; goals outside the angle limits are
clamped (P1.0: angle-limit error bit); overload / overheating cut the torque (alarm shutdown);
on P2.0 the EEPROM (addresses < 64) refuses writes while torque is on, a servo whose Drive_Mode
bit 0 is set turns the other way (the model sees shaft ticks, turned about the centre), and a
servo whose Secondary_ID is another's executes that one's writes without answering (a WidowX's
shadow servos; see ``mounting``). A model's optional ``eeprom(id)`` gives the register values
(by name) a servo powers on with.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

from jaxcal.backends.dynamixel import control_table as ct
from jaxcal.backends.dynamixel import packets as pk
from jaxcal.backends.dynamixel.servos import ServoModel
from jaxcal.robot.motor import MAX_TICK, TICKS_PER_REV

#: Power-on values that are not zero, per protocol: (register or (address, size), value).
_P1_DEFAULTS = (
    (2, 1, 39),
    (4, 1, 1),
    (5, 1, 250),
    (8, 2, MAX_TICK),
    (11, 1, 80),
    (12, 1, 60),
    (13, 1, 160),
    (14, 2, 1023),
    (16, 1, 2),
    (17, 1, 36),
    (18, 1, 36),
    (34, 2, 1023),
    (42, 1, 120),
    (43, 1, 35),
)
_P2_DEFAULTS = (
    (6, 1, 45),
    (8, 1, 3),
    (9, 1, 250),
    (11, 1, 3),
    (12, 1, 255),
    (31, 1, 80),
    (32, 2, 160),
    (34, 2, 95),
    (44, 4, 1023),
    (48, 4, MAX_TICK),
    (63, 1, 52),
    (68, 1, 2),
    (144, 2, 120),
    (146, 1, 35),
)


class Instruction(NamedTuple):
    """One instruction packet the bus received.

    Attributes:
        protocol: 1.0 or 2.0. id: target (254 broadcast). instruction: code (see ``packets``).
        params: parameters (unstuffed). ok: checksum / CRC matched. t: bus clock [s].
    """

    protocol: float
    id: int
    instruction: int
    params: bytes
    ok: bool
    t: float

    @property
    def name(self) -> str:
        return pk.INSTRUCTION_NAMES.get(self.instruction, f"0x{self.instruction:02x}")

    def address(self) -> int:
        """Start address of a READ / WRITE / SYNC_* instruction."""
        return self.params[0] if self.protocol == 1.0 else self.params[0] | self.params[1] << 8

    def sync_write(self) -> tuple[int, int, dict[int, bytes]]:
        """(start address, bytes per servo, id -> data) of a SYNC_WRITE."""
        w = 1 if self.protocol == 1.0 else 2
        start, size = ct.from_bytes(self.params[:w]), ct.from_bytes(self.params[w : 2 * w])
        body = self.params[2 * w :]
        return (
            start,
            size,
            {body[i]: bytes(body[i + 1 : i + 1 + size]) for i in range(0, len(body), size + 1)},
        )


class BusServer:
    """Control tables + instruction handling for the servos of one :class:`ServoModel`."""

    def __init__(
        self,
        servos: ServoModel,
        protocol: float = 1.0,
        time_scale: float = 1.0,
        dt_per_packet: float | None = None,
    ):
        self.reset(servos, protocol, time_scale, dt_per_packet)

    def reset(
        self, servos: ServoModel, protocol: float, time_scale: float, dt_per_packet: float | None
    ) -> None:
        """Power-on state: fresh tables (torque off, goal = present), empty log, no faults."""
        self.servos, self.protocol = servos, float(protocol)
        self.table = ct.table_for(protocol)
        self.time_scale, self.dt_per_packet = float(time_scale), dt_per_packet
        self.parser = pk.FrameParser(protocol)
        self.log: list[Instruction] = []
        self.corrupt = self.drop = self.reject = 0
        self.fault_ids: set[int] | None = None
        self.forced_bits: dict[int, int] = {}
        self.angle_error: set[int] = set()
        self.mem: dict[int, bytearray] = {}
        eeprom = getattr(servos, "eeprom", None)
        for i in servos.ids():
            mem = bytearray(self.table.size)
            for addr, size, value in _P1_DEFAULTS if self.protocol == 1.0 else _P2_DEFAULTS:
                mem[addr : addr + size] = bytes(ct.to_bytes(value, size))
            self.mem[i] = mem
            self._set(i, self.table.model_number, servos.model_number(i))
            self._set(i, self.table.id, i)
            for name, value in (eeprom(i) if eeprom else {}).items():  # as the arm is mounted
                self._set(i, getattr(self.table, name), value)
            present = self._present(i)
            self._set(i, self.table.goal_position, present)
            servos.set_torque(i, False)
            servos.set_goal(i, self._physical(i, present), math.inf)
        self._last = time.perf_counter()

    # -- registers ------------------------------------------------------------------------------
    def _set(self, i: int, reg: ct.Register, value: int) -> None:
        self.mem[i][reg.address : reg.end] = bytes(ct.to_bytes(value, reg.size))

    def get(self, i: int, reg: ct.Register, signed: bool = False) -> int:
        return ct.from_bytes(self.mem[i][reg.address : reg.end], signed)

    def _physical(self, i: int, ticks: float) -> float:
        """Servo ``i``'s register ticks -> its shaft's (or back): turned about the centre where
        its Drive_Mode is reverse (P2.0)."""
        reg = self.table.drive_mode
        if reg is not None and self.get(i, reg) & 1:
            return TICKS_PER_REV - ticks
        return ticks

    def followers(self, i: int) -> list[int]:
        """The servos whose Secondary_ID is ``i`` (P2.0): they execute the writes to ``i``."""
        reg = self.table.secondary_id
        if reg is None:
            return []
        return [k for k in self.mem if k != i and self.get(k, reg) == i]

    def _present(self, i: int) -> int:
        return int(min(max(round(self._physical(i, self.servos.present(i))), 0), MAX_TICK))

    def faults(self, i: int) -> int:
        return int(self.servos.error_bits(i)) | self.forced_bits.get(i, 0)

    def refresh(self, i: int) -> None:
        """Bring the live registers up to date from the model (and apply alarm shutdown)."""
        t, faults = self.table, self.faults(i)
        if faults & self.get(i, t.shutdown) and self.get(i, t.torque_enable):
            self._set(i, t.torque_enable, 0)
            self.servos.set_torque(i, False)
        present, moving = self._present(i), bool(self.servos.moving(i))
        self._set(i, t.present_position, present)
        self._set(i, t.moving, int(moving))
        speed = self.get(i, t.goal_speed) or t.speed_max_units if moving else 0
        if self.protocol == 1.0:
            speed |= 1024 if moving and self.get(i, t.goal_position) < present else 0
        elif self.get(i, t.goal_position) < present:
            speed = -speed
        self._set(i, t.present_speed, speed)
        self._set(i, t.present_temperature, 80 if faults & 4 else 35)
        self._set(i, t.present_voltage, 60 if faults & 1 else 120)
        if t.hardware_error is not None:
            self._set(i, t.hardware_error, faults & 0x3F)

    def status_error(self, i: int) -> int:
        faults = self.faults(i)
        if self.protocol == 1.0:
            return (faults & 0x25) | (ct.P1_ERR_ANGLE if i in self.angle_error else 0)
        return ct.P2_ALERT if faults else 0

    def write(self, i: int, addr: int, data: bytes) -> int:
        """Write ``data`` at ``addr`` of servo ``i``; return a P2.0 error number (0 = done)."""
        t, mem = self.table, self.mem[i]
        end = addr + len(data)
        if end > len(mem):
            return 4  # data range
        if self.protocol == 2.0 and addr < ct.P2_EEPROM_END and self.get(i, t.torque_enable):
            return ct.P2_ERR_ACCESS
        mem[addr:end] = data

        def hit(reg):
            return addr < reg.end and reg.address < end

        if hit(t.torque_enable):
            self.servos.set_torque(i, bool(self.get(i, t.torque_enable)))
        if hit(t.goal_position) or hit(t.goal_speed):
            goal = self.get(i, t.goal_position, signed=True)
            lo, hi = self.get(i, t.min_position), self.get(i, t.max_position)
            clamped = goal if lo == hi == 0 else min(max(goal, lo), hi)  # 0, 0: wheel mode
            if self.protocol == 1.0:
                self.angle_error.discard(i)
                if clamped != goal:
                    self.angle_error.add(i)
            units = self.get(i, t.goal_speed)
            rpm = units * t.speed_rpm_per_unit
            speed = rpm / 60.0 * TICKS_PER_REV if units else math.inf
            self.servos.set_goal(i, self._physical(i, clamped), speed)
        return 0

    # -- packets --------------------------------------------------------------------------------
    def tick(self, packet: bool) -> None:
        """Advance the model: wall time x time scale, or ``dt_per_packet`` per packet."""
        now = time.perf_counter()
        if self.dt_per_packet is None:
            self.servos.advance((now - self._last) * self.time_scale)
        elif packet:
            self.servos.advance(self.dt_per_packet)
        self._last = now

    def _reply(
        self, i: int, data: bytes = b"", error: int | None = None, read=False, ping=False
    ) -> bytes:
        """A status packet from servo ``i``, subject to status return level (0: PING only, 1: PING
        and reads, 2: all), return delay and injected faults."""
        level = self.get(i, self.table.status_return_level)
        if not ping and (level == 0 or (level == 1 and not read)):
            return b""
        err = self.status_error(i) if error is None else error | self.status_error(i)
        if self.protocol == 1.0:
            pkt = pk.status_p1(i, err, data)
        else:
            pkt = pk.status_p2(i, err, data)
        if self.fault_ids is None or i in self.fault_ids:
            if self.drop > 0:
                self.drop -= 1
                return b""
            if self.corrupt > 0:
                self.corrupt -= 1
                pkt = pkt[:-1] + bytes([pkt[-1] ^ 0xFF])
        delay = self.get(i, self.table.return_delay) * 2e-6
        if delay:
            time.sleep(delay)
        return pkt

    def _read(self, i: int, addr: int, size: int) -> bytes:
        self.refresh(i)
        return bytes(self.mem[i][addr : addr + size]).ljust(size, b"\0")

    def handle(self, f: pk.Frame) -> bytes:
        """Answer one instruction packet: the bytes to send back (maybe none). The model's
        ``end_packet``, where it has one, hears when the packet's replies are made (a
        ``BackgroundServos`` answers a packet's reads from one instant)."""
        try:
            return self._handle(f)
        finally:
            end = getattr(self.servos, "end_packet", None)
            if end is not None:
                end()

    def _handle(self, f: pk.Frame) -> bytes:
        self.tick(packet=True)
        self.log.append(
            Instruction(self.protocol, f.id, f.instruction, f.params, f.ok, time.perf_counter())
        )
        mine = f.id in self.mem
        if mine and self.reject > 0 and (self.fault_ids is None or f.id in self.fault_ids):
            self.reject -= 1  # as if noise had hit the instruction on its way to the servo
            f = pk.Frame(f.id, f.instruction, f.params, False)
        if not f.ok:
            if not mine:
                return b""
            bad = ct.P1_ERR_CHECKSUM if self.protocol == 1.0 else ct.P2_ERR_CRC
            return self._reply(f.id, error=bad)
        if f.id == pk.BROADCAST_ID:
            return self._broadcast(f)
        if not mine:
            return b""
        return self._unicast(f)

    def _unicast(self, f: pk.Frame) -> bytes:
        i, p, p1 = f.id, f.params, self.protocol == 1.0
        if f.instruction == pk.PING:
            self.refresh(i)
            if p1:
                return self._reply(i, ping=True)
            number = self.get(i, self.table.model_number)
            return self._reply(i, bytes([number & 0xFF, number >> 8, 45]), ping=True)
        if f.instruction == pk.READ and len(p) == (2 if p1 else 4):
            addr, size = (p[0], p[1]) if p1 else (p[0] | p[1] << 8, p[2] | p[3] << 8)
            return self._reply(i, self._read(i, addr, size), read=True)
        if f.instruction == pk.WRITE and len(p) > (1 if p1 else 2):
            addr, data = (p[0], p[1:]) if p1 else (p[0] | p[1] << 8, p[2:])
            number = self.write(i, addr, data)
            for k in self.followers(i):  # they execute it and stay silent
                self.write(k, addr, data)
            self.refresh(i)
            if p1:
                return self._reply(i, error=ct.P1_ERR_RANGE if number else 0)
            return self._reply(i, error=number)
        return self._reply(i, error=ct.P1_ERR_INSTRUCTION if p1 else ct.P2_ERR_INSTRUCTION)

    def _broadcast(self, f: pk.Frame) -> bytes:
        p, p1 = f.params, self.protocol == 1.0
        w = 1 if p1 else 2
        if f.instruction == pk.SYNC_WRITE and len(p) >= 2 * w:
            start, size = ct.from_bytes(p[:w]), ct.from_bytes(p[w : 2 * w])
            body = p[2 * w :]
            for k in range(0, len(body) - size, size + 1):
                for i in [body[k], *self.followers(body[k])]:
                    if i in self.mem:
                        self.write(i, start, body[k + 1 : k + 1 + size])
            return b""
        if f.instruction == pk.WRITE and len(p) > w:
            for i in self.mem:
                self.write(i, ct.from_bytes(p[:w]), p[w:])
            return b""
        requests = []  # (id, address, size) of a chained read
        if f.instruction == pk.BULK_READ and p1 and p:
            requests = [(p[k + 1], p[k + 2], p[k]) for k in range(1, len(p) - 2, 3)]
        elif f.instruction == pk.BULK_READ and not p1:
            requests = [
                (p[k], p[k + 1] | p[k + 2] << 8, p[k + 3] | p[k + 4] << 8)
                for k in range(0, len(p) - 4, 5)
            ]
        elif f.instruction == pk.SYNC_READ and not p1 and len(p) >= 4:
            addr, size = p[0] | p[1] << 8, p[2] | p[3] << 8
            requests = [(i, addr, size) for i in p[4:]]
        elif f.instruction == pk.PING and not p1:
            return b"".join(
                self._unicast(pk.Frame(i, pk.PING, b"", True)) for i in sorted(self.mem)
            )
        out = []
        for i, addr, size in requests:
            if i not in self.mem:
                break  # the servos after an absent one wait for it forever
            out.append(self._reply(i, self._read(i, addr, size), read=True))
        return b"".join(out)

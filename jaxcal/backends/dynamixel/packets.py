"""Dynamixel packet framing, Protocol 1.0 and 2.0 (what the virtual bus parses and answers).

Protocol 1.0: ``FF FF id len inst|err params... chk`` with ``len = len(params) + 2`` and
``chk = ~(id + len + inst + sum(params)) & 0xFF``.

Protocol 2.0: ``FF FF FD 00 id lenL lenH inst [err] params... crcL crcH`` with
``len = len(inst..params after stuffing) + 2``; CRC-16 (polynomial 0x8005, initial value 0, not
reflected) over every byte before the CRC, after byte stuffing: inside inst..params, every
``FF FF FD`` is sent as ``FF FF FD FD``. Status packets have instruction 0x55 and an error byte.
"""

from __future__ import annotations

import dataclasses

P1_HEADER = b"\xff\xff"
P2_HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
P2_STATUS = 0x55

# instructions
PING, READ, WRITE, REG_WRITE, ACTION, FACTORY_RESET, REBOOT = 1, 2, 3, 4, 5, 6, 8
SYNC_READ, SYNC_WRITE, BULK_READ, BULK_WRITE = 0x82, 0x83, 0x92, 0x93
INSTRUCTION_NAMES = {
    PING: "PING",
    READ: "READ",
    WRITE: "WRITE",
    REG_WRITE: "REG_WRITE",
    ACTION: "ACTION",
    FACTORY_RESET: "FACTORY_RESET",
    REBOOT: "REBOOT",
    SYNC_READ: "SYNC_READ",
    SYNC_WRITE: "SYNC_WRITE",
    BULK_READ: "BULK_READ",
    BULK_WRITE: "BULK_WRITE",
}


def checksum_p1(body: bytes) -> int:
    """Protocol 1.0 checksum of ``id len inst params`` (everything between header and checksum)."""
    return ~sum(body) & 0xFF


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16 of Protocol 2.0 (poly 0x8005, init 0, MSB first)."""
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Byte stuffing of a Protocol 2.0 instruction..parameters field: ``FF FF FD`` -> ``FF FF FD
    FD``."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Inverse of :func:`stuff`."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            if i + 1 < len(body) and body[i + 1] == 0xFD:
                i += 1
        i += 1
    return bytes(out)


def frame_p1(dxl_id: int, inst_or_error: int, params: bytes = b"") -> bytes:
    """A Protocol 1.0 packet (instruction or status: the byte after the length)."""
    body = bytes([dxl_id, len(params) + 2, inst_or_error]) + bytes(params)
    return P1_HEADER + body + bytes([checksum_p1(body)])


def frame_p2(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A Protocol 2.0 packet; for a status packet pass ``instruction=0x55`` and the error byte as
    the first parameter."""
    payload = stuff(bytes([instruction]) + bytes(params))
    n = len(payload) + 2
    head = P2_HEADER + bytes([dxl_id, n & 0xFF, n >> 8])
    crc = crc16(head + payload)
    return head + payload + bytes([crc & 0xFF, crc >> 8])


def status_p1(dxl_id: int, error: int, data: bytes = b"") -> bytes:
    return frame_p1(dxl_id, error, data)


def status_p2(dxl_id: int, error: int, data: bytes = b"") -> bytes:
    return frame_p2(dxl_id, P2_STATUS, bytes([error]) + bytes(data))


@dataclasses.dataclass(frozen=True)
class Frame:
    """One packet off the wire.

    Attributes:
        id: servo id (0xFE broadcast).
        instruction: instruction code (or, for P1 status packets, the error byte).
        params: parameters (P2: unstuffed).
        ok: the checksum / CRC matched.
    """

    id: int
    instruction: int
    params: bytes
    ok: bool


class FrameParser:
    """Incremental parser of a byte stream into :class:`Frame`\\ s for one protocol.

    Bytes before a header are skipped; a header with an impossible length is skipped by one
    byte. ``max_len`` bounds the P2 length field."""

    def __init__(self, protocol: float, max_len: int = 1024):
        self.protocol = float(protocol)
        self.max_len = max_len
        self.buf = bytearray()

    def feed(self, data: bytes) -> list[Frame]:
        self.buf.extend(data)
        return self._frames_p1() if self.protocol == 1.0 else self._frames_p2()

    def pending(self) -> int:
        """Bytes of an incomplete packet waiting for the rest."""
        return len(self.buf)

    def discard(self) -> None:
        """Drop an incomplete packet (its rest never came)."""
        self.buf.clear()

    def _frames_p1(self) -> list[Frame]:
        out = []
        while True:
            i = self.buf.find(P1_HEADER)
            if i < 0:
                del self.buf[: max(len(self.buf) - 1, 0)]
                return out
            del self.buf[:i]
            if len(self.buf) < 4:
                return out
            dxl_id, n = self.buf[2], self.buf[3]
            if dxl_id == 0xFF or n < 2:
                del self.buf[:1]
                continue
            if len(self.buf) < 4 + n:
                return out
            body = bytes(self.buf[2 : 3 + n])
            ok = checksum_p1(body) == self.buf[3 + n]
            out.append(Frame(dxl_id, body[2], body[3:], ok))
            del self.buf[: 4 + n]

    def _frames_p2(self) -> list[Frame]:
        out = []
        while True:
            i = self.buf.find(P2_HEADER)
            if i < 0:
                del self.buf[: max(len(self.buf) - 3, 0)]
                return out
            del self.buf[:i]
            if len(self.buf) < 7:
                return out
            n = self.buf[5] | (self.buf[6] << 8)
            if n < 3 or n > self.max_len:
                del self.buf[:1]
                continue
            if len(self.buf) < 7 + n:
                return out
            raw = bytes(self.buf[: 7 + n])
            ok = crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8))
            payload = unstuff(raw[7:-2])
            out.append(Frame(raw[4], payload[0], payload[1:], ok))
            del self.buf[: 7 + n]

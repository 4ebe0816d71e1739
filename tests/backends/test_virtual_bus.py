"""The virtual Dynamixel bus: packet framing checked by hand and against the SDK, and the bus
answering the real ``dynamixel_sdk`` over a pty (no jaxcal driver involved)."""

import pickle
import random
import threading

import dynamixel_sdk as sdk
import pytest

from jaxcal.backends.dynamixel import (
    BackgroundServos,
    KinematicServos,
    ServoFault,
    ServoModel,
    VirtualBus,
    serve,
)
from jaxcal.backends.dynamixel import packets as pk
from jaxcal.backends.dynamixel.client import packet_handler
from jaxcal.errors import HardwareError

IDS = {1: 310, 3: 310, 5: 29}  # id -> model number (MX-64, MX-64, MX-28 on P1.0)


# -- framing, by hand -----------------------------------------------------------------------------
def test_p1_ping_example_from_the_manual():
    # FF FF id=1 len=2 inst=PING chk: ~(1 + 2 + 1) & 0xFF = ~4 = 0xFB
    assert pk.frame_p1(1, pk.PING) == bytes([0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB])


def test_p1_read_checksum_by_hand():
    # READ present position (36 = 0x24), 2 bytes, id 1: ~(1 + 4 + 2 + 0x24 + 2) = ~0x2D = 0xD2
    assert pk.frame_p1(1, pk.READ, bytes([0x24, 2])) == bytes.fromhex("ffff0104022402d2")


def _crc_bitwise(data: bytes) -> int:
    """CRC-16 straight from the definition: poly x^16 + x^15 + x^2 + 1 (0x8005), init 0, MSB
    first, no reflection, no final xor."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


@pytest.mark.parametrize(
    "packet",
    [
        "fffffd0001030001194e",  # e-manual: PING id 1
        "fffffd000107000284000400 1d15",  # e-manual: READ present position (132), 4 bytes, id 1
    ],
    ids=["ping", "read"],
)
def test_p2_crc_of_manual_examples(packet):
    raw = bytes.fromhex(packet.replace(" ", ""))
    crc = raw[-2] | raw[-1] << 8
    assert _crc_bitwise(raw[:-2]) == crc
    assert pk.crc16(raw[:-2]) == crc
    assert pk.frame_p2(raw[4], raw[7], raw[8:-2]) == raw


def test_crc_matches_the_sdk_on_random_data():
    rng = random.Random(0)
    handler = sdk.Protocol2PacketHandler()
    for n in (1, 7, 64, 300):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert pk.crc16(data) == _crc_bitwise(data) == handler.updateCRC(0, list(data), n)


def test_byte_stuffing_by_hand_and_round_trip():
    assert pk.stuff(bytes.fromhex("03fffffd01")) == bytes.fromhex("03fffffdfd01")
    assert pk.unstuff(bytes.fromhex("03fffffdfd01")) == bytes.fromhex("03fffffd01")
    assert pk.stuff(bytes.fromhex("fffffdfd")) == bytes.fromhex("fffffdfdfd")
    rng = random.Random(1)
    for _ in range(300):
        body = bytes(rng.choice((0xFF, 0xFD, 0x00, 0x55)) for _ in range(rng.randrange(1, 30)))
        assert pk.unstuff(pk.stuff(body)) == body


class _CapturePort:
    """Just enough of a PortHandler for the SDK to write a packet into."""

    is_using = False

    def clearPort(self):  # noqa: N802 (SDK name)
        pass

    def writePort(self, packet):  # noqa: N802
        self.sent = bytes(packet)
        return len(packet)


def test_p2_stuffing_by_hand_and_the_sdks_unstuffed_instructions():
    params = bytes([0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00])  # WRITE 116: bytes that look like a header
    ours = pk.frame_p2(7, pk.WRITE, params)
    # length = inst 1 + params 6 + one stuffed 0xFD + CRC 2 = 10
    assert ours[:7] == bytes.fromhex("fffffd00070a00")
    assert ours[7:-2] == bytes.fromhex("037400fffffdfd00")
    # dynamixel-sdk 4.1.0 drops addStuffing's result (txPacket ignores the returned list), so it
    # sends such packets unstuffed. jaxcal's P2.0 goal/speed bytes never contain FF FF FD (goals
    # <= 4095, speeds <= 1023); the bus parses both forms.
    port = _CapturePort()
    sdk.Protocol2PacketHandler().writeTxOnly(port, 7, 0x74, 4, list(params[2:]))
    assert port.sent[5] == 9 and b"\xff\xff\xfd\xfd" not in port.sent
    for raw in (ours, port.sent):
        (frame,) = pk.FrameParser(2.0).feed(raw)
        assert (frame.id, frame.instruction, frame.params, frame.ok) == (7, pk.WRITE, params, True)


def test_parser_handles_split_garbage_and_bad_checksums():
    for protocol, frame in ((1.0, pk.frame_p1), (2.0, pk.frame_p2)):
        good = frame(3, pk.READ, bytes([36, 2] if protocol == 1.0 else [132, 0, 4, 0]))
        bad = bytearray(good)
        bad[-1] ^= 0x5A
        stream = b"\x00\xff\x17" + good + bytes(bad) + good
        parser = pk.FrameParser(protocol)
        frames = [f for b in stream for f in parser.feed(bytes([b]))]  # byte by byte
        assert [(f.id, f.instruction, f.ok) for f in frames] == [(3, pk.READ, True)] + [
            (3, pk.READ, False),
            (3, pk.READ, True),
        ]
        assert parser.pending() == 0


# -- the bus against the real SDK -----------------------------------------------------------------
@pytest.fixture(scope="module")
def vbus():
    with VirtualBus(KinematicServos(IDS), protocol=1.0, time_scale=0.0) as bus:
        yield bus


def _sdk(bus, protocol):
    bus.reset(servos=KinematicServos(_numbers(protocol)), protocol=protocol, time_scale=0.0)
    port = sdk.PortHandler(bus.port)
    assert port.openPort()
    return port, packet_handler(protocol)


def _numbers(protocol):
    return IDS if protocol == 1.0 else {i: n + 1 for i, n in IDS.items()}  # MX(2.0) = P1 + 1


@pytest.fixture(params=[1.0, 2.0], ids=["P1.0", "P2.0"])
def link(vbus, request):
    port, handler = _sdk(vbus, request.param)
    yield vbus, port, handler, request.param
    port.closePort()


def test_servo_model_protocol_is_satisfied():
    assert isinstance(KinematicServos(IDS), ServoModel)


def test_ping_known_and_unknown_ids(link):
    bus, port, ph, protocol = link
    for dxl_id, number in _numbers(protocol).items():
        assert ph.ping(port, dxl_id) == (number, sdk.COMM_SUCCESS, 0)
    _, result, _ = ph.ping(port, 99)
    assert result == sdk.COMM_RX_TIMEOUT  # an absent servo is silent, like on a real bus
    names = [i.name for i in bus.log()]
    # Protocol 1.0 pings are followed by a READ of the model number (address 0, 2 bytes)
    assert names[:2] == (["PING", "READ"] if protocol == 1.0 else ["PING", "PING"])


def test_broadcast_ping_p2(vbus):
    port, ph = _sdk(vbus, 2.0)
    try:
        found, result = ph.broadcastPing(port)
        assert result == sdk.COMM_SUCCESS
        assert {i: v[0] for i, v in found.items()} == _numbers(2.0)
    finally:
        port.closePort()


def test_write_then_read_and_kinematic_motion(link):
    bus, port, ph, protocol = link
    goal_addr, speed_addr, pos_addr, size = (
        (30, 32, 36, 2) if protocol == 1.0 else (116, 112, 132, 4)
    )
    write = ph.write2ByteTxRx if size == 2 else ph.write4ByteTxRx
    read = ph.read2ByteTxRx if size == 2 else ph.read4ByteTxRx
    assert ph.write1ByteTxRx(port, 3, 24 if protocol == 1.0 else 64, 1) == (sdk.COMM_SUCCESS, 0)
    assert write(port, 3, speed_addr, 100) == (sdk.COMM_SUCCESS, 0)
    assert write(port, 3, goal_addr, 3000) == (sdk.COMM_SUCCESS, 0)
    assert read(port, 3, goal_addr) == (3000, sdk.COMM_SUCCESS, 0)
    bus.advance(0.5)  # the clock is frozen (time_scale 0): step it
    rpm = 100 * (0.114 if protocol == 1.0 else 0.229)
    expected = 2048 + round(rpm / 60 * 4096 * 0.5)
    pos, result, _ = read(port, 3, pos_addr)
    assert result == sdk.COMM_SUCCESS and abs(pos - expected) <= 1
    bus.advance(10.0)
    assert read(port, 3, pos_addr)[0] == 3000


def test_stock_group_bulk_read_p1_bug_and_the_fix(vbus):
    port, fixed = _sdk(vbus, 1.0)
    try:
        stock = sdk.GroupBulkRead(port, sdk.PacketHandler(1.0))
        stock.addParam(1, 36, 2)
        with pytest.raises(TypeError, match="positional arguments"):
            stock.txRxPacket()  # if this stops raising, dynamixel-sdk fixed its bug
        group = sdk.GroupBulkRead(port, fixed)
        for dxl_id in IDS:
            group.addParam(dxl_id, 36, 2)
        assert group.txRxPacket() == sdk.COMM_SUCCESS
        assert [group.getData(i, 36, 2) for i in IDS] == [2048] * len(IDS)
    finally:
        port.closePort()


def test_sync_read_p2(vbus):
    port, ph = _sdk(vbus, 2.0)
    try:
        group = sdk.GroupSyncRead(port, ph, 132, 4)
        for dxl_id in IDS:
            group.addParam(dxl_id)
        assert group.txRxPacket() == sdk.COMM_SUCCESS
        assert [group.getData(i, 132, 4) for i in IDS] == [2048] * len(IDS)
    finally:
        port.closePort()


def test_p2_stuffed_replies_are_unstuffed_by_the_sdk(vbus):
    port, ph = _sdk(vbus, 2.0)
    try:
        vbus.write_register(3, "goal_position", 0x00FDFFFF)  # raw memory: FF FF FD 00
        assert ph.read4ByteTxRx(port, 3, 116) == (0x00FDFFFF, sdk.COMM_SUCCESS, 0)
    finally:
        port.closePort()


def test_injected_corruption_and_drops(link):
    bus, port, ph, _ = link
    bus.inject(corrupt=1, ids=[1])
    assert ph.ping(port, 1)[1] == sdk.COMM_RX_CORRUPT
    bus.inject(drop=1)
    assert ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT
    assert ph.ping(port, 3)[1] == sdk.COMM_SUCCESS  # back to normal


def test_corrupted_instruction_gets_a_checksum_error_status(link):
    bus, port, ph, protocol = link
    frame = bytearray(pk.frame_p1(5, pk.PING) if protocol == 1.0 else pk.frame_p2(5, pk.PING))
    frame[-1] ^= 0x01
    port.clearPort()
    port.writePort(frame)
    port.setPacketTimeout(20)
    rx, result = ph.rxPacket(port) if protocol == 1.0 else ph.rxPacket(port, False)
    assert result == sdk.COMM_SUCCESS
    assert rx[4 if protocol == 1.0 else 8] == (16 if protocol == 1.0 else 3)
    assert bus.log()[-1].ok is False


def test_status_return_level(vbus):
    port, ph = _sdk(vbus, 1.0)
    try:
        ph.write1ByteTxOnly(port, 1, 16, 1)  # answers reads only (the reply follows the new level)
        result, _ = ph.write1ByteTxRx(port, 1, 25, 1)  # level 1: writes get no reply...
        assert result == sdk.COMM_RX_TIMEOUT
        assert ph.read1ByteTxRx(port, 1, 25) == (1, sdk.COMM_SUCCESS, 0)  # ...but are done
        ph.write1ByteTxOnly(port, 1, 16, 0)
        assert ph.read1ByteTxRx(port, 1, 25)[1] == sdk.COMM_RX_TIMEOUT  # level 0: ping only
        _, result, _ = ph.txRxPacket(port, [0, 0, 1, 2, pk.PING, 0])  # a bare PING is answered
        assert result == sdk.COMM_SUCCESS
        assert vbus.read_register(1, "status_return_level") == 0
    finally:
        port.closePort()


def test_alarm_shutdown_and_eeprom_lock(link):
    bus, port, ph, protocol = link
    torque = 24 if protocol == 1.0 else 64
    assert ph.write1ByteTxRx(port, 1, torque, 1) == (sdk.COMM_SUCCESS, 0)
    if protocol == 2.0:  # EEPROM (return delay, address 9) is locked while torque is on
        assert ph.write1ByteTxRx(port, 1, 9, 0) == (sdk.COMM_SUCCESS, 7)
    bus.set_error_bits(1, ServoFault.OVERLOAD)
    value, result, error = ph.read1ByteTxRx(port, 1, torque)
    assert (value, result) == (0, sdk.COMM_SUCCESS)  # overload cut the torque
    assert error == (32 if protocol == 1.0 else 0x80)
    if protocol == 2.0:
        assert ph.read1ByteTxRx(port, 1, 70)[0] == 32  # hardware error status: overload


def test_slave_released_when_the_client_closes(vbus):
    port, ph = _sdk(vbus, 1.0)
    assert vbus.slave_held()
    port.closePort()
    assert not vbus.slave_held()


def test_serve_in_process_announces_a_working_port():
    paths, stop = [], threading.Event()
    thread = threading.Thread(
        target=serve,
        kwargs=dict(servos=KinematicServos(IDS), announce=paths.append, stop_event=stop),
    )
    thread.start()
    try:
        for _ in range(500):
            if paths:
                break
            stop.wait(0.01)
        port = sdk.PortHandler(paths[0])
        assert port.openPort()
        try:
            # a working port, not its latency: on a busy machine one reply can miss the SDK's
            # fixed timeout (the serving thread shares this process's interpreter)
            answers = [packet_handler(1.0).ping(port, 5)[:2] for _ in range(5)]
            assert (29, sdk.COMM_SUCCESS) in answers, answers
        finally:
            port.closePort()
    finally:
        stop.set()
        thread.join(5)
    assert not thread.is_alive()


# -- a servo model's physics in a process of its own ----------------------------------------------
def test_background_servos_apply_the_calls_in_order_in_their_own_process():
    servos = BackgroundServos(KinematicServos(IDS))
    copy = pickle.loads(pickle.dumps(servos))  # pickles without its process (none started yet)
    assert isinstance(copy, ServoModel) and copy.ids() == (1, 3, 5)
    try:
        assert servos.present(3) == 2048 and not servos.moving(3)
        servos.set_torque(3, True)
        servos.set_goal(3, 3000, 1000.0)
        assert servos.moving(3)  # at once: a goal the physics has not applied yet is a move
        servos.advance(0.5)
        servos.sync()
        assert servos.present(3) == 2548 and servos.moving(3)
        assert servos.state(3)["goal"] == 3000  # the model's own methods run in its process
        servos.advance(10.0)
        servos.sync()
        assert servos.present(3) == 3000 and not servos.moving(3)
    finally:
        servos.close()
    with pytest.raises(HardwareError, match="closed"):
        servos.present(3)


def test_background_servos_raise_the_models_errors():
    servos = BackgroundServos(KinematicServos(IDS))
    try:
        with pytest.raises(HardwareError, match="state failed .*KeyError"):
            servos.state(99)  # a helper's error is the caller's: the physics goes on
        assert servos.present(1) == 2048
        servos.advance("soon")  # sent at once; the physics process fails on it and ends
        for _ in range(2):  # ... and every later call says so
            with pytest.raises(HardwareError, match="ValueError"):
                servos.sync()
    finally:
        servos.close()

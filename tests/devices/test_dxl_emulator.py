"""The Protocol 2.0 emulator: framing, CRC, stuffing known answers; the real SDK talks to it."""

from __future__ import annotations

import time

import dynamixel_sdk.port_handler as sdk_port
import pytest
from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

from lumenforce.devices.dxl_emulator import (
    DxlEmulator,
    build_packet,
    crc16,
    stuff,
    unstuff,
)


@pytest.fixture(autouse=True)
def _short_latency(monkeypatch: pytest.MonkeyPatch) -> None:
    # a reply may take ~100 ms: the emulator is a thread of this process on a loaded machine
    monkeypatch.setattr(sdk_port, "LATENCY_TIMER", 50)


def test_ping_known_answer() -> None:
    assert build_packet(1, 0x01).hex(" ") == "ff ff fd 00 01 03 00 01 19 4e"
    assert crc16(bytes.fromhex("ff ff fd 00 01 03 00 01")) == 0x4E19


def test_stuffing_both_ways_matches_the_sdk() -> None:
    payload = bytes([0x03, 0x68, 0x00, 0xFF, 0xFF, 0xFD, 0x01])
    assert stuff(payload) == bytes([0x03, 0x68, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x01])
    assert unstuff(stuff(payload)) == payload
    ph = PacketHandler(2.0)
    pkt = [0xFF, 0xFF, 0xFD, 0x00, 1, len(payload) + 2, 0] + list(payload) + [0, 0]
    sdk = ph.addStuffing(pkt)
    ours = build_packet(1, payload[0], payload[1:])
    assert bytes(sdk[:-2]) == ours[:-2]


@pytest.fixture()
def emu() -> DxlEmulator:
    e = DxlEmulator(((1, 1010), (2, 1000)))
    yield e
    e.close()


@pytest.fixture()
def port(emu: DxlEmulator) -> PortHandler:
    p = PortHandler(emu.port)
    assert p.openPort()
    yield p
    p.closePort()


def test_ping_read_write_through_the_sdk(emu: DxlEmulator, port: PortHandler) -> None:
    ph = PacketHandler(2.0)
    assert ph.ping(port, 1) == (1010, COMM_SUCCESS, 0)
    assert ph.ping(port, 2) == (1000, COMM_SUCCESS, 0)
    assert ph.ping(port, 7)[1] != COMM_SUCCESS
    assert ph.write1ByteTxRx(port, 1, 11, 1) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 11, 3) == (COMM_SUCCESS, 7)   # EEPROM locked: Access
    assert ph.write4ByteTxRx(port, 1, 104, 300) == (COMM_SUCCESS, 6)  # above limit 210
    assert ph.write4ByteTxRx(port, 1, 104, -100) == (COMM_SUCCESS, 0)
    vel, comm, _ = ph.read4ByteTxRx(port, 1, 128)
    assert comm == COMM_SUCCESS and vel == (-100) & 0xFFFFFFFF


def test_position_integrates_on_the_emulator_clock() -> None:
    now = [0.0]
    with DxlEmulator(((1, 1010),), clock=lambda: now[0]) as e:
        s = e.servos[1]
        s.table[11], s.table[64] = 1, 1
        s.write(104, (-100).to_bytes(4, "little", signed=True))
        now[0] = 2.0
        # -100 * 0.229 rpm = -0.38167 rev/s * 4096 = -1563.3 ticks/s -> -3126.6 ticks in 2 s
        assert e.servo(1).get(132, 4, signed=True) == -3127
        now[0] = 2.0 + 600.0 / 22.9   # 22.9 rpm: 10 more revolutions
        assert e.servo(1).get(132, 4, signed=True) == -3127 - 40960


def test_reboot_resets_position_into_one_turn(emu: DxlEmulator, port: PortHandler) -> None:
    emu.servos[1].position_ticks = 3 * 4096 + 123
    ph = PacketHandler(2.0)
    assert ph.reboot(port, 1) == (COMM_SUCCESS, 0)
    assert emu.servo(1).get(132, 4, signed=True) == 123


def test_watchdog_stops_the_servo(emu: DxlEmulator, port: PortHandler) -> None:
    ph = PacketHandler(2.0)
    s = emu.servos[1]
    s.table[11], s.table[98], s.table[64] = 1, 2, 1
    assert ph.write4ByteTxRx(port, 1, 104, 50) == (COMM_SUCCESS, 0)
    end = time.monotonic() + 1.0
    while emu.servo(1).watchdog != -1 and time.monotonic() < end:
        time.sleep(0.01)  # polling with a deadline
    s = emu.servo(1)
    assert s.goal_velocity_raw == 0 and s.watchdog == -1
    assert ph.write4ByteTxRx(port, 1, 104, 50) == (COMM_SUCCESS, 4)   # Data Range until 98 := 0


def test_faults_silence_crc_alert(emu: DxlEmulator, port: PortHandler) -> None:
    ph = PacketHandler(2.0)
    emu.silence([1])
    assert ph.ping(port, 1)[1] != COMM_SUCCESS
    emu.silence([1], on=False)
    emu.corrupt_crc([1])
    assert ph.ping(port, 1)[1] != COMM_SUCCESS
    emu.corrupt_crc([1], on=False)
    port.clearPort()
    emu.raise_alert(1, 0x20)
    _, comm, err = ph.ping(port, 1)
    assert comm == COMM_SUCCESS and err & 0x80
    assert ph.read1ByteTxRx(port, 1, 70)[0] == 0x20


def test_sync_write_and_sync_read(emu: DxlEmulator, port: PortHandler) -> None:
    from dynamixel_sdk import GroupSyncRead, GroupSyncWrite
    ph = PacketHandler(2.0)
    for i in (1, 2):
        ph.write1ByteTxRx(port, i, 11, 1)
        ph.write1ByteTxRx(port, i, 64, 1)
    sw = GroupSyncWrite(port, ph, 104, 4)
    sw.addParam(1, list((40).to_bytes(4, "little")))
    sw.addParam(2, list((-25 & 0xFFFFFFFF).to_bytes(4, "little")))
    assert sw.txPacket() == COMM_SUCCESS
    # a sync write has no status packet: wait (polling) until the emulator has taken it
    deadline = time.monotonic() + 10.0
    while (emu.servo(1).goal_velocity_raw, emu.servo(2).goal_velocity_raw) != (40, -25):
        assert time.monotonic() < deadline, "the sync write did not arrive"
        time.sleep(0.005)  # polling with a deadline
    sr = GroupSyncRead(port, ph, 128, 4)
    sr.addParam(1)
    sr.addParam(2)
    assert sr.txRxPacket() == COMM_SUCCESS
    assert sr.getData(1, 128, 4) == 40 and sr.getData(2, 128, 4) == (-25) & 0xFFFFFFFF


def test_disconnect_and_reconnect(emu: DxlEmulator) -> None:
    ph = PacketHandler(2.0)
    p = PortHandler(emu.port)
    assert p.openPort()
    emu.disconnect()
    with pytest.raises(Exception):  # noqa: B017 - EIO surfaces as SerialException/termios
        for _ in range(3):
            ph.ping(p, 1)
    p.is_using = False
    p.closePort()
    emu.reconnect()
    p = PortHandler(emu.port)
    assert p.openPort()
    assert ph.ping(p, 1)[1] == COMM_SUCCESS
    p.closePort()

"""A Dynamixel Protocol 2.0 XH430 servo bus emulator on a pseudo-terminal (tests, `doctor`).

`DxlEmulator` opens a pty, puts its slave end in raw mode (keeping a slave fd open so the SDK may
close and reopen it) and serves instruction packets on a thread: PING, READ, WRITE, SYNC_READ,
SYNC_WRITE, REBOOT, with CRC-16 (poly 0x8005), byte stuffing both ways and status packets with
an error byte. `port` is a symlink to the pty slave, so a disconnect removes the "device" and a
reconnect brings it back under the same name (like /dev/ttyUSB0).

Modelled control-table items: model number, firmware, operating mode, velocity limit, torque
enable, hardware error status, bus watchdog, goal velocity, present current/velocity/position.
Present position integrates the goal velocity on the emulator's clock (multi-turn; reset into
one turn on reboot). Injected faults: `silence`, `corrupt_crc`, `raise_alert`, `disconnect`.
"""

from __future__ import annotations

import os
import select
import tempfile
import threading
import time
import tty
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

HEADER = bytes((0xFF, 0xFF, 0xFD, 0x00))
BROADCAST_ID = 0xFE
INST_PING, INST_READ, INST_WRITE, INST_REBOOT = 0x01, 0x02, 0x03, 0x08
INST_STATUS, INST_SYNC_READ, INST_SYNC_WRITE = 0x55, 0x82, 0x83
ERR_RESULT_FAIL, ERR_INSTRUCTION, ERR_CRC, ERR_DATA_RANGE = 1, 2, 3, 4
ERR_DATA_LENGTH, ERR_DATA_LIMIT, ERR_ACCESS, ERRBIT_ALERT = 5, 6, 7, 0x80

ADDR_MODEL, ADDR_FIRMWARE, ADDR_ID, ADDR_OPERATING_MODE = 0, 6, 7, 11
ADDR_VELOCITY_LIMIT, ADDR_TORQUE_ENABLE, ADDR_HW_ERROR, ADDR_WATCHDOG = 44, 64, 70, 98
ADDR_GOAL_VELOCITY, ADDR_PRESENT_CURRENT = 104, 126
ADDR_PRESENT_VELOCITY, ADDR_PRESENT_POSITION = 128, 132
TABLE_SIZE = 147
EEPROM_END = 64
WRITABLE = {7, 8, 9, 10, 11, 24, 38, 44, 48, 52, 63, 64, 65, 68, 76, 78, 98, 102, 104, 108, 112,
            116}
TICKS_PER_REV = 4096
VELOCITY_UNIT_RPM = 0.229


def crc16(data: bytes | bytearray | Iterable[int]) -> int:
    """CRC-16 of Protocol 2.0 (polynomial 0x8005, init 0, no reflection)."""
    crc = 0
    for byte in data:
        crc ^= (byte & 0xFF) << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(payload: bytes) -> bytes:
    """Byte stuffing: an FF FF FD inside instruction+parameters gets an extra FD."""
    out = bytearray()
    for byte in payload:
        out.append(byte)
        if byte == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes) -> bytes:
    """Inverse of `stuff`: FF FF FD FD -> FF FF FD."""
    out = bytearray()
    i = 0
    while i < len(payload):
        out.append(payload[i])
        if payload[i] == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3 \
                and i + 1 < len(payload) and payload[i + 1] == 0xFD:
            i += 1
        i += 1
    return bytes(out)


def build_packet(dxl_id: int, instruction: int, params: bytes = b"", *,
                 bad_crc: bool = False) -> bytes:
    """A complete Protocol 2.0 packet: header, id, length, stuffed body, CRC (little-endian).

    Stuffing is applied to instruction+params only (the SDK does the same, header excluded)."""
    body = stuff(bytes((instruction,)) + bytes(params))
    length = len(body) + 2
    head = HEADER + bytes((dxl_id, length & 0xFF, length >> 8))
    crc = crc16(head + body) ^ (0x5A5A if bad_crc else 0)
    return head + body + bytes((crc & 0xFF, crc >> 8))


def status_packet(dxl_id: int, error: int, params: bytes = b"", *, bad_crc: bool = False) -> bytes:
    """A status packet (instruction 0x55) with the error byte and parameters."""
    return build_packet(dxl_id, INST_STATUS, bytes((error,)) + bytes(params), bad_crc=bad_crc)


@dataclass
class Servo:
    """One emulated XH430: its control table and velocity integration on `clock`."""

    dxl_id: int
    model: int = 1010
    firmware: int = 46
    velocity_limit: int = 210
    table: bytearray = field(default_factory=lambda: bytearray(TABLE_SIZE))
    position_ticks: float = 0.0
    last_instruction_s: float = 0.0
    last_update_s: float = 0.0
    reboots: int = 0

    def __post_init__(self) -> None:
        self._put(ADDR_MODEL, 2, self.model)
        self._put(ADDR_FIRMWARE, 1, self.firmware)
        self._put(ADDR_ID, 1, self.dxl_id)
        self._put(8, 1, 1)
        self._put(ADDR_OPERATING_MODE, 1, 3)
        self._put(ADDR_VELOCITY_LIMIT, 4, self.velocity_limit)
        self._put(68, 1, 2)

    def set_velocity_limit(self, raw: int) -> None:
        """Its Velocity Limit (EEPROM, raw units of 0.229 rpm), as a user's setup tool would."""
        self.velocity_limit = int(raw)
        self._put(ADDR_VELOCITY_LIMIT, 4, self.velocity_limit)

    def _put(self, addr: int, size: int, value: int) -> None:
        self.table[addr:addr + size] = (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")

    def get(self, addr: int, size: int, signed: bool = False) -> int:
        return int.from_bytes(self.table[addr:addr + size], "little", signed=signed)

    @property
    def torque_on(self) -> bool:
        return self.table[ADDR_TORQUE_ENABLE] == 1

    @property
    def goal_velocity_raw(self) -> int:
        return self.get(ADDR_GOAL_VELOCITY, 4, signed=True)

    @property
    def hardware_error(self) -> int:
        return self.table[ADDR_HW_ERROR]

    @property
    def watchdog(self) -> int:
        """Bus Watchdog (98) as signed: -1 after it fired."""
        return self.get(ADDR_WATCHDOG, 1, signed=True)

    def velocity_raw(self) -> int:
        """Present velocity: the goal velocity while torque is on and in velocity mode."""
        if self.torque_on and self.table[ADDR_OPERATING_MODE] == 1 and not self.hardware_error:
            return self.goal_velocity_raw
        return 0

    def advance(self, now_s: float) -> None:
        """Integrate position to now_s; fire the bus watchdog if instructions stopped."""
        dt = max(0.0, now_s - self.last_update_s)
        self.last_update_s = now_s
        self.position_ticks += self.velocity_raw() * VELOCITY_UNIT_RPM / 60.0 * TICKS_PER_REV * dt
        wd = self.watchdog
        if wd > 0 and self.torque_on and now_s - self.last_instruction_s > wd * 0.020:
            self._put(ADDR_GOAL_VELOCITY, 4, 0)
            self._put(ADDR_WATCHDOG, 1, -1)
        vel = self.velocity_raw()
        current = 0 if vel == 0 else (40 if vel > 0 else -40)
        self._put(ADDR_PRESENT_CURRENT, 2, current)
        self._put(ADDR_PRESENT_VELOCITY, 4, vel)
        self._put(ADDR_PRESENT_POSITION, 4, int(round(self.position_ticks)))

    def error_byte(self, code: int = 0) -> int:
        return code | (ERRBIT_ALERT if self.hardware_error else 0)

    def write(self, addr: int, data: bytes) -> int:
        """Write bytes at addr; returns the status error number (0 = ok)."""
        if addr + len(data) > TABLE_SIZE or not data:
            return ERR_DATA_LENGTH
        if addr not in WRITABLE:
            return ERR_ACCESS
        if addr < EEPROM_END and self.torque_on:
            return ERR_ACCESS
        value = int.from_bytes(data, "little", signed=True)
        if addr == ADDR_GOAL_VELOCITY:
            if len(data) != 4:
                return ERR_DATA_LENGTH
            if self.watchdog == -1:
                return ERR_DATA_RANGE
            if abs(value) > self.get(ADDR_VELOCITY_LIMIT, 4):
                return ERR_DATA_LIMIT
        if addr == ADDR_TORQUE_ENABLE and data[0] == 1 and self.hardware_error:
            return ERR_RESULT_FAIL
        if addr == ADDR_WATCHDOG and not 0 <= data[0] <= 127:
            return ERR_DATA_RANGE
        if addr == ADDR_VELOCITY_LIMIT and not 0 <= value <= 1023:
            return ERR_DATA_LIMIT
        self.table[addr:addr + len(data)] = data
        return 0

    def reboot(self, now_s: float) -> None:
        """RAM back to defaults, hardware error cleared, position into one turn."""
        self.advance(now_s)
        self.table[EEPROM_END:] = bytes(TABLE_SIZE - EEPROM_END)
        self.position_ticks = float(int(round(self.position_ticks)) % TICKS_PER_REV)
        self.reboots += 1
        self.advance(now_s)


class DxlEmulator:
    """A bus of emulated XH430 servos behind a pty; `port` is the path for PortHandler.

    servos: (id, model) pairs. clock: monotonic seconds used for integration and the watchdog.
    Use as a context manager or call `close()`.
    """

    def __init__(self, servos: Iterable[tuple[int, int]] = ((1, 1010), (2, 1010)), *,
                 firmware: int = 46, velocity_limit: int = 210,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        now = clock()
        self.servos: dict[int, Servo] = {}
        for dxl_id, model in servos:
            s = Servo(dxl_id, model, firmware, velocity_limit)
            s.last_instruction_s = s.last_update_s = now
            self.servos[dxl_id] = s
        self._dir = tempfile.mkdtemp(prefix="dxlemu-")
        self.port = os.path.join(self._dir, "ttyDXL")
        self._lock = threading.RLock()
        self._silent: set[int] = set()
        self._corrupt: set[int] = set()
        self.instructions: list[tuple[int, int]] = []   # (instruction, id) received
        self.goal_writes: list[tuple[int, int]] = []    # (id, raw goal velocity) accepted
        self.crc_errors = 0
        self._master = self._slave = -1
        self._stop = threading.Event()
        self._open_pty()
        self._thread = threading.Thread(target=self._serve, name="dxl-emulator", daemon=True)
        self._thread.start()

    # -- pty management -------------------------------------------------------------------
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        self._master, self._slave = master, slave
        tmp = self.port + ".new"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.port)
        self._buf = bytearray()

    def _close_pty(self) -> None:
        if os.path.lexists(self.port):
            os.unlink(self.port)
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = -1

    @property
    def connected(self) -> bool:
        return self._master >= 0

    def disconnect(self) -> None:
        """Unplug: close both pty ends and remove `port` (the SDK then sees EIO)."""
        with self._lock:
            self._close_pty()

    def reconnect(self) -> None:
        """Plug back in: a fresh pty under the same `port` path."""
        with self._lock:
            if not self.connected:
                self._open_pty()

    # -- fault injection -----------------------------------------------------------------------
    def silence(self, ids: Iterable[int] | None = None, on: bool = True) -> None:
        """Make servos (all if ids is None) stop answering (or answer again with on=False)."""
        chosen = set(self.servos if ids is None else ids)
        with self._lock:
            self._silent = (self._silent | chosen) if on else (self._silent - chosen)

    def corrupt_crc(self, ids: Iterable[int] | None = None, on: bool = True) -> None:
        """Make servos answer with a wrong CRC."""
        chosen = set(self.servos if ids is None else ids)
        with self._lock:
            self._corrupt = (self._corrupt | chosen) if on else (self._corrupt - chosen)

    def raise_alert(self, dxl_id: int, bits: int = 0x04) -> None:
        """Hardware error (default overheating, bit 2): torque off, alert bit in every status."""
        with self._lock:
            s = self.servos[dxl_id]
            s.advance(self._clock())
            s.table[ADDR_HW_ERROR] = bits & 0xFF
            s.table[ADDR_TORQUE_ENABLE] = 0
            s._put(ADDR_GOAL_VELOCITY, 4, 0)

    def servo(self, dxl_id: int) -> Servo:
        """The servo with this id, integrated up to now."""
        with self._lock:
            s = self.servos[dxl_id]
            s.advance(self._clock())
            return s

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        with self._lock:
            self._close_pty()
        try:
            os.rmdir(self._dir)
        except OSError:
            pass

    def __enter__(self) -> DxlEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- serving ------------------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                now = self._clock()
                for s in self.servos.values():
                    s.advance(now)
                master = self._master
            if master < 0:
                time.sleep(0.005)
                continue
            try:
                ready, _, _ = select.select([master], [], [], 0.005)
                if not ready:
                    continue
                chunk = os.read(master, 4096)
            except (OSError, ValueError):
                time.sleep(0.005)
                continue
            with self._lock:
                if master != self._master:
                    continue
                self._buf.extend(chunk)
                for packet in self._take_packets():
                    self._handle(packet)

    def _take_packets(self) -> list[bytes]:
        """Complete packets from the buffer (id, instruction, unstuffed params) framing."""
        packets: list[bytes] = []
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                del buf[:max(0, len(buf) - 3)]
                return packets
            del buf[:start]
            if len(buf) < 7:
                return packets
            length = buf[5] | (buf[6] << 8)
            if len(buf) < 7 + length:
                return packets
            raw = bytes(buf[:7 + length])
            del buf[:7 + length]
            crc = raw[-2] | (raw[-1] << 8)
            if crc16(raw[:-2]) != crc:
                self.crc_errors += 1
                dxl_id = raw[4]
                if dxl_id in self.servos:
                    self._reply(dxl_id, ERR_CRC)
                continue
            packets.append(bytes((raw[4],)) + unstuff(raw[7:-2]))

    def _reply(self, dxl_id: int, code: int, params: bytes = b"") -> None:
        if dxl_id in self._silent or self._master < 0:
            return
        s = self.servos[dxl_id]
        pkt = status_packet(dxl_id, s.error_byte(code), params,
                            bad_crc=dxl_id in self._corrupt)
        try:
            os.write(self._master, pkt)
        except OSError:
            pass

    def _handle(self, packet: bytes) -> None:
        dxl_id, inst, params = packet[0], packet[1], packet[2:]
        now = self._clock()
        self.instructions.append((inst, dxl_id))
        targets = list(self.servos) if dxl_id == BROADCAST_ID else (
            [dxl_id] if dxl_id in self.servos else [])
        if inst in (INST_SYNC_READ, INST_SYNC_WRITE):
            targets = list(self.servos)
        for t in targets:
            if t not in self._silent:
                self.servos[t].last_instruction_s = now
        if inst == INST_PING:
            for t in targets:
                s = self.servos[t]
                self._reply(t, 0, bytes(s.table[0:2]) + bytes((s.table[ADDR_FIRMWARE],)))
        elif inst == INST_READ and dxl_id in self.servos:
            if len(params) != 4:
                self._reply(dxl_id, ERR_DATA_LENGTH)
                return
            addr, n = params[0] | params[1] << 8, params[2] | params[3] << 8
            if addr + n > TABLE_SIZE:
                self._reply(dxl_id, ERR_DATA_LENGTH)
                return
            s = self.servos[dxl_id]
            s.advance(now)
            self._reply(dxl_id, 0, bytes(s.table[addr:addr + n]))
        elif inst == INST_WRITE and dxl_id in self.servos:
            if len(params) < 3:
                self._reply(dxl_id, ERR_DATA_LENGTH)
                return
            addr = params[0] | params[1] << 8
            s = self.servos[dxl_id]
            s.advance(now)
            code = s.write(addr, params[2:])
            if code == 0 and addr == ADDR_GOAL_VELOCITY:
                self.goal_writes.append((dxl_id, s.goal_velocity_raw))
            self._reply(dxl_id, code)
        elif inst == INST_REBOOT and dxl_id in self.servos:
            self._reply(dxl_id, 0)
            self.servos[dxl_id].reboot(now)
        elif inst == INST_SYNC_READ and len(params) >= 4:
            addr, n = params[0] | params[1] << 8, params[2] | params[3] << 8
            for t in params[4:]:
                if t in self.servos and addr + n <= TABLE_SIZE:
                    s = self.servos[t]
                    s.advance(now)
                    self._reply(t, 0, bytes(s.table[addr:addr + n]))
        elif inst == INST_SYNC_WRITE and len(params) >= 4:
            addr, n = params[0] | params[1] << 8, params[2] | params[3] << 8
            body = params[4:]
            for i in range(0, len(body) - n, n + 1):
                t = body[i]
                if t in self.servos and t not in self._silent:
                    s = self.servos[t]
                    s.advance(now)
                    if s.write(addr, body[i + 1:i + 1 + n]) == 0 and addr == ADDR_GOAL_VELOCITY:
                        self.goal_writes.append((t, s.goal_velocity_raw))
        elif dxl_id in self.servos:
            self._reply(dxl_id, ERR_INSTRUCTION)

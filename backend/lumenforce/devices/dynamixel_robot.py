"""The real 2-DOF robot: two XH430 servos (insertion wheel, rotation gantry) over dynamixel_sdk.

Protocol 2.0, velocity mode. A bus thread of its own owns the PortHandler (the SDK is not thread
safe and busy-waits): each cycle one GroupSyncWrite of both goal velocities (104) and one sync
read of present current+velocity+position (126..135). Limits are enforced before anything is
sent. Faults: the alert bit (hardware error) latches until `reboot()`; repeated comm failures
latch until `reset()`; an unplugged adapter is reopened automatically when it comes back.
"""

from __future__ import annotations

import math
import termios
import threading
import time
from dataclasses import dataclass, replace
from typing import Any

import serial
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

from lumenforce.devices import dxl_units as u
from lumenforce.devices.protocols import (
    DeviceError,
    DeviceStateError,
    DeviceStatus,
    DeviceValueError,
    RobotLimits,
    RobotState,
    RobotTelemetry,
    VelocityCommand,
    clamp_axis,
    require_finite,
)

MODELS = {1010: "XH430-W210", 1000: "XH430-W350"}
ADDR_FIRMWARE, ADDR_OPERATING_MODE, ADDR_VELOCITY_LIMIT = 6, 11, 44
ADDR_TORQUE_ENABLE, ADDR_HW_ERROR, ADDR_WATCHDOG, ADDR_GOAL_VELOCITY = 64, 70, 98, 104
ADDR_PRESENT_CURRENT, READ_LEN = 126, 10
ERRBIT_ALERT = 0x80
HW_ERROR_BITS = {0: "input voltage", 2: "overheating", 3: "motor encoder",
                 4: "electrical shock", 5: "overload"}
PORT_ERRORS = (serial.SerialException, OSError, termios.error)


def describe_hw_error(bits: int) -> str:
    names = [name for bit, name in HW_ERROR_BITS.items() if bits & (1 << bit)]
    return ", ".join(names) or f"0x{bits:02x}"


@dataclass(frozen=True)
class DynamixelSettings:
    """What the driver needs from [robot]: port, baud, ids, wheel diameter, gantry ratio."""

    port: str = "/dev/ttyUSB0"
    baudrate: int = 57600
    insertion_id: int = 1
    rotation_id: int = 2
    wheel_diameter_mm: float = 10.0
    gantry_ratio: float = 1.0
    watchdog_20ms: int = 5
    bus_hz: float = 60.0
    max_retries: int = 3

    @classmethod
    def from_section(cls, section: Any, **overrides: Any) -> DynamixelSettings:
        """From a RobotSection-like object (attributes of the same names)."""
        names = ("port", "baudrate", "insertion_id", "rotation_id", "wheel_diameter_mm",
                 "gantry_ratio")
        kwargs = {n: getattr(section, n) for n in names if hasattr(section, n)}
        kwargs.update(overrides)
        return cls(**kwargs)


class _Bus:
    """The PortHandler and PacketHandler; every call happens with the robot's bus lock held."""

    def __init__(self, settings: DynamixelSettings) -> None:
        self.s = settings
        self.ph = PacketHandler(2.0)
        self.port = PortHandler(settings.port)
        self.ids = (settings.insertion_id, settings.rotation_id)
        self.sync_write = GroupSyncWrite(self.port, self.ph, ADDR_GOAL_VELOCITY, 4)
        self.sync_read = GroupSyncRead(self.port, self.ph, ADDR_PRESENT_CURRENT, READ_LEN)
        for i in self.ids:
            self.sync_read.addParam(i)

    def open(self) -> None:
        try:
            ok = self.port.openPort() and self.port.setBaudRate(self.s.baudrate)
        except PORT_ERRORS as exc:
            raise DeviceError(f"cannot open Dynamixel port {self.s.port!r}: {exc}") from exc
        if not ok:
            self.close()
            raise DeviceError(f"cannot open Dynamixel port {self.s.port!r} at "
                              f"{self.s.baudrate} baud (not a supported baud rate?)")

    def close(self) -> None:
        try:
            self.port.closePort()
        except PORT_ERRORS:
            pass
        self.port.is_using = False

    def check(self, dxl_id: int, what: str, comm: int, err: int) -> None:
        if comm != COMM_SUCCESS:
            raise DeviceError(f"servo id {dxl_id} on {self.s.port}: {what} failed: "
                              f"{self.ph.getTxRxResult(comm)}")
        if err & 0x7F:
            raise DeviceError(f"servo id {dxl_id} on {self.s.port}: {what} refused: "
                              f"{self.ph.getRxPacketError(err)}")

    def write1(self, dxl_id: int, addr: int, value: int, what: str) -> None:
        for _ in range(3):   # a lost status packet is retried; a refusal is not
            comm, err = self.ph.write1ByteTxRx(self.port, dxl_id, addr, value)
            if comm == COMM_SUCCESS:
                break
        self.check(dxl_id, what, comm, err)

    def read(self, dxl_id: int, addr: int, size: int, what: str) -> tuple[int, int]:
        """(unsigned value, status error byte)."""
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx, 4: self.ph.read4ByteTxRx}[size]
        for _ in range(3):
            value, comm, err = fn(self.port, dxl_id, addr)
            if comm == COMM_SUCCESS:
                break
        self.check(dxl_id, what, comm, err)
        return value, err

    def identify(self, dxl_id: int, role: str) -> dict[str, Any]:
        """Ping and read model, firmware, hardware error status and velocity limit."""
        for _ in range(3):
            model, comm, err = self.ph.ping(self.port, dxl_id)
            if comm == COMM_SUCCESS:
                break
        if comm != COMM_SUCCESS:
            raise DeviceError(f"{role} servo id {dxl_id} does not answer on {self.s.port} at "
                              f"{self.s.baudrate} baud ({self.ph.getTxRxResult(comm)}); check "
                              "the id, the baud rate, power and cabling")
        fw, _ = self.read(dxl_id, ADDR_FIRMWARE, 1, "read firmware")
        hw, _ = self.read(dxl_id, ADDR_HW_ERROR, 1, "read hardware error status")
        vlim, _ = self.read(dxl_id, ADDR_VELOCITY_LIMIT, 4, "read velocity limit")
        return {"id": dxl_id, "model": model, "model_name": MODELS.get(model, "unknown"),
                "firmware": fw, "hardware_error_status": hw, "alert": bool(err & ERRBIT_ALERT),
                "velocity_limit_raw": vlim, "velocity_limit_rpm": u.raw_to_rpm(vlim)}


class DynamixelRobot:
    """Implements `Robot` on two XH430 servos; call `connect()` before use, `close()` after.

    settings: port, ids, mechanics. limits: speeds and travel (enforced before sending).
    clock: monotonic seconds for telemetry timestamps. derive_speeds: names of the speed
    limits that were not configured; at connect each is lowered to what its servo's Velocity
    Limit allows (a configured one above it is refused).
    """

    def __init__(self, settings: DynamixelSettings, limits: RobotLimits | None = None, *,
                 name: str = "robot", clock: Any = time.monotonic,
                 derive_speeds: frozenset[str] = frozenset()) -> None:
        self.settings = settings
        self._limits = limits if limits is not None else RobotLimits()
        self._derive_speeds = frozenset(derive_speeds)
        self.name = name
        self._clock = clock
        self._bus = _Bus(settings)
        self._lock = threading.RLock()      # owns the bus
        self._state_lock = threading.Lock()
        self._goal_raw = [0, 0]
        self._cmd = (0.0, 0.0)
        self._odo = [u.Odometer(), u.Odometer()]
        self._present_vel = [0, 0]
        self._present_current = [0, 0]
        self._t_s = clock()
        self._hw_fault: str | None = None
        self._comm_fault: str | None = None
        self._port_fault: str | None = None
        self._estop: str | None = None
        self._limit_msg = ""
        self._stopped = False
        self._failures = 0
        self._cycles = 0
        self._thread: threading.Thread | None = None
        self._run = threading.Event()
        self.info: dict[int, dict[str, Any]] = {}

    @classmethod
    def from_config(cls, section: Any, **overrides: Any) -> DynamixelRobot:
        """A connected robot from a [robot] section (RobotSection); raises DeviceError."""
        robot = cls(DynamixelSettings.from_section(section, **overrides), section.robot_limits(),
                    derive_speeds=section.unset_speeds())
        robot.connect()
        return robot

    # -- setup ---------------------------------------------------------------------------------
    @property
    def limits(self) -> RobotLimits:
        return self._limits

    @property
    def cycles(self) -> int:
        """Completed bus cycles (for tests and diagnostics)."""
        return self._cycles

    def _raw_limits(self) -> tuple[float, float]:
        s, lim = self.settings, self._limits
        return (u.insertion_mm_s_to_raw(lim.max_insertion_mm_s, s.wheel_diameter_mm),
                u.rotation_deg_s_to_raw(lim.max_rotation_deg_s, s.gantry_ratio))

    def _derive_speeds_from(self, infos: list[dict[str, Any]]) -> None:
        """Lower each speed limit left unset (derive_speeds) to what its servo's Velocity
        Limit allows: factory-default servos then work with the documented keys alone."""
        s, lim = self.settings, self._limits
        allowed = {"max_insertion_mm_s": u.raw_to_insertion_mm_s(infos[0]["velocity_limit_raw"],
                                                                 s.wheel_diameter_mm),
                   "max_rotation_deg_s": u.raw_to_rotation_deg_s(infos[1]["velocity_limit_raw"],
                                                                 s.gantry_ratio)}
        # a hair below the limit: converted back to raw units it must not exceed it
        allowed = {key: value * (1.0 - 1e-9) for key, value in allowed.items()}
        lowered = {key: allowed[key] for key in self._derive_speeds
                   if 0.0 < allowed[key] < getattr(lim, key)}
        if lowered:
            self._limits = replace(lim, **lowered)

    def _setup(self) -> None:
        """Identify both servos, check limits, then velocity mode, watchdog, torque on."""
        bus, s = self._bus, self.settings
        roles = (("insertion", s.insertion_id, "max_insertion_mm_s"),
                 ("rotation", s.rotation_id, "max_rotation_deg_s"))
        infos = []
        for role, dxl_id, _ in roles:
            info = bus.identify(dxl_id, role)
            infos.append(info)
            if info["model"] not in MODELS:
                raise DeviceError(f"{role} servo id {dxl_id} on {s.port} has model number "
                                  f"{info['model']}, expected 1010 (XH430-W210) or 1000 "
                                  "(XH430-W350)")
            if info["hardware_error_status"]:
                raise DeviceError(f"{role} servo id {dxl_id} on {s.port} reports a hardware "
                                  f"error ({describe_hw_error(info['hardware_error_status'])})"
                                  "; fix the cause and reboot it")
        self._derive_speeds_from(infos)
        need = self._raw_limits()
        for (role, dxl_id, key), raw_needed, info in zip(roles, need, infos, strict=True):
            if raw_needed > info["velocity_limit_raw"]:
                raise DeviceValueError(key, f"{getattr(self._limits, key):g} needs "
                                       f"{u.raw_to_rpm(raw_needed):.1f} rpm but {role} servo id "
                                       f"{dxl_id} has Velocity Limit {info['velocity_limit_raw']} "
                                       f"({info['velocity_limit_rpm']:.1f} rpm)")
            self.info[dxl_id] = info
        for dxl_id in bus.ids:
            bus.write1(dxl_id, ADDR_TORQUE_ENABLE, 0, "torque off")
            bus.write1(dxl_id, ADDR_OPERATING_MODE, 1, "operating mode velocity")
            bus.write1(dxl_id, ADDR_WATCHDOG, 0, "bus watchdog clear")
            comm, err = bus.ph.write4ByteTxRx(bus.port, dxl_id, ADDR_GOAL_VELOCITY, 0)
            bus.check(dxl_id, "goal velocity 0", comm, err)
            bus.write1(dxl_id, ADDR_WATCHDOG, s.watchdog_20ms, "bus watchdog on")
            bus.write1(dxl_id, ADDR_TORQUE_ENABLE, 1, "torque on")
        for odo in self._odo:
            odo.rebase()
        self._goal_raw = [0, 0]

    def connect(self) -> None:
        """Open the port, run the connect sequence and start the bus thread.

        A wrong port, a missing id, a wrong model or a config above the servo's Velocity Limit
        raise DeviceError / DeviceValueError naming it; nothing has moved then."""
        with self._lock:
            self._bus.open()
            try:
                self._setup()
            except BaseException:
                self._torque_off_quietly()
                self._bus.close()
                raise
            self._read_cycle()
        self._run.set()
        self._thread = threading.Thread(target=self._loop, name="dxl-bus", daemon=True)
        self._thread.start()

    def _torque_off_quietly(self) -> None:
        for dxl_id in self._bus.ids:
            try:
                self._bus.ph.write1ByteTxRx(self._bus.port, dxl_id, ADDR_TORQUE_ENABLE, 0)
            except PORT_ERRORS:
                pass
            self._bus.port.is_using = False

    # -- the bus thread ----------------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.settings.bus_hz
        next_t = time.monotonic()
        while self._run.is_set():
            with self._lock:
                if self._port_fault is not None:
                    self._try_reopen()
                else:
                    try:
                        self._cycle()
                    except PORT_ERRORS as exc:
                        self._bus.port.is_using = False
                        self._bus.close()
                        self._zero_goals()
                        self._port_fault = f"adapter on {self.settings.port} lost: {exc!r}"
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()

    def _try_reopen(self) -> None:
        try:
            self._bus.open()
            self._setup()
        except (DeviceError, *PORT_ERRORS):
            self._bus.close()
            time.sleep(0.05)
            return
        self._port_fault = None
        self._failures = 0

    def _zero_goals(self) -> None:
        self._goal_raw = [0, 0]
        self._cmd = (0.0, 0.0)

    def _write_goals(self) -> None:
        bus = self._bus
        for dxl_id, raw in zip(bus.ids, self._goal_raw, strict=True):
            data = u.to_le_bytes(raw)
            if not bus.sync_write.changeParam(dxl_id, data):
                bus.sync_write.addParam(dxl_id, data)
        bus.sync_write.txPacket()

    def _read_cycle(self) -> bool:
        """Sync read 126..135 of both servos; True if both answered. Alerts latch a fault."""
        bus = self._bus
        bus.sync_read.txPacket()
        readings = []
        for dxl_id in bus.ids:
            data, comm, err = bus.ph.readRx(bus.port, dxl_id, READ_LEN)
            if comm != COMM_SUCCESS:
                return False
            readings.append((dxl_id, bytes(data), err))
        self._t_s = self._clock()
        for k, (dxl_id, data, err) in enumerate(readings):
            self._present_current[k] = int.from_bytes(data[0:2], "little", signed=True)
            self._present_vel[k] = int.from_bytes(data[2:6], "little", signed=True)
            self._odo[k].update(int.from_bytes(data[6:10], "little", signed=True))
            if err & ERRBIT_ALERT and self._hw_fault is None:
                self._on_alert(dxl_id)
        return True

    def _on_alert(self, dxl_id: int) -> None:
        self._zero_goals()
        try:
            bits, _ = self._bus.read(dxl_id, ADDR_HW_ERROR, 1, "read hardware error status")
            what = describe_hw_error(bits)
        except DeviceError as exc:
            what = f"unreadable ({exc})"
        self._hw_fault = (f"servo id {dxl_id} hardware error: {what}; motion stopped, "
                          "reboot() to recover")

    def _cycle(self) -> None:
        self._apply_travel_limits()
        self._write_goals()
        if self._read_cycle():
            self._failures = 0
            self._cycles += 1
            return
        self._failures += 1
        self._bus.port.clearPort()
        if self._failures > self.settings.max_retries and self._comm_fault is None:
            self._zero_goals()
            self._write_goals()
            self._comm_fault = (f"no answer from servos {self._bus.ids} on {self.settings.port} "
                                f"after {self._failures} tries; motion stopped, reset() to retry")

    def _apply_travel_limits(self) -> None:
        lim = self._limits
        x = self._insertion_mm()
        if self._goal_raw[0] > 0 and x >= lim.insertion_max_mm:
            self._goal_raw[0] = 0
            self._limit_msg = f"insertion stopped at travel max {lim.insertion_max_mm:g} mm"
        elif self._goal_raw[0] < 0 and x <= lim.insertion_min_mm:
            self._goal_raw[0] = 0
            self._limit_msg = f"insertion stopped at travel min {lim.insertion_min_mm:g} mm"

    # -- Robot ---------------------------------------------------------------------------------
    def _insertion_mm(self) -> float:
        return self._limits.insertion_min_mm + u.ticks_to_insertion_mm(
            self._odo[0].ticks, self.settings.wheel_diameter_mm)

    def _rotation_deg(self) -> float:
        return u.ticks_to_rotation_deg(self._odo[1].ticks, self.settings.gantry_ratio)

    def _fault(self) -> str | None:
        return self._hw_fault or self._port_fault or self._comm_fault or self._estop

    def command_velocity(self, insertion_mm_s: float, rotation_deg_s: float) -> VelocityCommand:
        """Clamp to the limits, convert to raw goal velocities; the bus thread sends them."""
        ins = require_finite("insertion_mm_s", insertion_mm_s)
        rot = require_finite("rotation_deg_s", rotation_deg_s)
        fault = self._fault()
        if fault is not None:
            raise DeviceStateError(f"{self.name} is in fault: {fault}")
        lim, s = self._limits, self.settings
        ins, reasons = clamp_axis("insertion", "mm", ins, lim.max_insertion_mm_s,
                                  self._insertion_mm(), lim.insertion_min_mm,
                                  lim.insertion_max_mm)
        rot, rot_reasons = clamp_axis("rotation", "deg", rot, lim.max_rotation_deg_s,
                                      self._rotation_deg(), lim.rotation_min_deg,
                                      lim.rotation_max_deg)
        reasons += rot_reasons
        raw_lim = self._raw_limits()
        raw = [u.round_raw(u.insertion_mm_s_to_raw(ins, s.wheel_diameter_mm)),
               u.round_raw(u.rotation_deg_s_to_raw(rot, s.gantry_ratio))]
        raw = [max(-math.floor(m), min(math.floor(m), r)) for r, m in zip(raw, raw_lim,
                                                                            strict=True)]
        with self._state_lock:
            self._goal_raw = raw
            self._cmd = (ins, rot)
            self._stopped = False
            self._limit_msg = ""
        return VelocityCommand(ins, rot, "; ".join(reasons) or None)

    def stop(self) -> None:
        """Goal velocity 0 on both servos (sent on the next bus cycle)."""
        with self._state_lock:
            self._zero_goals()
            self._stopped = True

    def emergency_stop(self, message: str = "emergency stop") -> None:
        """Zero both goals now and latch a fault until `reset()`."""
        self._estop = message
        with self._lock:
            self._zero_goals()
            if self._port_fault is None and self._bus.port.is_open:
                try:
                    self._write_goals()
                except PORT_ERRORS:
                    pass

    def reset(self) -> None:
        """Clear an emergency stop or a comm fault (re-running setup); not a hardware error."""
        if self._hw_fault is not None:
            raise DeviceStateError(f"{self._hw_fault}; reset() cannot clear it")
        with self._lock:
            if self._comm_fault is not None:
                self._bus.port.is_using = False
                self._setup()
                self._comm_fault = None
                self._failures = 0
            self._estop = None
            self._zero_goals()

    def reboot(self) -> None:
        """Reboot both servos (clears a hardware error), then the connect sequence again."""
        with self._lock:
            bus = self._bus
            for dxl_id in bus.ids:
                comm, err = bus.ph.reboot(bus.port, dxl_id)
                bus.check(dxl_id, "reboot", comm, err)
            time.sleep(0.05)
            self._setup()
            self._hw_fault = self._comm_fault = self._estop = None
            self._failures = 0
            self._zero_goals()

    def _state(self) -> tuple[RobotState, str]:
        fault = self._fault()
        if fault is not None:
            return "fault", fault
        if self._limit_msg:
            return "limit", self._limit_msg
        if any(self._goal_raw) or any(self._present_vel):
            return "moving", ""
        return ("stopped" if self._stopped else "idle"), ""

    def telemetry(self) -> RobotTelemetry:
        s = self.settings
        state, message = self._state()
        return RobotTelemetry(
            t_s=self._t_s, insertion_mm=self._insertion_mm(),
            rotation_deg=self._rotation_deg(),
            insertion_mm_s=u.raw_to_insertion_mm_s(self._present_vel[0], s.wheel_diameter_mm),
            rotation_deg_s=u.raw_to_rotation_deg_s(self._present_vel[1], s.gantry_ratio),
            state=state, message=message)

    def status(self) -> DeviceStatus:
        state, message = self._state()
        return DeviceStatus(self.name, "real", state != "fault",
                            message or f"{state} ({self.settings.port})")

    @property
    def goal_raw(self) -> tuple[int, int]:
        """The raw goal velocities the bus thread sends (insertion, rotation)."""
        return self._goal_raw[0], self._goal_raw[1]

    def close(self) -> None:
        """Stop the bus thread, goal velocity 0, torque off, close the port."""
        self._run.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            self._zero_goals()
            if self._bus.port.is_open:
                try:
                    self._write_goals()
                    self._torque_off_quietly()
                except PORT_ERRORS:
                    pass
            self._bus.close()


def probe(section: Any) -> dict[str, Any]:
    """For `lumenforce doctor`: what is on the bus, without enabling torque or moving.

    Returns {"port", "baudrate", "ok", "servos": {role: {...} or {"error": ...}}, "problems"}."""
    settings = DynamixelSettings.from_section(section)
    bus = _Bus(settings)
    out: dict[str, Any] = {"port": settings.port, "baudrate": settings.baudrate,
                           "servos": {}, "problems": []}
    try:
        bus.open()
    except DeviceError as exc:
        out["problems"].append(str(exc))
        out["ok"] = False
        return out
    try:
        for role, dxl_id in (("insertion", settings.insertion_id),
                             ("rotation", settings.rotation_id)):
            try:
                info = bus.identify(dxl_id, role)
            except DeviceError as exc:
                out["servos"][role] = {"id": dxl_id, "error": str(exc)}
                out["problems"].append(str(exc))
                continue
            out["servos"][role] = info
            if info["model"] not in MODELS:
                out["problems"].append(f"{role} servo id {dxl_id}: model {info['model']} is "
                                       "not an XH430 (1010 / 1000)")
            if info["hardware_error_status"]:
                out["problems"].append(f"{role} servo id {dxl_id}: hardware error "
                                       f"{describe_hw_error(info['hardware_error_status'])}; "
                                       "reboot it")
    except PORT_ERRORS as exc:
        out["problems"].append(f"port {settings.port} failed: {exc!r}")
    finally:
        bus.close()
    out["ok"] = not out["problems"]
    return out

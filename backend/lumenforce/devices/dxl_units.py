"""Pure XH430 unit conversions: velocity raw (0.229 rpm) and position ticks (4096 per rev).

Insertion goes through a friction wheel of diameter D (mm, no slip): mm/s = rpm/60 * pi * D.
Rotation goes through a gantry of ratio G (servo turns per drive turn): deg/s = rpm * 6 / G.
"""

from __future__ import annotations

import math

VELOCITY_UNIT_RPM = 0.229
TICKS_PER_REV = 4096
CURRENT_UNIT_MA = 2.69


def to_signed(value: int, bits: int) -> int:
    """Two's complement reading of an unsigned register value of `bits` bits."""
    value &= (1 << bits) - 1
    return value - (1 << bits) if value & (1 << (bits - 1)) else value


def to_le_bytes(value: int, size: int = 4) -> list[int]:
    """A signed int as `size` little-endian bytes (two's complement), for GroupSyncWrite."""
    return list((value & ((1 << (8 * size)) - 1)).to_bytes(size, "little"))


def raw_to_rpm(raw: float) -> float:
    return raw * VELOCITY_UNIT_RPM


def insertion_mm_s_to_raw(mm_s: float, wheel_diameter_mm: float) -> float:
    """Goal velocity (raw units, unrounded) for an insertion speed in mm/s."""
    return mm_s * 60.0 / (math.pi * wheel_diameter_mm) / VELOCITY_UNIT_RPM


def raw_to_insertion_mm_s(raw: float, wheel_diameter_mm: float) -> float:
    return raw * VELOCITY_UNIT_RPM / 60.0 * math.pi * wheel_diameter_mm


def rotation_deg_s_to_raw(deg_s: float, gantry_ratio: float) -> float:
    """Goal velocity (raw units, unrounded) for a rotation speed in deg/s of the drive."""
    return deg_s * gantry_ratio / (VELOCITY_UNIT_RPM * 6.0)


def raw_to_rotation_deg_s(raw: float, gantry_ratio: float) -> float:
    return raw * VELOCITY_UNIT_RPM * 6.0 / gantry_ratio


def ticks_to_insertion_mm(ticks: float, wheel_diameter_mm: float) -> float:
    return ticks / TICKS_PER_REV * math.pi * wheel_diameter_mm


def ticks_to_rotation_deg(ticks: float, gantry_ratio: float) -> float:
    return ticks / TICKS_PER_REV * 360.0 / gantry_ratio


def round_raw(raw: float) -> int:
    """Nearest integer raw velocity, halves away from zero (symmetric for +/-)."""
    return int(math.copysign(math.floor(abs(raw) + 0.5), raw))


class Odometer:
    """Multi-turn position as accumulated deltas of Present Position (ticks).

    The 32-bit register is differenced modulo 2**32, so wrap-around is harmless; after a reboot
    (position reset into one turn) call `rebase()` so the jump is not counted."""

    def __init__(self) -> None:
        self.ticks = 0
        self._last: int | None = None

    def update(self, raw_position: int) -> int:
        """Feed one Present Position reading (signed or unsigned); returns the total ticks."""
        raw = raw_position & 0xFFFFFFFF
        if self._last is not None:
            self.ticks += to_signed(raw - self._last, 32)
        self._last = raw
        return self.ticks

    def rebase(self) -> None:
        """Forget the last reading: the next one becomes the new reference."""
        self._last = None

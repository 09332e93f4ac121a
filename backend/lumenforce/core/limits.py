"""Physical bounds of every parameter a user can set (mm, N, N*mm^2, s, px, deg).

One table, used by the solver's case schema, the TRIAL.toml / RIG.toml models (and through
them the REST API, whose OpenAPI schema carries the same minimum and maximum) and the
dashboard. A value outside its range is a typo or a unit error, and some would make a frame's
analysis take unbounded time (a 100001 px blur kernel), so they are refused naming the key and
the range. Pure data: no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Bound:
    """Closed range [lo, hi] of one parameter, with its unit and why the ends are there."""

    lo: float
    hi: float
    unit: str
    why: str = ""

    def describe(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"[{self.lo:g}, {self.hi:g}]{unit}"

    def contains(self, value: float) -> bool:
        return self.lo <= value <= self.hi


# the wire and its model
WIRE_LENGTH_MM = Bound(1.0, 3000.0, "mm", "a modelled window up to a 3 m wire")
DIAMETER_MM = Bound(0.1, 5.0, "mm", "a 0.004\" microwire to a 15 F catheter")
EI_NMM2 = Bound(1e-3, 1e6, "N*mm^2", "a polymer microcatheter tip to a 5 mm steel rod")
EA_N = Bound(1.0, 1e8, "N", "axial stiffness E*A")
KGA_N = Bound(1.0, 1e8, "N", "shear stiffness k*G*A")
EI_TOLERANCE = Bound(0.0, 0.9, "", "EI's 90 % range relative to the profile: exact to +-90 %")
REST_CURVATURE_PER_MM = Bound(-2.0, 2.0, "1/mm", "a tip bent no tighter than 0.5 mm radius")
POINT_FORCE_N = Bound(-100.0, 100.0, "N", "a load on a guidewire")
COORDINATE_MM = Bound(-1e4, 1e4, "mm", "within 10 m of the base")
DISTANCE_FROM_TIP_MM = Bound(0.0, 3000.0, "mm")

# safety and motion
CF_LIMIT_N = Bound(0.001, 10.0, "N", "1 mN (below sensing) to 10 N (far above rupture)")
SPEED_MM_S = Bound(0.0, 200.0, "mm/s", "robot insertion speed")
ROTATION_DEG_S = Bound(0.0, 3600.0, "deg/s", "robot rotation speed")
INSERTION_TRAVEL_MM = Bound(1.0, 3000.0, "mm")
TARE_S = Bound(0.1, 10.0, "s", "how long the unloaded F/T sensor is averaged for a tare")
MONITOR_TIMEOUT_S = Bound(0.05, 5.0, "s", "how long the robot may move with no analysed frame")
FRICTION_MU = Bound(0.0, 1.0, "")

# imaging
MM_PER_PX = Bound(1e-3, 10.0, "mm/px", "a microscope to a wide-angle view")
CHECKER_SQUARE_MM = Bound(0.05, 200.0, "mm", "a printed micro-board to an A3 sheet's squares")
CHECKERBOARD_IMAGES = Bound(1, 50, "images", "one view (the plane) to a thorough lens survey")
IMAGE_PX = Bound(0.0, 20000.0, "px", "a pixel coordinate")
BLUR_KSIZE_PX = Bound(1, 31, "px", "odd; larger blurs the 4-10 px wire away")
MORPH_KERNEL_PX = Bound(0, 31, "px")
STEP_PX = Bound(0.25, 50.0, "px", "search-window step along the wire")
WINDOW_HALF_PX = Bound(1.0, 200.0, "px", "search window half length across the wire")
CONTACT_DISTANCE_PX = Bound(0.1, 50.0, "px")
MIN_RUN_PX = Bound(1, 100, "px")
MAX_GAP_STEPS = Bound(0, 100, "steps")
BASE_FIT_PX = Bound(2.0, 2000.0, "px")
CANNY_RATIO = Bound(1.01, 100.0, "")
CANNY_HIGH = Bound(1e-3, 1e5, "")
CAMERA_FPS = Bound(0.1, 240.0, "1/s")

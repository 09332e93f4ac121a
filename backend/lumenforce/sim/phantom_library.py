"""Named anthropomorphic aortic-arch phantoms (AP view: the patient's right on the image left),
sized like an adult and placed in a 384 x 216 mm frame (1920 x 1080 px at 0.2 mm/px).

Diameters (mm): ascending aorta 30, arch 27-28, descending aorta 25; brachiocephalic trunk 12;
subclavians 9; common carotids 7. The arch is ~95 mm wide across its outer walls.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from scipy.interpolate import CubicSpline

from .phantom import Phantom, UnknownPhantomError, Vessel

STEP_MM = 0.5  # centerline sample spacing
_OVERLAP_MM = 4.0  # the aorta pieces overlap by this much on each side of a junction


def smooth_centerline(control_mm: np.ndarray, step_mm: float = STEP_MM) -> np.ndarray:
    """(n, 2) samples every step_mm along the cubic spline (chord-length parameter) through
    the (m, 2) control points; the first and last control points are kept exactly."""
    p = np.asarray(control_mm, dtype=np.float64)
    u = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    spline = CubicSpline(u, p, axis=0)
    dense = spline(np.linspace(0.0, u[-1], int(u[-1] / step_mm * 20) + 2))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))])
    n = max(int(round(s[-1] / step_mm)), 1)
    s_new = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(s_new, s, dense[:, 0]), np.interp(s_new, s, dense[:, 1])])


def arclength(c: np.ndarray) -> np.ndarray:
    """(n,) cumulative length (mm) along an (n, 2) polyline."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(c, axis=0).T))])


def _aorta(control: list[tuple[float, float]], junction_y_mm: float,
           radius_at: tuple[float, float, float, float]) -> tuple[Vessel, Vessel, Vessel]:
    """Descending aorta, arch and ascending aorta cut from one smooth centerline running from
    the access (bottom) up over the arch and down to the root, split where the centerline
    crosses junction_y_mm; radius_at: radius at the access, the two junctions and the root."""
    c = smooth_centerline(np.array(control))
    s = arclength(c)
    above = np.flatnonzero(c[:, 1] < junction_y_mm)
    s1, s2 = s[above[0]], s[above[-1]]
    r = np.interp(s, [0.0, s1, s2, s[-1]], radius_at)
    k = int(round(_OVERLAP_MM / STEP_MM))
    i1, i2 = above[0], above[-1]
    return (Vessel("descending-aorta", c[:i1 + k + 1], r[:i1 + k + 1], None),
            Vessel("arch", c[i1 - k:i2 + k + 1], r[i1 - k:i2 + k + 1], "descending-aorta"),
            Vessel("ascending-aorta", c[i2 - k:], r[i2 - k:], "arch"))


def _branch(name: str, parent: Vessel, anchor_mm: tuple[float, float], radius_mm: float,
            waypoints: list[tuple[float, float]], clearance_mm: float = 0.5) -> Vessel:
    """A branch of constant radius starting inside parent, at the parent centerline point
    nearest anchor_mm shifted toward the first waypoint so that the branch's start disc stays
    clearance_mm inside the parent's wall, then through the waypoints (mm)."""
    c, r = parent.centerline_mm, parent.radius_mm
    i = int(np.argmin(np.hypot(*(c - np.asarray(anchor_mm)).T)))
    toward = np.asarray(waypoints[0], dtype=np.float64) - c[i]
    t = np.gradient(c, axis=0)[i]
    n = np.array([t[1], -t[0]]) / np.hypot(*t)
    n *= np.sign(n @ toward)
    start = c[i] + n * (r[i] - radius_mm - clearance_mm)
    line = smooth_centerline(np.vstack([start, waypoints]))
    return Vessel(name, line, np.full(len(line), radius_mm), parent.name)


_AORTA_CONTROL = [(236.0, 196.0), (237.0, 170.0), (236.0, 145.0), (232.0, 122.0), (224.0, 104.0),
                  (211.0, 92.0), (196.0, 88.0), (183.0, 93.0), (173.0, 107.0), (169.0, 127.0),
                  (169.0, 150.0), (171.0, 166.0)]
_AORTA_RADII = (12.5, 13.0, 14.0, 15.0)
_JUNCTION_Y = 118.0
_BCT = [(181.0, 70.0), (178.0, 60.0), (176.0, 54.0)]
_RSA = [(158.0, 60.0), (140.0, 58.0), (112.0, 56.0), (85.0, 62.0)]
_RCCA = [(164.0, 36.0), (150.0, 12.0)]
_LCCA = [(200.0, 66.0), (204.0, 40.0), (208.0, 12.0)]
_LSA = [(220.0, 68.0), (230.0, 55.0), (260.0, 45.0), (300.0, 48.0), (338.0, 63.0)]


def _access(desc: Vessel, name: str, vessels: tuple[Vessel, ...]) -> Phantom:
    c = desc.centerline_mm
    d = c[4] - c[0]
    return Phantom(name, vessels, desc.name, c[0].copy(), d / np.hypot(*d))


def _right_branches(arch: Vessel) -> tuple[Vessel, Vessel, Vessel]:
    """The brachiocephalic trunk from the arch top, splitting into the RSA and the RCCA."""
    bct = _branch("bct", arch, (183.0, 80.0), 6.0, _BCT, clearance_mm=1.0)
    end = tuple(bct.centerline_mm[-7])
    return bct, _branch("rsa", bct, end, 4.5, _RSA), _branch("rcca", bct, end, 3.5, _RCCA)


def aortic_arch() -> Phantom:
    """Normal left arch: BCT (splitting into RSA and RCCA), LCCA and LSA from the arch top."""
    desc, arch, asc = _aorta(_AORTA_CONTROL, _JUNCTION_Y, _AORTA_RADII)
    bct, rsa, rcca = _right_branches(arch)
    lcca = _branch("lcca", arch, (199.0, 76.0), 3.5, _LCCA, clearance_mm=1.0)
    lsa = _branch("lsa", arch, (216.0, 80.0), 4.5, _LSA, clearance_mm=1.0)
    return _access(desc, "aortic-arch", (desc, arch, asc, bct, rsa, rcca, lcca, lsa))


def bovine_arch() -> Phantom:
    """Bovine arch: the LCCA arises from the BCT instead of the arch."""
    desc, arch, asc = _aorta(_AORTA_CONTROL, _JUNCTION_Y, _AORTA_RADII)
    bct, rsa, rcca = _right_branches(arch)
    lcca = _branch("lcca", bct, tuple(bct.centerline_mm[14]), 3.5,
                   [(189.0, 66.0), (196.0, 42.0), (206.0, 12.0)])
    lsa = _branch("lsa", arch, (216.0, 80.0), 4.5, _LSA, clearance_mm=1.0)
    return _access(desc, "bovine-arch", (desc, arch, asc, bct, rsa, rcca, lcca, lsa))


PHANTOMS: Mapping[str, Phantom] = MappingProxyType({
    "aortic-arch": aortic_arch(),
    "bovine-arch": bovine_arch(),
})


def get_phantom(name: str) -> Phantom:
    """The library phantom called name."""
    try:
        return PHANTOMS[name]
    except KeyError:
        raise UnknownPhantomError(f"unknown phantom {name!r}; available: "
                                  f"{', '.join(sorted(PHANTOMS))}") from None

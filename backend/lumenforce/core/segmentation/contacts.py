"""Wire-wall contacts: centerline samples closer to the vessel boundary than the contact
distance, grouped into runs along one wall (split where the wire lifts off a little between
two contacts), each represented by its closest approach. The normal of a contact along the
wire is the wire's own (the wall's where it is smooth, the only one at a corner); a tip
pressed into the wall touches with its end, and its normal is the wall's."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates, uniform_filter1d
from scipy.signal import find_peaks

from .types import Centerline, ImageContact, SegmentationParams, VesselBoundary

BASE_MARGIN_PX = 5.0  # contacts this close to the base (where the wire enters) are ignored
MERGE_GAP_SAMPLES = 3  # runs of contact samples closer than this are one contact
WALL_FIT_PX = 6.0  # radius of the boundary points fitted with the local wall
SMOOTH_SAMPLES = 5  # moving average of the distance profile of a run
PROMINENCE_PX = 0.3  # a run is split between minima deeper than this (px)
FIT_HALF_PX = 10.0  # half width of the parabola fitted around the closest approach (px)
TIP_ZONE_PX = 6.0  # a contact run ending this close to the tip already holds the tip
TIP_ALLOWANCE_PX = 1.5  # extra contact distance of the tip: the blur rounds it off short
TIP_END_PX = 0.5  # a run whose end sample is this close to its closest approach touches by it
TANGENT_HALF_PX = 4.0  # half the chord the wire's normal at a contact is taken over
MIN_SEPARATION_PX = 3.0  # contacts closer along the wire are one (the closer to the wall)
CROSSING_PX = 0.5  # a run whose side of the wall goes beyond this both ways is a crossing
_SAME_WALL = 0.5  # cosine between lumen sides of points of the same wall


def _nearest_edges(points: np.ndarray, boundary: VesselBoundary) -> tuple[np.ndarray, np.ndarray]:
    """Exact distance (n,) of points (n, 2) to the nearest boundary point, and its index (n,):
    the best of the nearest-edge labels of the 3 x 3 pixels around each point."""
    h, w = boundary.shape
    xi = np.clip(np.round(points[:, 0]).astype(int), 1, w - 2)
    yi = np.clip(np.round(points[:, 1]).astype(int), 1, h - 2)
    off = np.arange(-1, 2)
    labels = boundary.nearest[(yi[:, None, None] + off[None, :, None]),
                              (xi[:, None, None] + off[None, None, :])].reshape(len(points), 9)
    d = np.hypot(*(boundary.points_px[labels] - points[:, None, :]).transpose(2, 0, 1))
    best = np.argmin(d, axis=1)
    rows = np.arange(len(points))
    return d[rows, best], labels[rows, best]


def _runs(flags: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the runs of True in flags (n,), runs closer than MERGE_GAP_SAMPLES
    merged."""
    idx = np.flatnonzero(flags)
    if len(idx) == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > MERGE_GAP_SAMPLES) + 1
    return [np.arange(g[0], g[-1] + 1) for g in np.split(idx, breaks)]


def _split_sides(run: np.ndarray, side: np.ndarray) -> list[np.ndarray]:
    """A run (n,) split where its nearest wall changes side (n,) (+1 / -1: left / right of
    the wire), as between contacts close together on opposite walls."""
    return np.split(run, np.flatnonzero(side[1:] != side[:-1]) + 1)


def _split_minima(run: np.ndarray, d: np.ndarray) -> list[np.ndarray]:
    """A run (n,) split between the minima of its distances d (n,) (smoothed over
    SMOOTH_SAMPLES) that are more than PROMINENCE_PX deep: contacts close together on one
    wall, the wire lifting off a little between them."""
    ds = uniform_filter1d(d, SMOOTH_SAMPLES, mode="nearest")
    minima, _ = find_peaks(-ds, prominence=PROMINENCE_PX)
    if len(minima) < 2:
        return [run]
    cuts = [a + int(np.argmax(ds[a:b])) for a, b in zip(minima[:-1], minima[1:], strict=True)]
    return np.split(run, cuts)


def _crosses(points: np.ndarray, nearest: np.ndarray, boundary: VesselBoundary) -> bool:
    """Whether the wire crosses the boundary along points (n, 2) (nearest edge indices
    (n,)): its side of the wall flips. A wire in the lumen touches walls, it does not cross
    them; it crosses where it enters the vessel."""
    if boundary.lumen_side is None:
        return False
    side = np.einsum("ij,ij->i", points - boundary.points_px[nearest],
                     boundary.lumen_side[nearest])
    return bool(side.min() < -CROSSING_PX and side.max() > CROSSING_PX)


def _closest(s: np.ndarray, d: np.ndarray) -> int:
    """Index into s (n,) of the closest approach: from the smallest smoothed d, twice the
    vertex of a parabola fitted to d(s) within FIT_HALF_PX around it (a window symmetric
    about the minimum, so the run's ends do not pull it), kept when convex and inside the
    window. The fit averages out the noise of the edge points along a nearly parallel wall."""
    k = int(np.argmin(uniform_filter1d(d, SMOOTH_SAMPLES, mode="nearest")))
    for _ in range(2):
        near = np.abs(s - s[k]) <= FIT_HALF_PX
        if near.sum() < 5:
            break
        c2, c1, _ = np.polyfit(s[near] - s[k], d[near], 2)
        vertex = s[k] - c1 / (2 * c2) if c2 > 0 else np.inf
        if not s[near][0] <= vertex <= s[near][-1]:
            break
        k = int(np.argmin(np.abs(s - vertex)))
    return k


def _wire_normal(pts: np.ndarray, s: np.ndarray, k: int, toward: np.ndarray) -> np.ndarray:
    """Unit normal (2,) of the centerline at sample k (the chord over +-TANGENT_HALF_PX), on
    the side of `toward`. A frictionless wall pushes a smooth wire along the wire's own
    normal: where the wall is smooth the two are tangent and their normals agree, and at a
    convex corner (an ostium's lip, a carina) the wire's normal is the only one there is; a
    fit of the wall across the corner tilts it by 10-30 degrees."""
    lo = int(np.searchsorted(s, s[k] - TANGENT_HALF_PX))
    hi = min(int(np.searchsorted(s, s[k] + TANGENT_HALF_PX)), len(pts) - 1)
    chord = pts[hi] - pts[lo]
    length = float(np.hypot(*chord))
    if hi <= lo or length < 1e-9:
        return toward
    normal = np.array([-chord[1], chord[0]]) / length
    return normal if normal @ toward >= 0 else -normal


def _wall_at(boundary: VesselBoundary, i: int, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The wall point facing point (2,) and the wall's unit normal there: from a parabola
    fitted to the boundary points of the same wall within WALL_FIT_PX of boundary point i,
    in the frame of their principal axis (a line when there are too few points)."""
    centre = boundary.points_px[i]
    h, w = boundary.shape
    r = int(np.ceil(WALL_FIT_PX)) + 1
    x0, y0 = np.maximum(np.round(centre).astype(int) - r, 0)
    x1, y1 = np.minimum(np.round(centre).astype(int) + r + 1, (w, h))
    ys, xs = np.nonzero(boundary.edges[y0:y1, x0:x1])
    near = boundary.nearest[ys + y0, xs + x0]
    pts = boundary.points_px[near]
    keep = np.hypot(*(pts - centre).T) <= WALL_FIT_PX
    if boundary.lumen_side is not None:
        keep &= boundary.lumen_side[near] @ boundary.lumen_side[i] > _SAME_WALL
    pts = pts[keep]
    if len(pts) < 3:
        side = boundary.lumen_side[i] if boundary.lumen_side is not None else np.array([0., 1.])
        return centre, side
    mean = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - mean, full_matrices=False)
    along, across = vt[0], vt[1]
    u, v = (pts - mean) @ along, (pts - mean) @ across
    up = float((point - mean) @ along)
    if len(pts) >= 6 and np.ptp(u) > 4.0:
        c2, c1, c0 = np.polyfit(u, v, 2)
        slope = 2 * c2 * up + c1
        tangent = along + slope * across
        normal = np.array([-tangent[1], tangent[0]]) / np.hypot(*tangent)
        return mean + up * along + (c2 * up * up + c1 * up + c0) * across, normal
    return mean + up * along, across


def find_contacts(centerline: Centerline, boundary: VesselBoundary,
                  params: SegmentationParams) -> tuple[ImageContact, ...]:
    """Contacts of a centerline with the boundary: runs of samples within contact_distance_px
    of the nearest boundary point (a tip up to TIP_ALLOWANCE_PX farther is a contact too),
    split by wall side and between separate minima, dropped when closest within
    BASE_MARGIN_PX of the base or crossing the wall (where the wire enters the vessel). Each
    gives its sample of closest approach (the last sample when the end touches: at_tip), the
    facing point of the locally fitted wall (wall_px), the unit normal towards the wire (the
    wire's normal; the fitted wall's at the tip) and the distance (px) along it."""
    pts, s = centerline.points_px, centerline.s_px
    if not centerline.found or len(pts) == 0 or len(boundary.points_px) == 0:
        return ()
    approx = map_coordinates(boundary.distance_px, [pts[:, 1], pts[:, 0]], order=1,
                             mode="nearest")
    candidate = np.flatnonzero(approx < params.contact_distance_px + TIP_ALLOWANCE_PX + 2.0)
    if len(candidate) == 0:
        return ()
    d, near = _nearest_edges(pts[candidate], boundary)
    flags = np.zeros(len(pts), bool)
    flags[candidate[d < params.contact_distance_px]] = True
    dist = np.full(len(pts), np.inf)
    nearest = np.full(len(pts), -1)
    dist[candidate], nearest[candidate] = d, near
    tangent = np.gradient(pts, axis=0)
    toward = boundary.points_px[np.maximum(nearest, 0)] - pts
    side = np.sign(tangent[:, 0] * toward[:, 1] - tangent[:, 1] * toward[:, 0])
    contacts = []
    runs = [run[np.isfinite(dist[run])] for run in _runs(flags)]
    tip = len(pts) - 1
    tip_zone = s >= s[-1] - TIP_ZONE_PX
    if not flags[tip_zone].any() and dist[tip] < params.contact_distance_px + TIP_ALLOWANCE_PX:
        runs.append(np.array([tip]))  # the tip against the wall, short of the blur
    runs = [r for r in runs if len(r) and not _crosses(pts[r], nearest[r], boundary)]
    for run in (part for r in runs for wall in _split_sides(r, side[r])
                for part in _split_minima(wall, dist[wall])):
        k = int(run[_closest(s[run], dist[run])])
        if s[k] < BASE_MARGIN_PX:
            continue  # where the wire enters, at the base
        at_tip = bool(run[-1] == tip and s[k] >= s[-1] - TIP_ZONE_PX
                      and dist[tip] <= dist[run].min() + TIP_END_PX)
        if at_tip:
            k = tip  # the end touches: the wire beyond the closest sample is the blur's
        point = pts[k]
        wall, normal = _wall_at(boundary, int(nearest[k]), point)
        offset = float((point - wall) @ normal)
        if offset < 0:
            normal, offset = -normal, -offset
        if offset < 1e-6 and boundary.lumen_side is not None:
            side = boundary.lumen_side[nearest[k]]
            normal = normal if side @ normal >= 0 else -normal
        if not at_tip:  # the force is normal to the wire where it touches (see above)
            normal = _wire_normal(pts, s, k, normal)
            offset = abs(float((point - wall) @ normal))
        contacts.append(ImageContact(index=k, s_px=float(s[k]), point_px=point.copy(),
                                     wall_px=point - offset * normal, normal=normal,
                                     distance_px=offset, at_tip=at_tip))
    return _separated(contacts)


def _separated(contacts: list[ImageContact]) -> tuple[ImageContact, ...]:
    """Of contacts closer than MIN_SEPARATION_PX along the wire, the one closest to its wall:
    where the wire passes an ostium's corner, the run splits between the corner's two walls
    at one point, and two opposed reactions there would cancel to anything."""
    kept: list[ImageContact] = []
    for c in sorted(contacts, key=lambda c: c.s_px):
        if kept and c.s_px - kept[-1].s_px < MIN_SEPARATION_PX:
            if c.distance_px < kept[-1].distance_px:
                kept[-1] = c
            continue
        kept.append(c)
    return tuple(kept)

"""Ground-truth contacts of a simulated wire: the simulator's wall forces, which act at many
points along a touching stretch, grouped into contacts the way a camera sees them (one per
stretch of wire against one wall), in the phantom (image) mm frame."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .navigation import GuidewireSimulator, WireState

MIN_CONTACT_FORCE_N = 1e-3  # the smoothed penalty pushes a little from ~0.1 mm off the wall
GAP_MM = 2.0  # points farther apart along the wire than this are separate contacts
# where the twin's camera shows a touching wire: its centre 2.2-3.1 px from the drawn wall at
# 0.2 mm/px (radius 2.2 px; the penalty contact holds it up to ~0.15 mm off), so the analysis
# of twin frames takes contacts out to this distance (with 3.0 a drawn zero level set lost
# half of the RCCA trial's contacts; 3.5 measured: recall 0.92-1.0 on the bench's trials)
TWIN_CONTACT_DISTANCE_PX = 3.5


def truth_contacts(sim: GuidewireSimulator, state: WireState | None = None,
                   s_offset_mm: float = 0.0) -> list[dict[str, Any]]:
    """Contacts as rows: s_mm (arc length from the access point minus s_offset_mm, e.g. the
    analysis window's base), x_mm, y_mm (force-weighted touching point), fx_N, fy_N, f_N (the
    wall's total force on the wire there) and fn_N, ft_N (along the mean wall normal pointing
    into the lumen, and along the wall tangent: the normal rotated by +90 degrees)."""
    st = state or sim.state
    if not len(st.point_force_N):
        return []
    order = np.argsort(st.point_s_mm)
    s = st.point_s_mm[order]
    force = st.point_force_N[order]
    xy = st.point_xy[order]
    normal = st.point_normal[order]
    magnitude = np.hypot(*force.T)
    keep = magnitude > 1e-9
    s, force, xy, normal, magnitude = s[keep], force[keep], xy[keep], normal[keep], magnitude[keep]
    if not len(s):
        return []
    # a new contact where the wire leaves the wall for a while or turns to the other wall
    split = (np.diff(s) > GAP_MM) | (np.einsum("ij,ij->i", normal[1:], normal[:-1]) < 0.5)
    groups = np.split(np.arange(len(s)), np.flatnonzero(split) + 1)
    rows = []
    for g in groups:
        total = force[g].sum(axis=0)
        f = math.hypot(*total)
        if f < MIN_CONTACT_FORCE_N:
            continue
        w = magnitude[g] / magnitude[g].sum()
        point = (w[:, None] * xy[g]).sum(axis=0)
        inward = -(w[:, None] * normal[g]).sum(axis=0)
        inward /= max(math.hypot(*inward), 1e-12)
        fx, fy = sim.frame.vector_to_world(*total)
        nx, ny = sim.frame.vector_to_world(*inward)
        x, y = sim.frame.point_to_world(*point)
        rows.append({"s_mm": float((w * s[g]).sum()) - s_offset_mm, "x_mm": x, "y_mm": y,
                     "fx_N": fx, "fy_N": fy, "f_N": f, "fn_N": fx * nx + fy * ny,
                     "ft_N": -fx * ny + fy * nx})
    return rows

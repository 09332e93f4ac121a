"""The distance grid's bilinear lookup as one compiled pass (numba, nogil, cached on disk):
the navigation physics asks for six fields at the same points a dozen times a frame, and
scipy's map_coordinates costs ~50 us a call whatever the number of points."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def bilinear_fields(fields, origin_x, origin_y, step, points, out):  # pragma: no cover
    """out[f, k] = fields[f] bilinearly interpolated at points[k] (mm; cell (0, 0) at the
    origin, cells step mm apart), coordinates clamped to the grid (map_coordinates' order=1,
    mode="nearest"), each value rounded to float32 as map_coordinates returns it for float32
    fields."""
    n_fields, height, width = fields.shape
    for k in range(points.shape[0]):
        col = (points[k, 0] - origin_x) / step
        row = (points[k, 1] - origin_y) / step
        col = min(max(col, 0.0), width - 1.0)
        row = min(max(row, 0.0), height - 1.0)
        j = min(int(math.floor(col)), width - 2)
        i = min(int(math.floor(row)), height - 2)
        fx, fy = col - j, row - i
        w00, w01 = (1.0 - fy) * (1.0 - fx), (1.0 - fy) * fx
        w10, w11 = fy * (1.0 - fx), fy * fx
        for f in range(n_fields):
            value = (w00 * fields[f, i, j] + w01 * fields[f, i, j + 1]
                     + w10 * fields[f, i + 1, j] + w11 * fields[f, i + 1, j + 1])
            out[f, k] = np.float32(value)

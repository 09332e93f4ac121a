"""The compiled distance-grid lookup gives map_coordinates' values bit for bit (the scripted
cannulations depend on the physics' rounding), inside the grid, on its edges and beyond."""

import numpy as np
from scipy import ndimage

from lumenforce.sim.distance_grid import phantom_grid
from lumenforce.sim.phantom_library import get_phantom


def test_query_equals_map_coordinates_everywhere():
    grid = phantom_grid(get_phantom("aortic-arch"))
    height, width = grid.sd.shape
    rng = np.random.default_rng(0)
    low = grid.origin_mm - 5.0
    high = grid.origin_mm + np.array([width, height]) * grid.step_mm + 5.0
    points = rng.uniform(low, high, (5000, 2))
    cells = np.array([[0, 0], [width - 1, height - 1], [width - 1, 0], [0, height - 1],
                      [width - 1.0000001, 3], [3, height - 1], [-1, -1], [width + 3, height + 3],
                      [2.5, 2.5], [width - 1.5, height - 1.5]])
    points[:len(cells)] = grid.origin_mm + cells * grid.step_mm
    sd, normals, hessian = grid.query(points)
    p = (points - grid.origin_mm) / grid.step_mm
    coords = np.vstack([p[:, 1], p[:, 0]])

    def at(field):
        return ndimage.map_coordinates(field, coords, order=1, mode="nearest")

    np.testing.assert_array_equal(sd, at(grid.sd))
    np.testing.assert_array_equal(hessian[:, 0, 0], at(grid.hxx))
    np.testing.assert_array_equal(hessian[:, 0, 1], at(grid.hxy))
    np.testing.assert_array_equal(hessian[:, 1, 0], at(grid.hxy))
    np.testing.assert_array_equal(hessian[:, 1, 1], at(grid.hyy))
    gx, gy = at(grid.gx), at(grid.gy)
    norm = np.maximum(np.hypot(gx, gy), 1e-9)
    np.testing.assert_array_equal(normals, np.column_stack([gx / norm, gy / norm]))
    np.testing.assert_array_equal(sd, grid.distance(points))  # query and distance agree

"""`sar_viz.grids.bilinear` against SciPy's `RegularGridInterpolator` (method "linear").

SciPy indexes values as (x, y) where the maps' layers are (y, x) (image layout), and it
extrapolates outside the grid where `bilinear` clamps: the reference is therefore evaluated on
the transposed values at the points clipped to the grid's box.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from sar_viz.grids import bilinear

TOL = 1e-12


def _reference(xs: np.ndarray, ys: np.ndarray, values: np.ndarray, xy: np.ndarray) -> np.ndarray:
    rgi = RegularGridInterpolator((xs, ys), values.T, method="linear")
    clipped = np.column_stack([np.clip(xy[:, 0], xs[0], xs[-1]), np.clip(xy[:, 1], ys[0], ys[-1])])
    out: np.ndarray = rgi(clipped)
    return out


GRIDS = [
    # (x0, x1, nx, y0, y1, ny): square, non-square, offset and the smallest grids
    (0.0, 20.0, 41, 0.0, 20.0, 41),
    (0.0, 100.0, 100, 0.0, 60.0, 37),
    (-3.5, 4.0, 7, 10.0, 22.0, 13),
    (0.0, 1.0, 2, 0.0, 1.0, 2),
    (5.0, 6.0, 2, -2.0, 2.0, 9),
]


@pytest.fixture(params=GRIDS, ids=lambda g: f"{g[2]}x{g[5]}")
def grid(request: pytest.FixtureRequest) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x0, x1, nx, y0, y1, ny = request.param
    rng = np.random.default_rng(nx * 1000 + ny)
    xs, ys = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    return xs, ys, rng.normal(size=(ny, nx))


def test_inside_points_match_scipy(grid):
    xs, ys, values = grid
    rng = np.random.default_rng(1)
    xy = np.column_stack([rng.uniform(xs[0], xs[-1], 500), rng.uniform(ys[0], ys[-1], 500)])
    np.testing.assert_allclose(bilinear(xs, ys, values, xy), _reference(xs, ys, values, xy),
                               rtol=TOL, atol=TOL)


def test_grid_nodes_take_the_node_values(grid):
    xs, ys, values = grid
    gx, gy = np.meshgrid(xs, ys)
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    got = bilinear(xs, ys, values, xy)
    np.testing.assert_allclose(got, values.ravel(), rtol=TOL, atol=TOL)
    np.testing.assert_allclose(got, _reference(xs, ys, values, xy), rtol=TOL, atol=TOL)


def test_edges_and_corners_match_scipy(grid):
    xs, ys, values = grid
    rng = np.random.default_rng(2)
    tx, ty = rng.uniform(xs[0], xs[-1], 50), rng.uniform(ys[0], ys[-1], 50)
    edges = [np.column_stack([np.full(50, xs[0]), ty]), np.column_stack([np.full(50, xs[-1]), ty]),
             np.column_stack([tx, np.full(50, ys[0])]), np.column_stack([tx, np.full(50, ys[-1])]),
             np.array([[xs[0], ys[0]], [xs[-1], ys[0]], [xs[0], ys[-1]], [xs[-1], ys[-1]]])]
    for xy in edges:
        np.testing.assert_allclose(bilinear(xs, ys, values, xy), _reference(xs, ys, values, xy),
                                   rtol=TOL, atol=TOL)
    # the far corner is the last node's value, not a blend with its neighbours
    far = bilinear(xs, ys, values, np.array([[xs[-1], ys[-1]]]))
    np.testing.assert_allclose(far, [values[-1, -1]], rtol=TOL, atol=TOL)


def test_outside_points_are_clamped_to_the_nearest_edge(grid):
    xs, ys, values = grid
    rng = np.random.default_rng(3)
    wx, wy = xs[-1] - xs[0], ys[-1] - ys[0]
    xy = np.column_stack([rng.uniform(xs[0] - wx, xs[-1] + wx, 400),
                          rng.uniform(ys[0] - wy, ys[-1] + wy, 400)])
    outside = ((xy[:, 0] < xs[0]) | (xy[:, 0] > xs[-1]) | (xy[:, 1] < ys[0])
               | (xy[:, 1] > ys[-1]))
    assert outside.sum() > 100
    got = bilinear(xs, ys, values, xy)
    np.testing.assert_allclose(got, _reference(xs, ys, values, xy), rtol=TOL, atol=TOL)
    assert got.min() >= values.min() - TOL and got.max() <= values.max() + TOL  # no extrapolation


def test_a_plane_is_reproduced_exactly_inside():
    """Bilinear interpolation is exact on a function linear in x and y (independent of SciPy)."""
    xs, ys = np.linspace(-1.0, 3.0, 9), np.linspace(2.0, 5.0, 4)
    gx, gy = np.meshgrid(xs, ys)
    values = 0.7 * gx - 1.3 * gy + 0.25
    xy = np.random.default_rng(4).uniform([-1.0, 2.0], [3.0, 5.0], (300, 2))
    np.testing.assert_allclose(bilinear(xs, ys, values, xy), 0.7 * xy[:, 0] - 1.3 * xy[:, 1] + 0.25,
                               rtol=1e-12, atol=1e-12)

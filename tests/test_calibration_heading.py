"""The heading refinement's parabola through the lowest points of an energy grid."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.stages.calibrate import _quadratic_min


@settings(max_examples=50)
@given(st.floats(-0.25, 0.25), st.floats(0.1, 10.0), st.floats(-1.0, 1.0))
def test_quadratic_min_finds_the_vertex_of_a_parabola(vertex, curvature, offset):
    h = np.deg2rad(np.arange(-16.0, 16.001, 4.0))
    E = curvature * (h - vertex) ** 2 + offset
    assert abs(_quadratic_min(h, E) - vertex) < 1e-9


def test_quadratic_min_stays_on_the_grid_where_the_fit_cannot_be_trusted():
    h = np.deg2rad(np.arange(-16.0, 16.001, 4.0))
    # concave around the minimum (the minimum at the edge): the grid point itself
    E = -(h**2)
    assert _quadratic_min(h, E) in (h[0], h[-1])
    # a noisy curve: the vertex stays within the two neighbours each side of the grid minimum
    rng = np.random.default_rng(0)
    for _ in range(20):
        E = (h - 0.05) ** 2 + 0.002 * rng.normal(size=h.size)
        v = _quadratic_min(h, E)
        k = int(np.argmin(E))
        assert h[max(k - 2, 0)] <= v <= h[min(k + 2, h.size - 1)]

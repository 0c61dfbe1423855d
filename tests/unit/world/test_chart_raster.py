"""The chart's polygon rasteriser (world/chart.py) marks the same cells as matplotlib's
Path.contains_points, which the product used before it dropped matplotlib - points on edges
and vertices included, so every shipped scene's chart stays bit for bit the same."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from asv_autonomy.scenario import SHIPPED_SCENES, load_scenario
from asv_autonomy.world.chart import _rasterise

mpl_path = pytest.importorskip("matplotlib.path")


def reference(polygon, east, north):
    ee, nn = np.meshgrid(east, north)
    pts = np.column_stack([ee.ravel(), nn.ravel()])
    return mpl_path.Path(np.asarray(polygon, dtype=float)).contains_points(pts).reshape(ee.shape)


# vertices on a quarter-metre lattice: many lie exactly on grid points, rows and columns
lattice = st.lists(st.tuples(st.integers(-24, 24), st.integers(-24, 24)), min_size=3, max_size=10).map(
    lambda vs: [(0.25 * e, 0.25 * n) for e, n in vs])
anywhere = st.lists(st.tuples(st.floats(-6, 6), st.floats(-6, 6)), min_size=3, max_size=10)


@settings(max_examples=300, deadline=None)
@given(st.one_of(lattice, anywhere), st.sampled_from([0.25, 0.5]))
def test_same_cells_as_matplotlib_on_any_polygon(polygon, step):
    east = np.arange(-6.0, 6.0, step) + 0.25
    north = np.arange(-6.0, 6.0, step)
    assert np.array_equal(_rasterise(tuple(polygon), east, north), reference(polygon, east, north))


def test_fewer_than_three_vertices_cover_nothing():
    east = north = np.arange(-2.0, 2.0, 0.5)
    assert not _rasterise(((0.0, 0.0), (1.0, 1.0)), east, north).any()


def test_the_shipped_scenes_rasterise_as_before():
    for name in SHIPPED_SCENES:
        chart = load_scenario(name).chart
        b, r = chart.bounds, chart.resolution_m
        east = b.east_min_m + (np.arange(chart.land.shape[1]) + 0.5) * r
        north = b.north_min_m + (np.arange(chart.land.shape[0]) + 0.5) * r
        land = np.zeros_like(chart.land)
        for poly in chart.land_polygons:
            land |= reference(poly.vertices_enu_m, east, north)
        assert np.array_equal(chart.land, land), name
        assert chart.land.any()

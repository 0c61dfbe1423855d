"""Risk layers + compiled kernels agree with a plain evaluation through the BBN table."""


import numpy as np
import pytest

from asv_autonomy.risk.layers import N_HEADING_BINS
from asv_autonomy.risk.map import evaluate, risk_map
from asv_autonomy.risk.model import load_risk_model
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.tracks import cpa


@pytest.fixture(scope="module")
def risk():
    return load_risk_model()


@pytest.fixture(scope="module")
def harbour():
    return load_scenario("harbour")


def _reference(risk, snap, e, n, t, ve, vn):
    """Evidence computed with numpy + bbn.discretise, probabilities via bbn.lookup."""
    bbn, ev, chart = risk.bbn, risk.evidence, snap.chart
    shore = bbn.discretise("DistanceToShore", chart.shore_distance_at(e, n))
    depth = bbn.discretise("Depth", chart.depth_at(e, n) - chart.draught_m)
    dmin = np.full(e.shape, np.inf)
    on_course = np.zeros(e.shape, bool)
    for tg in snap.targets:
        te, tn = tg.position_at(t)
        tve, tvn = tg.velocity_mps
        tc, _ = cpa(te - e, tn - n, tve - ve, tvn - vn)
        tcc = np.minimum(tc, ev.tcpa_horizon_s)
        d = np.hypot(te - e + (tve - ve) * tcc, tn - n + (tvn - vn) * tcc)
        on_course |= (tc <= ev.tcpa_horizon_s) & (d < ev.collision_course_dcpa_m)
        dmin = np.minimum(dmin, d)
    dcpa = bbn.discretise("DCPA", np.where(np.isfinite(dmin), dmin, 1e18))
    cc = bbn.discretise("TargetOnCollisionCourse", on_course)
    layers = risk.static_layers(chart)
    psi = np.mod(np.arctan2(ve, vn), 2 * np.pi)
    kb = np.floor(psi / (2 * np.pi / N_HEADING_BINS) + 0.5).astype(int) % N_HEADING_BINS
    row, col, _ = chart.index(e, n)
    gc = layers.grounding_state[kb, row, col]
    p = bbn.lookup(shore, depth, dcpa, cc, gc)
    return p[:, 0], p[:, 1]


def test_compiled_kernel_equals_reference_evaluation(risk, harbour):
    rng = np.random.default_rng(4)
    snap = harbour.snapshot(5.0)
    n = 4000
    e = rng.uniform(0, 160, n)
    nn = rng.uniform(0, 160, n)
    t = rng.uniform(0, 80, n)
    hd = rng.uniform(0, 2 * np.pi, n)
    ve, vn = 2.0 * np.sin(hd), 2.0 * np.cos(hd)
    pc, pg = evaluate(risk, snap, e, nn, t, ve, vn)
    rc, rg = _reference(risk, snap, e, nn, t, ve, vn)
    assert np.allclose(pc, rc, atol=1e-12) and np.allclose(pg, rg, atol=1e-12)


def test_land_and_shoal_raise_grounding_and_target_raises_collision(risk, harbour):
    snap = harbour.snapshot(0.0)
    grid = risk_map(snap, risk, resolution_m=2.0)
    ee, nn = np.meshgrid(grid.east_m, grid.north_m)
    near_land = snap.chart.shore_distance_at(ee, nn) < 3
    open_water = snap.chart.shore_distance_at(ee, nn) > 30
    assert grid.p_grounding[near_land & ~snap.chart.is_land(ee, nn)].mean() > 10 * grid.p_grounding[open_water].mean()
    assert np.all(grid.hazard >= grid.p_collision) and np.all(grid.hazard <= 2.0)
    # without the target, collision probability collapses everywhere
    calm = risk_map(snap.with_targets(()), risk, resolution_m=2.0)
    assert calm.p_collision.max() < 1e-3 < grid.p_collision.max()


def test_risk_follows_the_target_in_time(risk, harbour):
    """Arrival-time indexing: the same point is risky when the target will be there, not before."""
    snap = harbour.snapshot(0.0)
    tg = snap.targets[0]
    ve_t, vn_t = tg.velocity_mps
    # a point on the target's track 30 s ahead; own ship crossing it from west to east
    pe, pn = tg.position_at(30.0)
    e = np.array([pe, pe])
    n = np.array([pn, pn])
    t = np.array([30.0, 0.0])            # arriving with the target vs 30 s early
    pc, _ = evaluate(risk, snap, e, n, t, np.array([2.0, 2.0]), np.array([0.0, 0.0]))
    assert pc[0] > 0.3 and pc[0] > 5 * pc[1]


def test_risk_map_heading_modes(risk, harbour):
    snap = harbour.snapshot(0.0)
    g = risk_map(snap, risk, resolution_m=4.0, heading_mode="goal")
    w = risk_map(snap, risk, resolution_m=4.0, heading_mode="worst")
    assert np.all(w.p_grounding >= g.p_grounding - 1e-12)
    with pytest.raises(ValueError):
        risk_map(snap, risk, heading_mode="sideways")

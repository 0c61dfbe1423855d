"""Track store: fusion by id, radar<->AIS association, expiry, keep-latest, CPA."""

import math
import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.track_store import TrackStore, TrackStoreConfig

EAST = math.pi / 2


@pytest.mark.parametrize("filtered", [False, True])
def test_ais_and_radar_fuse_within_gate(filtered):
    s = TrackStore(TrackStoreConfig(gate_m=30, gate_speed_mps=2, filter=filtered))
    assert s.update_ais(257000001, 100, 0, 3.0, EAST, 0.0, length_m=40, beam_m=8) == "new"
    assert s.update_radar("r1", 110, 5, 3.2, EAST, 1.0) == "new"
    assert s.association() == {"r1": 257000001}
    (t,) = s.targets(1.0)
    assert t.track_id == "ais:257000001" and t.source == "fused"
    assert t.stamp_s == 1.0                               # as of the newer report (radar)
    if filtered:
        # between the AIS report carried to t = 1 s (103, 0) and the radar plot (110, 5), nearer
        # the radar's (1 m against AIS's 2 m, grown by its velocity noise over the second)
        assert 106.5 < t.east_m < 110 and 2.5 < t.north_m < 5
    else:
        assert (t.east_m, t.north_m) == (110, 5)          # the newer kinematics win
    assert t.length_m == 40                               # identity/hull from AIS
    # far radar track stays a separate target
    s.update_radar("r2", 400, 400, 1.0, 0.0, 1.0)
    assert [x.track_id for x in s.targets(1.0)] == ["ais:257000001", "radar:r2"]


def test_no_association_outside_gate_or_with_different_velocity():
    s = TrackStore(TrackStoreConfig(gate_m=30, gate_speed_mps=2))
    s.update_ais(1, 0, 0, 3.0, EAST, 0.0)
    s.update_radar("far", 50, 0, 3.0, EAST, 0.0)
    s.update_radar("opposite", 5, 0, 3.0, -EAST, 0.0)
    assert s.association() == {}
    assert len(s.targets(0.0)) == 3


def test_association_uses_prediction_to_the_same_time():
    s = TrackStore(TrackStoreConfig(gate_m=10))
    s.update_ais(7, 0, 0, 5.0, 0.0, 0.0)                 # heading north at 5 m/s
    s.update_radar("r", 0, 50, 5.0, 0.0, 10.0)           # where it should be after 10 s
    assert s.association() == {"r": 7}


def test_association_released_with_hysteresis():
    s = TrackStore(TrackStoreConfig(gate_m=10, release_factor=2))
    s.update_ais(7, 0, 0, 0.0, 0.0, 0.0)
    s.update_radar("r", 5, 0, 0.0, 0.0, 0.0)
    s.update_radar("r", 15, 0, 0.0, 0.0, 1.0)            # beyond gate, inside 2x: kept
    assert s.association() == {"r": 7}
    v = s.structure_version
    s.update_radar("r", 40, 0, 0.0, 0.0, 2.0)            # beyond 2x: split
    assert s.association() == {}
    assert s.structure_version > v


def test_expiry_is_per_source_and_configurable():
    s = TrackStore(TrackStoreConfig(ais_timeout_s=30, radar_timeout_s=5))
    s.update_ais(1, 0, 0, 1, 0, 0.0)
    s.update_radar("r", 500, 0, 1, 0, 0.0)
    assert len(s.targets(4.0)) == 2
    assert [t.track_id for t in s.targets(6.0)] == ["ais:1"]   # filtered even before expire()
    assert s.expire(6.0) == ["radar:r"]
    assert s.expire(31.0) == ["ais:1"]
    assert s.targets(31.0) == ()


def test_keep_latest_ignores_out_of_order_updates():
    s = TrackStore()
    s.update_ais(1, 0, 0, 1, 0, 10.0)
    assert s.update_ais(1, 99, 99, 1, 0, 5.0) == "stale"
    assert s.targets()[0].east_m == 0


def test_static_data_before_position_sets_hull_size():
    s = TrackStore()
    s.update_ais_static(5, length_m=120, beam_m=20, name="BIG")
    s.update_ais(5, 0, 0, 1, 0, 0.0)
    t = s.targets()[0]
    assert (t.length_m, t.beam_m) == (120, 20)
    s.update_ais_static(5, length_m=150)
    assert s.targets()[0].length_m == 150


def test_bounded_number_of_tracks():
    s = TrackStore(TrackStoreConfig(max_tracks=10))
    for i in range(50):
        s.update_radar(f"r{i}", i * 1000, 0, 0, 0, 0.0)
    assert len(s) == 10 and s.dropped_full == 40


def test_burst_from_threads_keeps_one_entry_per_id():
    s = TrackStore()

    def pump(k):
        for i in range(2000):
            s.update_ais(100 + (i % 20), float(i), float(k), 2.0, 0.0, float(i))

    ths = [threading.Thread(target=pump, args=(k,)) for k in range(4)]
    [t.start() for t in ths]
    [t.join() for t in ths]
    ts = s.targets()
    assert len(ts) == 20
    assert all(t.stamp_s >= 1980 for t in ts)


def test_encounters_head_on():
    s = TrackStore()
    s.update_ais(1, 0, 200, 5.0, math.pi, 0.0)           # coming south at 5 m/s
    s.update_radar("r", 100, 0, 0.0, 0.0, 0.0)           # stationary, abeam
    own = OwnShipState(0, 0, 0.0, 5.0, None, 0.0)        # going north at 5 m/s
    enc = s.encounters(own, 0.0)
    assert enc[0].track_id == "ais:1"
    assert enc[0].tcpa_s == pytest.approx(20.0)
    assert enc[0].dcpa_m == pytest.approx(0.0, abs=1e-9)
    assert enc[0].range_m == pytest.approx(200.0)
    assert enc[1].dcpa_m == pytest.approx(100.0)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["a", "r"]), st.integers(0, 5), st.floats(-1e3, 1e3),
                          st.floats(-1e3, 1e3), st.floats(0, 20), st.floats(0, 100)), max_size=40))
def test_fusion_invariants(updates):
    s = TrackStore(TrackStoreConfig(gate_m=50))
    for kind, i, e, n, v, t in updates:
        if kind == "a":
            s.update_ais(i, e, n, v, 0.0, t)
        else:
            s.update_radar(str(i), e, n, v, 0.0, t)
    assoc = s.association()
    assert len(set(assoc.values())) == len(assoc)        # one radar per AIS target
    ids = [t.track_id for t in s.targets()]
    assert len(ids) == len(set(ids)) == len(s)


def _sail(store, kind, key, e, n, course_deg, t, speed=2.0):
    upd = store.update_radar if kind == "radar" else store.update_ais
    upd(key, e, n, speed, math.radians(course_deg), t)


def test_a_target_that_turns_gets_the_manoeuvre_berth_for_the_window_then_loses_it():
    import random
    rnd = random.Random(3)
    store = TrackStore(TrackStoreConfig(manoeuvre_window_s=30.0, manoeuvre_course_change_deg=30.0,
                                        manoeuvre_berth_m=3.0))
    for k in range(30):                       # south-bound, radar course noise of +-8 degrees
        _sail(store, "radar", "r1", 0.0, 100.0 - 2.0 * k, 180.0 + rnd.uniform(-8, 8), float(k))
    (tg,) = store.targets(29.0)
    assert tg.berth_extra_m == 0.0 and store.manoeuvring(29.0) == []
    assert tg.domain_radius_m(5.0) == pytest.approx(tg.radius_m + 5.0)
    for k in range(30, 36):                   # the turn: west in five steps
        _sail(store, "radar", "r1", -2.0 * (k - 30), 40.0, 180.0 + 18.0 * (k - 30), float(k))
    (tg,) = store.targets(35.0)
    assert tg.berth_extra_m == 3.0 and store.manoeuvring(35.0) == ["radar:r1"]
    assert tg.domain_radius_m(5.0) == pytest.approx(tg.radius_m + 8.0)
    for k in range(36, 70):                   # steady on the new course: the berth goes after the window
        _sail(store, "radar", "r1", -2.0 * (k - 30), 40.0, 270.0, float(k))
        if k < 60:
            assert store.targets(float(k))[0].berth_extra_m == 3.0
    assert store.targets(69.0)[0].berth_extra_m == 0.0


def test_manoeuvre_berth_ignores_a_drifting_target_and_can_be_turned_off():
    store = TrackStore()
    for k, c in enumerate((0.0, 90.0, 200.0, 310.0)):     # 0.2 m/s: its course is noise
        _sail(store, "ais", 257000001, 0.0, 0.0, c, float(k), speed=0.2)
    assert store.targets(3.0)[0].berth_extra_m == 0.0
    off = TrackStore(TrackStoreConfig(manoeuvre_berth_m=0.0))
    for k, c in enumerate((0.0, 90.0)):
        _sail(off, "ais", 257000001, 0.0, 0.0, c, float(k))
    assert off.targets(1.0)[0].berth_extra_m == 0.0


def test_a_fused_target_gets_the_berth_when_either_sensor_sees_the_turn():
    store = TrackStore()
    _sail(store, "ais", 257000001, 0.0, 100.0, 180.0, 0.0)        # AIS: one report, before the turn
    for k, c in enumerate((180.0, 200.0, 230.0, 260.0)):          # radar sees it turn
        _sail(store, "radar", "r1", 0.5, 100.0 - k, c, 0.5 + k, speed=2.0)
        if k == 0:
            assert store.association() == {"r1": 257000001}
    (tg,) = store.targets(3.5)
    assert tg.source == "fused" and tg.berth_extra_m == 3.0


def test_the_planner_keeps_the_berth_from_a_manoeuvring_target():
    """The berth is part of the hard domain the planner and the exact checks use."""
    from dataclasses import replace

    from asv_autonomy.risk.layers import traffic_arrays
    from asv_autonomy.world.tracks import TargetState
    t = TargetState("x", 0.0, 0.0, 2.0, 0.0, 0.0, length_m=8.0, beam_m=3.0)
    plain, turned = traffic_arrays([t, replace(t, berth_extra_m=3.0)], 5.0)[:, 5]
    assert turned == pytest.approx(plain + 3.0)


# --------------------------------------------------------------------------- relevance and bounds
import numpy as np  # noqa: E402
from asv_autonomy.world.chart import Bounds  # noqa: E402

from asv_autonomy.world.tracks import RelevanceConfig, worst_case_gap_m  # noqa: E402


def _store(**rel):
    return TrackStore(TrackStoreConfig(relevance=RelevanceConfig(**rel), filter=False))


def test_relevance_keeps_what_can_come_close_and_drops_the_rest():
    s = _store(horizon_s=100.0, reach_m=200.0)
    own = OwnShipState(0.0, 0.0, 0.0, 2.0, 0.0, 0.0)          # 2 m/s north
    s.update_ais(244000001, 500.0, 0.0, 0.0, 0.0, 0.0)        # moored 500 m east: 500 - 2*100 = 300 > 200
    s.update_ais(244000002, 350.0, 0.0, 0.0, 0.0, 0.0)        # moored 350 m east: 150 <= 200
    s.update_ais(244000003, 3000.0, 0.0, 10.0, math.pi * 1.5, 0.0)   # 3 km, 10 m/s westward: 3000 - 1200 = 1800
    s.update_ais(244000004, 0.0, 2000.0, 20.0, math.pi, 0.0)         # 2 km ahead, 20 m/s at us: -200
    s.update_ais(970000001, 50_000.0, 0.0, 0.0, 0.0, 0.0, sar="ais_sart")   # a SART, far: always
    ids = {t.track_id for t in s.relevant_targets(own, 0.0)}
    assert ids == {"ais:244000002", "ais:244000004", "ais:970000001"}
    assert s.relevance_stats["relevant"] == 3 and s.relevance_stats["held"] == 5
    assert s.relevance_stats["sar"] == ["ais:970000001"]
    # the planning area: the moored vessel at 350 m is 300 m from a 50 m box round the own ship
    area = Bounds(-50.0, 50.0, -50.0, 50.0)
    ids = {t.track_id for t in s.relevant_targets(own, 0.0, area)}
    assert ids == {"ais:244000004", "ais:970000001"}
    assert not s.matters("ais:244000001") and s.matters("ais:244000004") and s.matters("ais:970000001")
    assert {t.track_id for t in _store(enabled=False).targets()} == set()


def test_relevance_gate_never_drops_a_target_on_a_close_cpa():
    """Property: any target whose constant-velocity track comes within reach_m of the own ship's
    within the horizon passes the gate (the gate is a worst case of range and closing speed)."""
    rng = np.random.default_rng(0)
    rc = RelevanceConfig(horizon_s=120.0, reach_m=150.0, max_targets=10_000)
    s = TrackStore(TrackStoreConfig(relevance=rc, filter=False, max_tracks=10_000))
    own = OwnShipState(0.0, 0.0, 0.3, 3.0, 0.3, 0.0)
    close = set()
    for i in range(2000):
        e, n = rng.uniform(-4000, 4000, 2)
        v, c = rng.uniform(0, 15), rng.uniform(0, 2 * math.pi)
        mmsi = 244000000 + i
        s.update_ais(mmsi, e, n, v, c, 0.0)
        t = np.linspace(0, rc.horizon_s, 241)
        d = np.hypot(e + v * np.sin(c) * t - own.velocity_mps[0] * t, n + v * np.cos(c) * t - own.velocity_mps[1] * t)
        if d.min() <= rc.reach_m:
            close.add(f"ais:{mmsi}")
    got = {t.track_id for t in s.relevant_targets(own, 0.0)}
    assert close and close <= got
    assert len(got) < 2000 / 2                                          # and it does drop the far ones


def test_relevance_cap_ranks_sar_first_then_closest_approach():
    s = _store(horizon_s=100.0, reach_m=500.0, max_targets=3)
    own = OwnShipState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for i, d in enumerate((100.0, 200.0, 300.0, 400.0)):
        s.update_ais(244000010 + i, d, 0.0, 0.0, 0.0, 0.0)
    s.update_ais(972000001, 450.0, 0.0, 0.0, 0.0, 0.0, sar="mob")
    ids = [t.track_id for t in s.relevant_targets(own, 0.0)]
    assert set(ids) == {"ais:972000001", "ais:244000010", "ais:244000011"}
    assert s.relevance_stats["over_cap"] == 2


def test_eviction_drops_the_least_recently_heard_but_never_a_sar_device():
    s = TrackStore(TrackStoreConfig(max_tracks=3, filter=False))
    s.update_ais(974000001, 0, 0, 0, 0, 0.0, sar="epirb")
    s.update_ais(244000001, 0, 0, 0, 0, 1.0)
    s.update_ais(244000002, 0, 0, 0, 0, 2.0)
    s.update_ais(244000001, 0, 0, 0, 0, 3.0)               # heard again: now 244000002 is the oldest
    assert s.update_ais(244000003, 0, 0, 0, 0, 4.0) == "new"
    assert {t.mmsi for t in s.targets()} == {974000001, 244000001, 244000003} and s.evicted == 1
    full = TrackStore(TrackStoreConfig(max_tracks=1, filter=False))
    full.update_ais(970000001, 0, 0, 0, 0, 0.0, sar="ais_sart")
    assert full.update_ais(244000001, 0, 0, 0, 0, 1.0) == "full" and len(full) == 1


def test_worst_case_gap():
    assert worst_case_gap_m(300.0, 400.0, 1.0, 2.0, 100.0) == pytest.approx(200.0)

"""The monitor for the person on watch, without a network: the data's clock, one target per ship,
CPA/TCPA and the other alarms, what a client is sent (trail deltas, the previous plan once, the
risk map coarsened for a slow link) and the per-client link shaper."""

from __future__ import annotations

import base64
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_autonomy.geo import point_segment_distance
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.monitor.alarms import AlarmBook, AlarmLimits, target_danger
from asv_autonomy.monitor.clock import DataClock
from asv_autonomy.monitor.link import LinkShaper, profile, risk_level
from asv_autonomy.monitor.state import MonitorState, coarsen_codes, quantise_log
from asv_autonomy.monitor.synthetic import SyntheticVessel
from asv_autonomy.scenario import load_scenario
from test_monitor_state import Clock, feed

VID = "asv1"


@pytest.fixture(scope="module")
def harbour():
    return load_scenario("harbour")


def put(state, msg):
    key = {"asv.ais_track/v1": lambda m: keys.ais_track(VID, m.mmsi),
           "asv.radar_track/v1": lambda m: keys.radar_track(VID, m.track_id),
           "asv.ownship_state/v1": lambda m: keys.ownship_state(VID),
           "asv.status/v1": lambda m: keys.status(VID)}[msg.schema](msg)
    state.ingest(key, wire.encode(msg), wire.zenoh_encoding(msg.schema))


def live(state):
    return state.snapshot()["live"]["vessels"][VID]


# --------------------------------------------------------------------------- the data's clock
def test_data_clock_learns_a_speed_up_and_snaps_a_real_boat_to_one():
    c = DataClock()
    assert not c.known and c.now(100.0) == 100.0           # nothing heard: the monitor's own clock
    for k in range(40):                                    # a demo at --speedup 2, 5 Hz, 50 ms jitter
        arrival = 1000.0 + 0.2 * k + (0.05 if k % 3 else 0.0)
        c.observe(arrival, 5000.0 + 0.4 * k)
    assert c.rate == 2.0
    # the offset comes from the quickest arrivals: the data is never made to look older
    assert c.now(1000.0 + 0.2 * 39) == pytest.approx(5000.0 + 0.4 * 39, abs=0.01)
    assert c.now(1010.0) == pytest.approx(5000.0 + 0.4 * 39 + 2.0 * (1010.0 - 1000.0 - 0.2 * 39), abs=0.02)
    real = DataClock()
    for k in range(40):
        real.observe(2000.0 + 0.1 * k, 7000.0 + 0.1 * k * 1.01)   # 1 % off: a clock, not a speed-up
    assert real.rate == 1.0
    # a clock that steps (a restarted simulator) is learnt again, not averaged into the old one
    real.observe(2004.1, 100.0)
    assert real.resets == 1 and real.now(2004.1) == pytest.approx(100.0)
    # a burst of old and new stamps (a test publishing t = 2, 6, 9, 12 s at once) is no speed-up
    burst = DataClock()
    for k, (a, s) in enumerate([(0.0, 2.0), (0.01, 6.0), (0.02, 9.0), (0.03, 12.0)] * 3):
        burst.observe(a + 1.5 * (k // 4), s + 1.5 * (k // 4))
    assert burst.rate == 1.0


def test_ages_are_on_the_data_clock_in_a_speed_up(harbour):
    sv = SyntheticVessel(harbour)
    clock = Clock(0.0)
    state = MonitorState(scenario=harbour, clock=clock)
    for k in range(30):              # the simulation runs twice as fast as the monitor's clock
        clock.t = 50.0 + 0.25 * k
        put(state, sv.ownship(0.5 * k))
    clock.t += 2.0                   # 2 s with nothing heard: 4 s of data time
    v = live(state)
    assert v["rate"] == 2.0
    assert v["ownship"]["age_s"] == pytest.approx(4.0, abs=0.1)
    assert state.snapshot()["live"]["clock"]["rate"] == 2.0


# --------------------------------------------------------------------------- one picture per ship
def _ais(t_s, mmsi, e, n, course_deg, speed, harbour, **kw):
    lat, lon = harbour.datum.to_wgs84(e, n)
    return wire.AisTrackMsg(VID, t_s, mmsi, lat, lon, course_deg, speed, **kw)


def _radar(t_s, rid, e, n, course_deg, speed, harbour):
    lat, lon = harbour.datum.to_wgs84(e, n)
    return wire.RadarTrackMsg(VID, t_s, rid, lat, lon, course_deg, speed)


def test_ais_and_radar_of_one_ship_are_one_target_with_both_sources(harbour):
    sv = SyntheticVessel(harbour)
    clock = Clock(sv.t0_utc_s)
    state = MonitorState(scenario=harbour, clock=clock)
    t0 = sv.t0_utc_s
    put(state, sv.ownship(0.0))
    put(state, _ais(t0, 259000001, 100.0, 100.0, 225.0, 3.0, harbour, name="HEAD-ON", length_m=20.0, beam_m=6.0))
    put(state, _radar(t0, "R001", 102.0, 99.0, 224.0, 3.1, harbour))      # the same ship on radar
    put(state, _radar(t0, "R009", 20.0, 140.0, 90.0, 1.0, harbour))       # a ship without AIS
    targets = {t["key"]: t for t in live(state)["targets"]}
    assert set(targets) == {"ais:259000001", "radar:R009"}
    fused = targets["ais:259000001"]
    assert fused["sources"] == ["ais", "radar"] and fused["radar_id"] == "R001" and fused["name"] == "HEAD-ON"
    assert fused["length_m"] == 20.0 and set(fused["ages"]) == {"ais", "radar"}
    assert targets["radar:R009"]["kind"] == "radar" and targets["radar:R009"]["sources"] == ["radar"]
    # the radar track leaves the AIS target's gate: two targets again
    put(state, _radar(t0 + 1.0, "R001", 160.0, 40.0, 224.0, 3.1, harbour))
    assert {t["key"] for t in live(state)["targets"]} == {"ais:259000001", "radar:R001", "radar:R009"}


def test_range_bearing_and_cpa_of_a_target_at_the_own_ships_fix(harbour):
    sv = SyntheticVessel(harbour, route_enu_m=[(20.0, 20.0), (20.0, 150.0)])
    clock = Clock(sv.t0_utc_s)
    state = MonitorState(scenario=harbour, clock=clock)
    own = sv.ownship(0.0)                                  # at (20, 20), 2 m/s north
    put(state, own)
    # a target 100 m east, 50 m north, heading west at 2 m/s: it reaches the own ship's track at
    # t = 50 s, 100 m north of the start; the own ship is there then too
    put(state, _ais(own.stamp_utc_s, 257000009, 120.0, 120.0, 270.0, 2.0, harbour))
    (t,) = live(state)["targets"]
    assert t["range_m"] == pytest.approx(math.hypot(100.0, 100.0), abs=0.2)
    assert t["bearing_deg"] == pytest.approx(45.0, abs=0.2)
    assert t["cpa"]["tcpa_s"] == pytest.approx(50.0, abs=0.3) and t["cpa"]["dcpa_m"] == pytest.approx(0.0, abs=0.3)
    assert t["danger"] == "alarm"
    (a,) = [a for a in live(state)["alarms"] if a["id"] == "cpa:ais:257000009"]
    assert a["level"] == "alarm" and a["target"] == "ais:257000009" and "DANGEROUS" in a["text"]


@settings(max_examples=60, deadline=None)
@given(rng=st.floats(1.0, 500.0), tcpa=st.one_of(st.none(), st.floats(0.0, 1000.0)), dcpa=st.floats(0.0, 500.0),
       domain=st.floats(5.0, 40.0))
def test_target_danger_levels_follow_the_limits(rng, tcpa, dcpa, domain):
    lim = AlarmLimits()
    lvl = target_danger(rng, tcpa, dcpa, domain, lim)
    if rng < domain:
        assert lvl == "alarm"                  # inside the domain now, whatever comes
    elif tcpa is None or not 0 < tcpa <= lim.tcpa_s:
        assert lvl is None
    else:
        assert lvl == ("alarm" if dcpa < domain else "warning" if dcpa < 2 * domain else None)
    # an absolute CPA limit replaces the domain
    fixed = AlarmLimits(cpa_m=50.0)
    assert target_danger(60.0, 30.0, 40.0, domain, fixed) == "alarm"


def test_alarm_limits_are_checked():
    for bad in ({"tcpa_s": 0}, {"warn_factor": 0.5}, {"cpa_m": -1.0}, {"own_stale_s": float("nan")}):
        with pytest.raises(ValueError):
            AlarmLimits(**bad)


def test_an_alarm_keeps_its_time_until_it_clears_and_escalation_raises_it_again():
    book = AlarmBook()
    a = book.stamp([{"id": "cpa:x", "level": "warning", "text": ""}], 10.0)
    assert a[0]["since_utc_s"] == 10.0
    assert book.stamp([{"id": "cpa:x", "level": "warning", "text": "new text"}], 12.0)[0]["since_utc_s"] == 10.0
    assert book.stamp([{"id": "cpa:x", "level": "alarm", "text": ""}], 13.0)[0]["since_utc_s"] == 13.0
    book.stamp([], 14.0)
    assert book.stamp([{"id": "cpa:x", "level": "alarm", "text": ""}], 15.0)[0]["since_utc_s"] == 15.0


def test_autopilot_link_not_following_and_refused_requests_are_alarms(harbour):
    sv = SyntheticVessel(harbour)
    clock = Clock(sv.t0_utc_s)
    state = MonitorState(scenario=harbour, clock=clock)
    state.liveliness(keys.alive(VID, "node"), True)
    base = sv.status(1.0)
    put(state, sv.ownship(1.0))
    put(state, base)
    assert not [a for a in live(state)["alarms"] if a["level"] != "caution"]
    down = replace(sv.status(2.0), vehicle={**base.vehicle, "link": "down"},
                   progress={"state": "stalled", "lag_s": 12.0, "xtrack_m": 1.0, "commanded_mps": 2.0, "stalled_s": 9.0},
                   rejected={**base.rejected, "unknown_key": 2})
    put(state, sv.ownship(2.0))
    put(state, down)
    al = {a["id"]: a for a in live(state)["alarms"]}
    assert al["autopilot_link"]["level"] == "alarm" and "link down" in al["autopilot_link"]["text"]
    assert al["not_following"]["level"] == "alarm" and "no headway for 9 s" in al["not_following"]["text"]
    assert al["refused"]["level"] == "warning" and "unknown_key 2" in al["refused"]["text"]
    assert state.snapshot()["live"]["vessels"][VID]["operator_refused"] == {"unknown_key": 2}
    behind = replace(sv.status(3.0), progress={"state": "behind", "lag_s": 6.0, "xtrack_m": 4.0,
                                               "commanded_mps": 2.0, "stalled_s": 0.0},
                     rejected={**base.rejected, "unknown_key": 2})
    clock.t = sv.t0_utc_s + 90.0             # the refusals are 88 s old: no longer a warning
    put(state, sv.ownship(90.0))
    put(state, replace(behind, stamp_utc_s=sv.t0_utc_s + 90.0))
    al = {a["id"]: a for a in live(state)["alarms"]}
    assert al["not_following"]["level"] == "warning" and "BEHIND" in al["not_following"]["text"]
    assert "refused" not in al and "autopilot_link" not in al


# --------------------------------------------------------------------------- what a client is sent
def test_trail_deltas_send_each_point_once_and_start_again_in_a_new_frame(harbour):
    sv = SyntheticVessel(harbour)
    clock = Clock(sv.t0_utc_s)
    state = MonitorState(clock=clock)            # no scene: the datum is the first own-ship fix
    for t in range(5):
        put(state, sv.ownship(float(t)))
    since, js = state.trail_delta(VID, None)
    first = json.loads(js)
    assert first["reset"] and len(first["points"]) == 5
    for t in range(5, 8):
        put(state, sv.ownship(float(t)))
    since2, js = state.trail_delta(VID, since)
    d = json.loads(js)
    assert not d["reset"] and len(d["points"]) == 3 and since2[1] == 8
    assert json.loads(state.trail_delta(VID, since2)[1])["points"] == []
    # a risk map fixes the view datum: the trail is sent again, whole, in the new frame
    state.ingest(keys.risk_map(VID), wire.encode(sv.risk_map(8.0)), None)
    _, js = state.trail_delta(VID, since2)
    d = json.loads(js)
    assert d["reset"] and len(d["points"]) == 8
    e7, n7, _ = sv.ownship_enu(7.0)
    assert d["points"][-1] == pytest.approx([e7, n7], abs=0.1)


def test_the_previous_plan_is_sent_only_to_a_client_that_lacks_it(harbour):
    sv = SyntheticVessel(harbour)
    state = MonitorState(scenario=harbour, clock=Clock(sv.t0_utc_s))
    feed(state, sv, 0.0)
    feed(state, sv, 10.0)
    with_prev = json.loads(state.part("plan/asv1", True)[1])
    without = json.loads(state.part("plan/asv1", False)[1])
    assert with_prev["previous"]["plan_id"] == "plan-0000" and with_prev["plan"]["plan_id"] == "plan-0001"
    assert "previous" not in without and without["previous_plan_id"] == "plan-0000"
    assert len(state.part("plan/asv1", False)[1]) < len(state.part("plan/asv1", True)[1])


def test_the_plan_as_drawn_keeps_within_its_tolerance_and_every_hazard_peak(harbour):
    sv = SyntheticVessel(harbour)
    state = MonitorState(scenario=harbour, clock=Clock(sv.t0_utc_s))
    feed(state, sv, 0.0)
    msg = sv.plan(0.0)
    drawn = state.snapshot()["plan/asv1"]["plan"]
    e, n = harbour.datum.to_enu(np.asarray(msg.trajectory.lat_deg), np.asarray(msg.trajectory.lon_deg))
    pts = np.column_stack([e, n])
    poly = np.asarray(drawn["smoothed"])
    assert len(poly) < len(pts)
    dist = np.min([point_segment_distance(pts, poly[i], poly[i + 1]) for i in range(len(poly) - 1)], axis=0)
    assert dist.max() <= 0.2 + 0.1            # tolerance + the decimetre rounding
    assert max(drawn["hazard"]) == pytest.approx(max(msg.hazard_along), rel=1e-3)
    assert len(drawn["t_s"]) == len(poly) and drawn["t_s"][-1] == pytest.approx(
        msg.trajectory.t_utc_s[-1] - msg.trajectory.t_utc_s[0], abs=0.1)


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 40), st.integers(1, 40), st.integers(0, 3), st.integers(0, 2**32 - 1))
def test_a_coarse_risk_map_hides_no_peak(ny, nx, level, seed):
    a = np.random.default_rng(seed).random((ny, nx)) ** 6
    codes = quantise_log(a)
    c = coarsen_codes(codes, level)
    k = 1 << level
    assert c.shape == (math.ceil(ny / k), math.ceil(nx / k))
    assert c.max() == codes.max()
    for j in range(c.shape[0]):
        for i in range(c.shape[1]):
            assert c[j, i] == codes[j * k:(j + 1) * k, i * k:(i + 1) * k].max()


def test_risk_part_levels_cover_the_same_area(harbour):
    sv = SyntheticVessel(harbour, risk_resolution_m=1.0)          # 160 x 160
    state = MonitorState(scenario=harbour, clock=Clock(sv.t0_utc_s))
    state.ingest(keys.risk_map(VID), wire.encode(sv.risk_map(0.0)), None)
    full = json.loads(state.part("risk/asv1", 0)[1])["risk"]
    coarse = json.loads(state.part("risk/asv1", 2)[1])["risk"]
    assert (full["nx"], coarse["nx"]) == (160, 40) and coarse["resolution_m"] == 4.0
    assert set(full["layers"]) == {"p_collision", "p_grounding"}      # the page sums the hazard itself
    lo = lambda r: r["east_min_m"] - r["resolution_m"] / 2                          # noqa: E731
    hi = lambda r: r["east_min_m"] + (r["nx"] - 0.5) * r["resolution_m"]            # noqa: E731
    assert (lo(coarse), hi(coarse)) == pytest.approx((lo(full), hi(full)))
    assert len(base64.b64decode(coarse["layers"]["p_collision"])) == 40 * 40
    assert risk_level(160, 160, 10_000) == 1 and risk_level(80, 80, 10_000) == 0 and risk_level(160, 160, 2_500) == 2


def test_link_shaper_periods_budget_and_a_blocking_link():
    p = profile("default")
    sh = LinkShaper(p, 0.0)
    assert sh.due("live", 0.0) and sh.due("chart", 0.0)
    sh.sent(["live", "risk"], 1000, 0.001, 0.0)
    assert not sh.due("live", 0.2) and sh.due("live", 0.5)
    assert not sh.due("risk", 3.0) and sh.due("risk", 4.0)
    # a write that blocks: the link is slower than what is sent, so everything goes half as often
    sh.sent(["live"], 1000, 0.6, 1.0)
    assert sh.slow == 2 and not sh.due("live", 1.9) and sh.due("live", 2.0)
    assert sh.risk_level(80, 80) == 1
    sh.sent(["live"], 100, 0.0, 12.0)          # ten quiet seconds
    assert sh.slow == 1
    # a byte budget: over it, the parts that can wait do, the live picture does not
    radio = LinkShaper(profile("radio"), 0.0)
    radio.sent(["live"], 40_000, 0.0, 0.0)     # 8 s of burst allowance (16 kB) and 24 kB more
    assert radio.over_budget and not radio.due("risk", 1.0) and not radio.due("plan", 6.0)
    assert radio.due("live", 1.0)
    assert radio.due("plan", 12.5)             # 12 s of 2 kB/s pay it back
    with pytest.raises(ValueError, match="unknown link profile"):
        profile("carrier-pigeon")
    with pytest.raises(ValueError):
        profile("default", live_period_s=-1.0)

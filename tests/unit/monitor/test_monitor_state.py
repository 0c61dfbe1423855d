"""MonitorState: decoding, frames, CPA, alarms, expiry, revisions - no network."""

from __future__ import annotations

import base64
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_autonomy.monitor.state import (MonitorState, dequantise_log, parse_key, quantise_log, RISK_LOG_MIN)
from asv_autonomy.monitor.synthetic import SyntheticVessel
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.tracks import cpa


@pytest.fixture(scope="module")
def harbour():
    return load_scenario("harbour")


class Clock:
    def __init__(self, t):
        self.t = t

    def __call__(self):
        return self.t


def feed(state, sv, t_s, **kw):
    for k, p, e in sv.samples(t_s, **kw):
        state.ingest(k, p, e)


def make(harbour, **kw):
    sv = SyntheticVessel(harbour)
    clock = Clock(sv.t0_utc_s)
    return sv, clock, MonitorState(scenario=harbour, clock=clock, **kw)


def test_parse_key():
    assert parse_key("asv/@v1/asv1/plan") == ("asv1", "plan")
    assert parse_key("asv/@v1/asv1/tracks/ais/257000001") == ("asv1", "tracks/ais/257000001")
    assert parse_key("asv/@v2/asv1/plan") is None
    assert parse_key("asv/@v1/asv1") is None
    assert parse_key("other/thing") is None


def test_ownship_target_plan_risk_in_local_metres(harbour):
    sv, clock, state = make(harbour)
    for t in range(0, 15):
        clock.t = sv.t0_utc_s + t
        feed(state, sv, t)
    snap = state.snapshot()
    v = snap["live"]["vessels"]["asv1"]
    e, n, hd = sv.ownship_enu(14)
    assert v["ownship"]["east_m"] == pytest.approx(e, abs=0.02)
    assert v["ownship"]["north_m"] == pytest.approx(n, abs=0.02)
    assert v["ownship"]["heading_rad"] == pytest.approx(hd, abs=1e-3)
    assert len(v["trail"]) == 15                       # 2 m/s, one sample a second: every one is a trail point
    assert [t["id"] for t in v["targets"]] == ["257000001"]
    tgt = v["targets"][0]
    te, tn = sv.target_enu(harbour.targets[0], 14)
    assert (tgt["east_m"], tgt["north_m"]) == pytest.approx((te, tn), abs=0.02)
    # CPA against the own ship's current velocity, same function the planner uses
    ve_o, vn_o = 2.0 * math.sin(hd), 2.0 * math.cos(hd)
    tcpa, dcpa = cpa(te - e, tn - n, tgt["ve_mps"] - ve_o, tgt["vn_mps"] - vn_o)
    assert tgt["cpa"]["tcpa_s"] == pytest.approx(float(tcpa), abs=0.2)
    assert tgt["cpa"]["dcpa_m"] == pytest.approx(float(dcpa), abs=0.2)
    assert tgt["cpa"]["east_m"] == pytest.approx(te + tgt["ve_mps"] * float(tcpa), abs=0.5)
    # plan: current and previous, metres; first sample at the own ship of its plan time
    plan = snap["plan/asv1"]
    assert plan["plan"]["plan_id"] == "plan-0001" and plan["previous"]["plan_id"] == "plan-0000"
    e10, n10, _ = sv.ownship_enu(10)
    assert plan["plan"]["smoothed"][0] == pytest.approx([e10, n10], abs=0.05)
    assert plan["plan"]["waypoints"][-1] == pytest.approx([110.0, 100.0], abs=0.05)
    assert len(plan["plan"]["hazard"]) == len(plan["plan"]["smoothed"])
    assert [a for a in v["alarms"] if a["level"] != "caution"] == []
    assert v["monitor_rejected"] == {}


def test_risk_layers_roundtrip_and_hazard_is_sum(harbour):
    sv, clock, state = make(harbour)
    msg = sv.risk_map(5.0)
    state.ingest(keys.risk_map("asv1"), wire.encode(msg), wire.zenoh_encoding(msg.schema))
    r = state.snapshot()["risk/asv1"]["risk"]
    assert (r["nx"], r["ny"]) == (msg.nx, msg.ny)
    assert r["east_min_m"] == pytest.approx(msg.east_min_m) and r["north_min_m"] == pytest.approx(msg.north_min_m)
    pc = np.asarray(msg.p_collision)
    pg = np.asarray(msg.p_grounding)
    for name, ref in (("p_collision", pc), ("p_grounding", pg), ("hazard", pc + pg)):
        codes = np.frombuffer(base64.b64decode(r["layers"][name]), dtype=np.uint8).reshape(msg.ny, msg.nx)
        back = dequantise_log(codes)
        big = ref >= 10 ** RISK_LOG_MIN
        # one code step is 4/254 decades: relative error under 4 %
        assert np.allclose(back[big], ref[big], rtol=0.04)
        assert np.all(codes[~big] == 0)
        assert r["max"][name] == pytest.approx(ref.max())


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=0.0, max_value=2.0, allow_nan=False))
def test_quantise_monotone_and_close(p):
    c = int(quantise_log(np.array([p]))[0])
    c_up = int(quantise_log(np.array([min(p * 1.5 + 1e-6, 2.0)]))[0])
    assert c_up >= c
    if p >= 1e-4:
        assert 1 <= c <= 255
        q = float(dequantise_log(np.array([c]))[0])
        assert abs(math.log10(q) - math.log10(min(p, 1.0))) <= 2.0 / 254 * 4 + 1e-9
    else:
        assert c == 0


def test_bad_messages_are_counted_not_raised(harbour):
    sv, clock, state = make(harbour)
    state.ingest(keys.status("asv1"), b"{not json", "application/json")
    state.ingest(keys.plan("asv1"), json.dumps({"schema": "asv.plan/v1"}).encode(), None)
    other = sv.status(1.0)
    state.ingest(keys.status("asv1"), wire.encode(type(other)(**{**other.__dict__, "vessel_id": "asv9"})), None)
    own = json.loads(wire.encode(sv.ownship(1.0)))
    own["speed_mps"] = float("1e3")
    state.ingest(keys.ownship_state("asv1"), json.dumps(own).encode(), None)
    rej = state.snapshot()["live"]["vessels"]["asv1"]["monitor_rejected"]
    assert rej == {"malformed_json": 1, "missing_field": 1, "vessel_mismatch": 1, "out_of_range": 1}
    assert state.snapshot()["live"]["vessels"]["asv1"]["ownship"] is None
    state.ingest("asv/@v1/asv1/ais/nmea", b"!AIVDM,garbage", "text/plain")   # not shown, not an error
    state.ingest("not/a/v1/key", b"x", None)
    assert state.snapshot()["live"]["vessels"]["asv1"]["monitor_rejected"]["malformed_json"] == 1


def test_vessel_filter(harbour):
    sv1 = SyntheticVessel(harbour, "asv1")
    sv2 = SyntheticVessel(harbour, "asv2")
    state = MonitorState(scenario=harbour, vessel_ids=["asv2"])
    feed(state, sv1, 1.0)
    feed(state, sv2, 1.0)
    assert list(state.snapshot()["live"]["vessels"]) == ["asv2"]
    everyone = MonitorState(scenario=harbour)
    feed(everyone, sv1, 1.0)
    feed(everyone, sv2, 1.0)
    assert sorted(everyone.snapshot()["live"]["vessels"]) == ["asv1", "asv2"]
    assert "plan/asv2" in everyone.parts() and "risk/asv1" in everyone.parts()


def test_alarms_follow_status_liveliness_and_time(harbour):
    sv, clock, state = make(harbour, vessel_ids=["asv1"])     # listed vessels exist before any message
    node = keys.alive("asv1", "node")

    def alarms():
        return {a["id"]: a for a in state.snapshot()["live"]["vessels"]["asv1"]["alarms"]}

    assert "waiting for the node" in alarms()["node_waiting"]["text"]
    state.liveliness(node, True)
    feed(state, sv, 1.0)
    assert {i for i, a in alarms().items() if a["level"] != "caution"} == set()
    st_alarm = sv.status(2.0, state="alarm", alarm=True, reason="no_solution: goal blocked")
    state.ingest(keys.status("asv1"), wire.encode(st_alarm), None)
    a = alarms()["no_plan"]
    assert a["level"] == "alarm" and "goal blocked" in a["text"]
    st_hold = sv.status(3.0, state="holding", reason="goal cleared")
    state.ingest(keys.status("asv1"), wire.encode(st_hold), None)
    assert "no_plan" not in alarms() and alarms()["holding"]["text"].startswith("HOLDING")
    clock.t += 30.0                                   # nothing heard for 30 s: on the data's own clock
    a = alarms()
    assert a["status_stale"]["level"] == "alarm" and "NODE STATUS LOST" in a["status_stale"]["text"]
    assert a["own_stale"]["level"] == "alarm" and "OWN-SHIP POSITION LOST" in a["own_stale"]["text"]
    state.liveliness(node, False)
    live = state.snapshot()["live"]["vessels"]["asv1"]
    assert live["online"] is False and alarms()["node_offline"]["level"] == "alarm"
    state.liveliness(node, True)
    feed(state, sv, 31.0)
    live = state.snapshot()["live"]["vessels"]["asv1"]
    assert live["online"] is True and live["node_restarts"] == 1
    assert {i for i, a in alarms().items() if a["level"] != "caution"} == set()


def test_targets_expire_and_delete(harbour):
    sv, clock, state = make(harbour)
    sv_radar = SyntheticVessel(harbour, radar_targets=True)
    feed(state, sv, 0.0)
    feed(state, sv_radar, 0.0, plan=False, risk=False, status=False)
    ids = lambda: sorted(t["id"] for t in state.snapshot()["live"]["vessels"]["asv1"]["targets"])  # noqa: E731
    # the radar track lies on the AIS target: one ship, one target with both sources
    assert ids() == ["257000001"]
    (t,) = state.snapshot()["live"]["vessels"]["asv1"]["targets"]
    assert t["sources"] == ["ais", "radar"] and t["radar_id"] == "r1" and t["mmsi"] == 257000001
    clock.t += 15.0                                    # radar expires after 10 s, AIS after 60 s
    assert ids() == ["257000001"]
    assert state.snapshot()["live"]["vessels"]["asv1"]["targets"][0]["sources"] == ["ais"]
    state.ingest(keys.ais_track("asv1", 257000001), None, None, kind="delete")
    assert ids() == []


def test_parts_change_revision_only_when_needed(harbour):
    sv, clock, state = make(harbour)
    feed(state, sv, 0.0)
    a = state.parts()
    b = state.parts()
    assert "trail/asv1" not in a                      # sent to each client as the points it lacks
    assert a["plan/asv1"][0] == b["plan/asv1"][0] and a["chart"][0] == b["chart"][0]
    assert a["live"][0] == b["live"][0]               # built less than 1 s ago
    clock.t += 1.5
    c = state.parts()
    assert c["live"][0] != a["live"][0]                # ages changed with time alone
    assert c["plan/asv1"][0] == a["plan/asv1"][0]
    # the same plan again (e.g. the plan/current reply) is not a new plan
    state.ingest(keys.plan_current("asv1"), wire.encode(sv.plan(0.0)), None)
    assert state.parts()["plan/asv1"][0] == a["plan/asv1"][0]
    feed(state, sv, 10.0)
    assert state.parts()["plan/asv1"][0] != a["plan/asv1"][0]


def test_datum_without_scenario_is_ownship_then_risk_map(harbour):
    sv = SyntheticVessel(harbour)
    state = MonitorState()
    msg = sv.ownship(5.0)
    state.ingest(keys.ownship_state("asv1"), wire.encode(msg), None)
    snap = state.snapshot()
    assert snap["chart"]["datum_source"] == "ownship" and snap["chart"]["chart"] is None
    assert snap["live"]["vessels"]["asv1"]["ownship"]["east_m"] == pytest.approx(0.0, abs=1e-6)
    state.ingest(keys.risk_map("asv1"), wire.encode(sv.risk_map(5.0)), None)
    snap = state.snapshot()
    assert snap["chart"]["datum_source"] == "risk_map"
    e, n, _ = sv.ownship_enu(5.0)
    own = snap["live"]["vessels"]["asv1"]["ownship"]
    assert (own["east_m"], own["north_m"]) == pytest.approx((e, n), abs=0.02)


def test_chart_part_has_land_and_shallow_water(harbour):
    state = MonitorState(scenario=harbour)
    ch = state.snapshot()["chart"]["chart"]
    assert {p["name"] for p in ch["land"]} == {"Holmen", "Skjaer", "Mainland"}
    assert {a["name"] for a in ch["depth"]} == {"Holmen shoal", "Holmen fringe"}
    assert ch["bounds"]["east_max_m"] == 160.0 and ch["draught_m"] == 0.5


def test_the_monitor_checks_the_plan_it_shows_against_the_tracks_it_shows():
    from dataclasses import replace
    """The independent safety check (asv_autonomy.safety) on the plan and tracks as received: a
    vessel lying on the plan's path ahead makes it say so."""
    sc = load_scenario("open_water")
    route = ((sc.start.east_m, sc.start.north_m), (sc.start.east_m + 60.0, sc.start.north_m + 60.0))
    sv = SyntheticVessel(sc, route_enu_m=route)
    sv.sc = replace(sc, targets=())          # the plan is the synthetic one: no traffic of the scene's
    clock = Clock(sv.t0_utc_s)
    state = MonitorState(scenario=sc, clock=clock)
    for t in range(0, 6):
        clock.t = sv.t0_utc_s + t
        feed(state, sv, t)
    pc = state.snapshot()["live"]["vessels"]["asv1"]["plan_check"]
    assert pc == {"valid": True, "reason": "", "detail": "", "in_s": None, "min_margin_m": None}, pc
    plan = sv.plan(5)
    k = len(plan.trajectory.lat_deg) // 2
    lat, lon = plan.trajectory.lat_deg[k], plan.trajectory.lon_deg[k]
    blocker = wire.AisTrackMsg("asv1", sv.t0_utc_s + 5, 257999999, lat, lon, 0.0, 0.0, length_m=10.0, beam_m=3.0)
    state.ingest(keys.ais_track("asv1", 257999999), wire.encode_ais_track(blocker), None)
    live = state.snapshot()["live"]["vessels"]["asv1"]
    pc = live["plan_check"]
    assert pc["valid"] is False and pc["reason"] == "target_domain" and "257999999" in pc["detail"]
    assert pc["in_s"] is not None and pc["in_s"] >= 0
    # a plan the monitor's own check finds entering a domain is an alarm
    (a,) = [a for a in live["alarms"] if a["id"] == "plan_check"]
    assert a["level"] == "alarm" and "257999999" in a["text"]

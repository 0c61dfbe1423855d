"""Node clocks (wall / messages) and the Plan / risk map -> wire conversions."""
import json


import numpy as np
import jsonschema
import pytest

from asv_autonomy.interfaces import wire
from asv_autonomy.node.app import RejectLog, fast_enu, plan_to_msg, risk_map_to_msg
from asv_autonomy.node.clock import MessageClock, WallClock, make_clock
from asv_autonomy.node.replanner import ServedPlan
from asv_autonomy.world.snapshot import Goal, OwnShipState, WorldSnapshot

from node_fakes import CHART, DATUM, LIMITS, straight_plan


class Fake:
    def __init__(self, t=0.0):
        self.t = t

    def __call__(self):
        return self.t


def test_wall_clock_is_monotonic_plan_time_with_fixed_utc_anchor():
    mono, wall = Fake(100.0), Fake(1.7e9)
    c = WallClock(mono, wall)
    assert c.now_s() == 0.0
    mono.t, wall.t = 105.0, 1.7e9 - 50           # wall clock stepped back (NTP): plan clock unaffected
    assert c.now_s() == 5.0
    assert c.to_utc(5.0) == 1.7e9 + 5.0 and c.from_utc(1.7e9 + 5.0) == 5.0


def test_message_clock_follows_ownship_stamps_at_rate_and_never_goes_back():
    mono = Fake(0.0)
    c = MessageClock(rate=4.0, monotonic=mono)
    assert c.now_utc_s() is None and c.now_s() == 0.0
    c.observe_ownship_utc(1000.0)
    assert c.now_s() == 0.0 and c.now_utc_s() == 1000.0
    mono.t = 0.5                                  # half a real second at 4x
    assert c.now_s() == pytest.approx(2.0)
    c.observe_ownship_utc(1001.0)                 # newest stamp behind the extrapolation
    assert c.now_s() >= 2.0
    mono.t = 1.0
    c.observe_ownship_utc(1004.0)
    assert c.now_s() == pytest.approx(4.0)
    c.observe_ownship_utc(1003.0)                 # older stamp: ignored
    assert c.now_s() == pytest.approx(4.0)
    assert c.to_utc(4.0) == 1004.0


def test_message_clock_reanchors_on_a_consistent_run_of_rejected_stamps():
    mono = Fake(0.0)
    c = MessageClock(rate=2.0, monotonic=mono)
    c.observe_ownship_utc(5000.0)                 # bogus first stamp (an hour ahead)
    mono.t = 1.0
    before = c.now_s()
    for k in range(MessageClock.REANCHOR_AFTER - 1):      # the genuine stream, 10 Hz at 2x
        mono.t = 1.0 + 0.1 * k
        c.observe_rejected_ownship_utc(1400.0 + 0.2 * k)
    assert c.reanchors == 0 and c.now_utc_s() > 4000.0     # not yet: one short of the run
    mono.t += 0.1
    c.observe_rejected_ownship_utc(1400.0 + 0.2 * (MessageClock.REANCHOR_AFTER - 1))
    assert c.reanchors == 1
    assert c.now_utc_s() == pytest.approx(1400.0 + 0.2 * (MessageClock.REANCHOR_AFTER - 1))
    assert c.now_s() >= before                    # the plan clock never goes back
    t = c.now_s()
    mono.t += 0.5
    c.observe_ownship_utc(c.to_utc(t) + 1.0)      # genuine stamps now advance it normally
    assert c.now_s() == pytest.approx(t + 1.0)


def test_message_clock_ignores_scattered_or_inconsistent_rejected_stamps():
    mono = Fake(0.0)
    c = MessageClock(rate=1.0, monotonic=mono)
    c.observe_ownship_utc(1000.0)
    rng = np.random.default_rng(0)
    for k in range(200):
        mono.t = 0.1 * k
        if k % 10 == 0:
            c.observe_ownship_utc(1000.0 + 0.1 * k)      # a healthy stamp now and then resets the run
        c.observe_rejected_ownship_utc(1000.0 + 0.1 * k - 3600.0)
    assert c.reanchors == 0
    for k in range(200):                                  # garbage stamps all over the place
        mono.t = 20.0 + 0.1 * k
        c.observe_rejected_ownship_utc(float(rng.uniform(0.0, 1e9)))
    assert c.reanchors == 0 and c.now_utc_s() == pytest.approx(1000.0 + mono.t, abs=1.0)


def test_make_clock_rejects_unknown_source():
    assert isinstance(make_clock("wall"), WallClock)
    assert isinstance(make_clock("messages", 2.0), MessageClock)
    with pytest.raises(ValueError, match="time_source"):
        make_clock("gps")


def test_fast_enu_matches_datum():
    f = fast_enu(DATUM)
    for lat, lon in [(59.9, 10.7), (59.91, 10.69), (59.899, 10.7123)]:
        e, n = f(lat, lon)
        e2, n2 = DATUM.to_enu(lat, lon)
        assert e == pytest.approx(e2, abs=1e-9) and n == pytest.approx(n2, abs=1e-9)


def _snap(t=10.0):
    return WorldSnapshot(t, DATUM, CHART, LIMITS, OwnShipState(0, 0, 0, 0, None, t), Goal(0, 200, 5))


def test_plan_to_msg_converts_units_decimates_and_validates():
    snap = _snap()
    plan = straight_plan(snap, "p7")
    c = WallClock(Fake(0.0), Fake(1.7e9))
    served = ServedPlan(plan, snap, "g", 1, "period", 10.5)
    msg = plan_to_msg(served, "boat", c, DATUM, max_samples=10)
    d = wire.to_dict(msg)
    jsonschema.validate(d, wire.json_schema("asv.plan/v1"))
    tr = d["trajectory"]
    assert len(tr["t_utc_s"]) <= 11 and len(d["hazard_along"]) == len(tr["t_utc_s"])
    assert tr["t_utc_s"][0] == pytest.approx(1.7e9 + 10.0) and d["stamp_utc_s"] == pytest.approx(1.7e9 + 10.5)
    e, n = DATUM.to_enu(tr["lat_deg"][-1], tr["lon_deg"][-1])   # last sample kept
    assert (e, n) == (pytest.approx(0.0, abs=0.01), pytest.approx(200.0, abs=0.01))
    assert d["min_distance_target_m"] is None                     # inf -> null
    assert all(0 <= h <= 360 for h in tr["heading_deg"])
    assert wire.decode_plan(wire.encode_plan(msg)) == msg


class Grid:
    stamp_s = 10.0
    east_m = np.arange(0.0, 50.0, 10.0)
    north_m = np.arange(0.0, 30.0, 10.0)
    resolution_m = 10.0
    p_collision = np.full((3, 5), 0.25)
    p_grounding = np.linspace(0, 1, 15).reshape(3, 5)


def test_risk_map_to_msg_is_georeferenced_and_valid():
    c = WallClock(Fake(0.0), Fake(1.7e9))
    msg = risk_map_to_msg(Grid(), "boat", c, DATUM, 11.0)
    d = wire.to_dict(msg)
    jsonschema.validate(d, wire.json_schema("asv.risk_map/v1"))
    assert (d["nx"], d["ny"]) == (5, 3) and d["east_min_m"] == 0.0 and d["resolution_m"] == 10.0
    lat1, lon1 = DATUM.to_wgs84(40.0, 20.0)
    assert d["bbox"]["lat_max_deg"] == pytest.approx(lat1) and d["bbox"]["lon_max_deg"] == pytest.approx(lon1)
    assert d["p_grounding"][2][4] == 1.0 and d["snapshot_utc_s"] == pytest.approx(1.7e9 + 10.0)


def test_reject_log_is_rate_limited_per_reason(caplog):
    t = Fake(0.0)
    rl = RejectLog(10.0, t)
    with caplog.at_level("WARNING"):
        for _ in range(100):
            rl("ais", "malformed_json", "x")
        rl("ais", "non_finite", "y")
        t.t = 11.0
        rl("ais", "malformed_json", "z")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3
    assert "+99 more" in lines[-1]


def test_scaled_clock_shares_the_simulator_epoch():
    from asv_autonomy.node.clock import ScaledClock
    wall, mono = Fake(1000.0), Fake(50.0)
    c = ScaledClock(990.0, 4.0, wall, mono)
    assert c.now_s() == 40.0 and c.now_utc_s() == 1030.0
    assert c.from_utc(c.to_utc(12.5)) == 12.5
    wall.t = 999.0                                # the wall clock stepped back, then forward:
    assert c.now_s() == 40.0
    wall.t = 1006.1                               # neither moves simulated time
    assert c.now_s() == 40.0
    mono.t = 51.5                                 # only time passing does, K x as fast
    assert c.now_s() == 46.0


def test_plan_to_msg_says_which_side_each_target_is_passed_on_and_why():
    from dataclasses import replace
    from asv_autonomy.planning.rules.passing_sides import PassingSide
    snap = _snap()
    plan = straight_plan(snap, "p8")
    sides = (PassingSide("ais:1", 1, 0.0, 2.0), PassingSide("radar:7", -1, 0.0, 2.0), PassingSide("radar:9", 1, 0.0, 2.0))
    c = WallClock(Fake(0.0), Fake(1.7e9))

    def msg(**extra):
        p = replace(plan, extra={**(plan.extra or {}), "passing_sides": sides, **extra})
        return plan_to_msg(ServedPlan(p, snap, "g", 1, "period", 10.5), "boat", c, DATUM, max_samples=10)
    m = msg(side_kept=("ais:1",), side_colreg=("radar:9",), side_released=False)
    assert m.passing == [{"track_id": "ais:1", "hand": "port", "basis": "kept"},
                         {"track_id": "radar:7", "hand": "starboard", "basis": "free"},
                         {"track_id": "radar:9", "hand": "port", "basis": "rule"}]
    d = wire.to_dict(m)
    jsonschema.validate(d, wire.json_schema("asv.plan/v1"))
    assert wire.decode_plan(wire.encode_plan(m)) == m
    assert {x["basis"] for x in msg(side_kept=("ais:1",), side_released=True).passing} == {"released"}
    # no side to report: the field is left out, and a v1 plan without it still decodes
    bare = plan_to_msg(ServedPlan(plan, snap, "g", 1, "period", 10.5), "boat", c, DATUM, max_samples=10)
    assert bare.passing is None and "passing" not in wire.to_dict(bare)
    assert wire.decode_plan(wire.encode_plan(bare)).passing is None


def test_plan_to_msg_says_how_slow_the_plan_was_timed():
    from dataclasses import replace
    snap = _snap()
    plan = straight_plan(snap, "p9")
    c = WallClock(Fake(0.0), Fake(1.7e9))

    def msg(p):
        return plan_to_msg(ServedPlan(p, snap, "g", 1, "period", 10.5), "boat", c, DATUM, max_samples=10)
    assert msg(plan).speed_fraction == 1.0                        # no ladder step: cruise speed
    slowed = msg(replace(plan, extra={**(plan.extra or {}), "speed_fraction": 0.35}))
    d = wire.to_dict(slowed)
    jsonschema.validate(d, wire.json_schema("asv.plan/v1"))
    assert d["speed_fraction"] == 0.35 and wire.decode_plan(wire.encode_plan(slowed)) == slowed
    # a plan from a v1 publisher that does not send the field still decodes
    d.pop("speed_fraction")
    jsonschema.validate(d, wire.json_schema("asv.plan/v1"))
    assert wire.decode_plan(json.dumps(d).encode()).speed_fraction is None
    bad = {**d, "speed_fraction": 1.5}
    with pytest.raises(wire.WireError):
        wire.decode_plan(json.dumps(bad).encode())


def test_plan_to_msg_names_the_rules_the_plan_was_found_without():
    """A plan found only by relaxing a rule says which (fallbacks, in the planner's order); a plan
    that relaxed nothing sends an empty list (berth_released: always empty now)."""
    from dataclasses import replace
    snap = _snap()
    plan = straight_plan(snap, "p10")
    c = WallClock(Fake(0.0), Fake(1.7e9))

    def msg(p):
        return plan_to_msg(ServedPlan(p, snap, "g", 1, "period", 10.5), "boat", c, DATUM, max_samples=10)
    assert msg(plan).fallbacks == [] and msg(plan).berth_released == []
    relaxed = msg(replace(plan, relaxations=("start_cone_released", "escape")))
    assert relaxed.fallbacks == ["start_cone_released", "escape"]
    assert relaxed.berth_released == []
    d = wire.to_dict(relaxed)
    jsonschema.validate(d, wire.json_schema("asv.plan/v1"))
    assert wire.decode_plan(wire.encode_plan(relaxed)) == relaxed
    # an older publisher without the fields still decodes; an unknown fallback is rejected
    d.pop("fallbacks"), d.pop("berth_released")
    assert wire.decode_plan(json.dumps(d).encode()).fallbacks is None
    with pytest.raises(wire.WireError):
        wire.decode_plan(json.dumps({**d, "fallbacks": ["anything_goes"]}).encode())


def test_a_replayed_plan_keeps_the_rules_it_was_made_without():
    """The replay tool rebuilds the followed plan from its message, with the rules it relaxed."""
    from dataclasses import replace
    from asv_autonomy_tools.experiments.replay_plan import plan_from_msg
    snap = _snap()
    plan = straight_plan(snap, "p11")
    c = WallClock(Fake(0.0), Fake(1.7e9))
    relaxed = replace(plan, relaxations=("turning_circle_released", "escape"))
    m = wire.decode_plan(wire.encode_plan(plan_to_msg(ServedPlan(relaxed, snap, "g", 1, "period", 10.5),
                                                      "boat", c, DATUM, max_samples=10)))
    back = plan_from_msg(m, DATUM, c.from_utc)
    assert back.fallbacks == ("turning_circle_released", "escape")
    plain = plan_from_msg(wire.decode_plan(wire.encode_plan(plan_to_msg(ServedPlan(plan, snap, "g", 1, "period", 10.5),
                                                                         "boat", c, DATUM, max_samples=10))),
                          DATUM, c.from_utc)
    assert plain.fallbacks == ()

"""Wire messages: round trips, schema conformance, rejection reasons, fuzzed decoders."""

import json
import math

import jsonschema
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from asv_autonomy.interfaces import wire
from asv_autonomy.interfaces.wire import WireError

NOW = 1_760_000_000.0
VALIDATORS = {n: jsonschema.Draft202012Validator(wire.json_schema(n)) for n in wire.SPECS}


def sample_messages():
    wp = (wire.Waypoint(59.9, 10.7), wire.Waypoint(59.91, 10.71))
    traj = wire.TrajectoryMsg([NOW, NOW + 1], [59.9, 59.9001], [10.7, 10.7001], [0.0, 359.5], [0.0, 1.0],
                              [0.0, -0.01], [0.0, 1.2])
    return [
        wire.OwnShipStateMsg("boat1", NOW, 59.9, 10.7, 45.0, 1.5, course_deg=44.0, source="sim"),
        wire.OwnShipStateMsg("boat1", NOW, -33.0, -179.9, 0.0, 0.0),
        wire.AisTrackMsg("boat1", NOW, 257000001, 59.9, 10.7, 180.0, 3.0, heading_deg=181.0, length_m=20.0,
                         beam_m=5.0, name="FERRY", nav_status=0),
        wire.AisTrackMsg("boat1", NOW, 257000002, 59.9, 10.7, 0.0, 0.0),
        wire.RadarTrackMsg("boat1", NOW, "r12", 59.9, 10.7, 90.0, 2.0, length_m=8.0),
        wire.GoalRequestMsg("boat1", NOW, "g1", wp, radius_m=5.0),
        wire.GoalRequestMsg("boat1", NOW, "g2", (), action="clear"),
        wire.GoalReplyMsg("boat1", NOW, "g1", False, "goal on land"),
        wire.PlanMsg("boat1", NOW, "p1", "g1", "period", NOW - 0.2, 0.5, 1.0, wp, traj, [0.0, 0.1], 10.0, 0.5,
                     5.5, 0.05, 0.1, 0.05, 0.05, 3.0, None, 0.08, 500, "bspline"),
        wire.RiskMapMsg("boat1", NOW, NOW, wire.Waypoint(59.9, 10.7), -10.0, -10.0, 5.0, 2, 1,
                        {"lat_min_deg": 59.8, "lat_max_deg": 59.9, "lon_min_deg": 10.6, "lon_max_deg": 10.7},
                        [[0.0, 0.5]], [[0.1, 1.0]]),
        wire.StatusMsg("boat1", NOW, "tracking", False, "ok", 12.0, "p1", 0.4, "g1", {"ownship": 3},
                       {"malformed_json": 1}, {"period": 2},
                       {"runs": 2, "failures": 0, "discarded": 0, "last_time_s": 0.1, "mean_time_s": 0.1,
                        "max_time_s": 0.1, "last_error": None}, {"ais": 1, "radar": 0, "fused": 0},
                       {"link": "none"}),
    ]


@pytest.mark.parametrize("msg", sample_messages(), ids=lambda m: m.schema)
def test_encode_validates_against_schema_and_round_trips(msg):
    raw = wire.encode(msg)
    VALIDATORS[msg.schema].validate(json.loads(raw))
    back = wire.DECODERS[msg.schema](raw)
    assert back == msg


def test_encoder_refuses_invalid_message():
    with pytest.raises(ValueError, match="lat_deg"):
        wire.encode(wire.OwnShipStateMsg("boat1", NOW, 91.0, 10.7, 45.0, 1.5))
    with pytest.raises(ValueError):
        wire.encode(wire.OwnShipStateMsg("boat1", NOW, float("nan"), 10.7, 45.0, 1.5))


def _own(**over):
    d = json.loads(wire.encode(wire.OwnShipStateMsg("boat1", NOW, 59.9, 10.7, 45.0, 1.5)))
    d.update(over)
    return json.dumps(d, separators=(",", ":")).encode()


@pytest.mark.parametrize("payload,reason", [
    (b"{not json", "malformed_json"),
    (b"\xff\xfe", "malformed_json"),
    (b"[1, 2]", "not_an_object"),
    (_own(schema="asv.ais_track/v1"), "wrong_schema"),
    (_own(extra=1), "unknown_field"),
    (_own(lat_deg="59.9"), "wrong_type"),
    (_own(lat_deg=True), "wrong_type"),
    (_own(lat_deg=None), "wrong_type"),
    (_own().replace(b'"lat_deg":59.9', b'"lat_deg":NaN'), "non_finite"),
    (_own().replace(b'"lat_deg":59.9', b'"lat_deg":Infinity'), "non_finite"),
    (_own().replace(b'"lat_deg":59.9', b'"lat_deg":1e999'), "non_finite"),
    (_own(lat_deg=90.5), "out_of_range"),
    (_own(lon_deg=-181), "out_of_range"),
    (_own(speed_mps=45.0), "speed_limit"),
    (_own(stamp_utc_s=NOW + 60), "stamp_future"),
    (_own(stamp_utc_s=NOW - 3600), "stamp_past"),
    (_own(vessel_id="other"), "vessel_mismatch"),
    (_own(vessel_id="a/b"), "bad_id"),
    (_own(source="x" * 100), "too_long"),
    (b'{"a":' + b" " * 70000 + b"1}", "oversized"),
    (b"[" * 100000 + b"]" * 100000, "oversized"),
])
def test_ownship_rejections_name_the_reason(payload, reason):
    with pytest.raises(WireError) as ei:
        wire.decode_ownship_state(payload, vessel_id="boat1", now_utc_s=NOW)
    assert ei.value.reason == reason
    assert ei.value.reason in wire.REASONS


def test_deep_nesting_is_malformed_not_a_crash():
    limits = wire.DecodeLimits(max_payload_bytes=10_000_000)
    with pytest.raises(WireError) as ei:
        wire.decode_ownship_state(b"[" * 200000 + b"]" * 200000, limits=limits)
    assert ei.value.reason in ("malformed_json", "not_an_object")


def test_goal_set_needs_a_waypoint():
    d = json.loads(wire.encode(wire.GoalRequestMsg("boat1", NOW, "g", (), action="clear")))
    d["action"] = "set"
    with pytest.raises(WireError) as ei:
        wire.decode_goal_request(json.dumps(d))
    assert ei.value.reason == "missing_field"


def test_zenoh_encoding_string():
    assert wire.zenoh_encoding("asv.plan/v1") == "application/json;asv.plan/v1"


# --------------------------------------------------------------------------- property-based
_json_leaf = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70),
                       st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=20))
_json = st.recursive(_json_leaf, lambda c: st.one_of(st.lists(c, max_size=4),
                                                    st.dictionaries(st.text(max_size=8), c, max_size=4)),
                     max_leaves=20)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300))
def test_decoders_only_raise_wireerror_on_random_bytes(raw):
    for dec in wire.DECODERS.values():
        try:
            dec(raw)
        except WireError as exc:
            assert exc.reason in wire.REASONS


def _mutations():
    base = [json.loads(wire.encode(m)) for m in sample_messages()]
    return st.tuples(st.sampled_from(base), st.text(min_size=1, max_size=12), _json, st.booleans())


@settings(max_examples=600, deadline=None)
@given(_mutations())
def test_decoder_agrees_with_json_schema_on_mutated_messages(case):
    """Replace or add one top-level field with arbitrary JSON: the hand decoder and the
    published JSON Schema must agree on accept/reject (no semantic limits applied)."""
    obj, key, value, replace_existing = case
    obj = dict(obj)
    if replace_existing:
        key = sorted(obj)[hash(key) % len(obj)]
    obj[key] = value
    name = obj["schema"] if isinstance(obj.get("schema"), str) and obj["schema"] in wire.SPECS else None
    raw = json.dumps(obj)
    for schema, dec in wire.DECODERS.items():
        loose = wire.DecodeLimits(max_payload_bytes=1 << 24, max_speed_mps=1e9)
        try:
            dec(raw, limits=loose) if schema in ("asv.plan/v1", "asv.risk_map/v1", "asv.status/v1",
                                                 "asv.goal_reply/v1") else dec(raw, limits=loose)
            accepted = True
        except WireError as exc:
            assert exc.reason in wire.REASONS
            accepted = False
        schema_ok = VALIDATORS[schema].is_valid(obj)
        if schema == "asv.goal_request/v1" and schema_ok and obj.get("action") == "set" and not obj.get("waypoints"):
            schema_ok = False     # the one semantic rule beyond the schema
        assert accepted == schema_ok, (schema, name, key, value)


@settings(max_examples=200, deadline=None)
@given(st.floats(-100, 100), st.floats(-200, 200), st.floats(-10, 400), st.floats(-5, 60))
def test_ownship_numeric_ranges(lat, lon, hdg, spd):
    raw = json.dumps({"schema": "asv.ownship_state/v1", "vessel_id": "b", "stamp_utc_s": NOW, "frame": "wgs84",
                      "lat_deg": lat, "lon_deg": lon, "heading_deg": hdg, "speed_mps": spd})
    ok = -90 <= lat <= 90 and -180 <= lon <= 180 and 0 <= hdg <= 360 and 0 <= spd <= 30
    try:
        m = wire.decode_ownship_state(raw)
        assert ok and math.isfinite(m.lat_deg)
    except WireError:
        assert not ok

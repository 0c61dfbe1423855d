"""Ingest handlers in-process (no Zenoh): hammered with junk, they count and carry on."""

import json
import math
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from asv_autonomy.interfaces import wire
from asv_autonomy.node.app import Node
from asv_autonomy.feeds.ais import encode_position_nmea
from asv_autonomy.node.config import parse_config
from asv_autonomy.scenario import parse_scenario
import tomllib

from node_fakes import OPERATOR_KEYS_FILE, SCENE_TOML, fake_core, signed

VID = "testboat"


class _P:
    def __init__(self, b):
        self.b = b

    def to_bytes(self):
        return self.b


class _S:
    def __init__(self, b):
        self.payload = _P(b)


@pytest.fixture(scope="module")
def node():
    sc = parse_scenario(tomllib.loads(SCENE_TOML), "scene.toml")
    return Node(parse_config({"node": {"vessel_id": VID}, "goal": {"source": "none"},
                              "command": {"keys_file": OPERATOR_KEYS_FILE}}), scenario=sc, core=fake_core())


def _valid_radar(tid="r1", e_deg=0.0):
    return wire.encode_radar_track(wire.RadarTrackMsg(VID, time.time(), tid, 59.9 + e_deg, 10.7, 90.0, 1.0))


def test_valid_messages_reach_the_store(node):
    node._on_radar(_S(_valid_radar("r9", 0.0005)))
    node._on_ais(_S(wire.encode_ais_track(wire.AisTrackMsg(VID, time.time(), 257000009, 59.901, 10.7, 0.0, 2.0,
                                                            length_m=30.0))))
    node._on_nmea(_S("\n".join(encode_position_nmea(257000010, 59.902, 10.701, 3.0, 90.0)).encode()))
    ids = {t.track_id for t in node.store.targets()}
    assert {"radar:r9", "ais:257000009", "ais:257000010"} <= ids
    t = next(t for t in node.store.targets() if t.track_id == "ais:257000009")
    assert t.length_m == 30.0 and t.north_m == pytest.approx(111.4, abs=1.0)   # 0.001 deg of latitude


def test_goal_handling_replies_with_reasons(node):
    bad = node.handle_goal(b"not json")
    assert not bad.accepted and bad.reason.startswith("malformed_json") and bad.goal_id == "unknown"
    req = wire.GoalRequestMsg(VID, time.time(), "g1", (wire.Waypoint(60.5, 10.7),))        # far outside
    r = node.handle_goal(signed(req))
    assert not r.accepted and "outside" in r.reason and r.goal_id == "g1"
    req = wire.GoalRequestMsg(VID, time.time(), "g2", (wire.Waypoint(59.9005, 10.7),))
    assert not node.handle_goal(wire.encode_goal_request(req)).accepted          # unsigned: no authority
    assert node.handle_goal(signed(req)).accepted
    assert node.world.route().goal_id == "g2"
    clr = wire.GoalRequestMsg(VID, time.time(), "g3", (), action="clear")
    assert node.handle_goal(signed(clr)).accepted and node.world.route() is None


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(st.binary(max_size=200),
                 st.builds(lambda k, v: json.dumps({**json.loads(_valid_radar()), k: v}).encode(),
                           st.sampled_from(["lat_deg", "lon_deg", "speed_mps", "course_deg", "stamp_utc_s",
                                            "track_id", "vessel_id", "schema", "extra"]),
                           st.one_of(st.floats(allow_nan=False), st.integers(), st.text(max_size=70), st.none()))))
def test_handlers_never_raise_and_count_everything(node, payload):
    before = sum(node.received.values()) + sum(node.rejected.values())
    for h in (node._on_ownship, node._on_ais, node._on_radar, node._on_nmea):
        h(_S(payload))
    after = sum(node.received.values()) + sum(node.rejected.values())
    assert after - before >= 3        # every JSON handler counted the message one way or the other
    assert "internal_error" not in node.rejected
    for t in node.store.targets():
        assert math.isfinite(t.east_m) and math.isfinite(t.north_m) and 0 <= t.speed_mps <= 30


def test_status_message_is_schema_valid(node):
    import jsonschema
    jsonschema.validate(wire.to_dict(node.status_msg()), wire.json_schema("asv.status/v1"))

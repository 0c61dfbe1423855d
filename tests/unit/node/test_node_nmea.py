"""The node's raw NMEA path in-process: real captures into tracks, every line in the status,
tag-block times, relevance in the snapshot; the [datum] setting."""

import json
import math
import threading
import time
import tomllib

import pytest

from asv_autonomy.geo import Datum
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.feeds.ais import encode_position_nmea, mmsi_kind
from asv_autonomy.node.app import Node, node_datum, wait_for_ownship_datum
from asv_autonomy.node.config import ConfigError, parse_config
from asv_autonomy.interfaces.zenoh_util import free_port, loopback_config, open_session
from asv_autonomy.scenario import parse_scenario
from asv_autonomy.world.snapshot import OwnShipState

from node_fakes import SCENE_TOML, fake_core
from repo_paths import FIXTURES

FIX = FIXTURES / "ais"
VID = "testboat"


class _S:
    def __init__(self, b):
        self.payload = type("P", (), {"to_bytes": lambda s, b=b: b})()


def _node(**cfg):
    sc = parse_scenario(tomllib.loads(SCENE_TOML), "scene.toml")
    return Node(parse_config({"node": {"vessel_id": VID}, "goal": {"source": "none"}, **cfg}), scenario=sc,
                core=fake_core())


def test_capture_through_the_node_tracks_equal_gpsd_and_every_line_is_in_the_status():
    node = _node(ingest={"max_age_s": 1e9})
    raw = (FIX / "gpsd_fid55_head.log").read_bytes().splitlines()
    for i in range(0, len(raw), 17):                        # samples of 17 lines, as a bridge batches
        node._on_nmea(_S(b"\n".join(raw[i:i + 17])))
    exp = [json.loads(x) for x in (FIX / "gpsd_fid55_head.expected.jsonl").read_text().splitlines()]
    want = {o["mmsi"] for o in exp if o["type"] in (1, 2, 3, 18, 19) and mmsi_kind(o["mmsi"]) is not None
            and abs(o["lat"]) < 90 * 600000 and abs(o["lon"]) < 180 * 600000}
    assert {t.mmsi for t in node.store.targets()} == want and len(want) > 100
    st = node.status_msg()
    n = st.nmea
    assert n["lines"] == len(raw) == n["accepted"] + sum(n["rejected"].values()) + sum(n["ignored"].values()) \
        + n["pending"]
    assert st.received["nmea"] == n["accepted"] and st.rejected.get("bad_nmea", 0) == sum(n["rejected"].values())
    assert st.traffic["held"] == len(want)
    wire.validate("asv.status/v1", wire.to_dict(st))
    # a known vessel where gpsd put it (lat/lon in 1/600000 deg)
    o = next(o for o in exp if o["mmsi"] == 257169000)
    t = next(t for t in node.store.targets() if t.mmsi == 257169000)
    lat, lon = node.datum.to_wgs84(t.east_m, t.north_m)
    assert (lat, lon) == pytest.approx((o["lat"] / 600000, o["lon"] / 600000), abs=1e-6)


def test_tag_block_time_stamps_the_report_when_plausible():
    node = _node()
    lat, lon = node.datum.to_wgs84(60.0, 60.0)
    line = encode_position_nmea(244000001, lat, lon, 2.0, 90.0)[0]
    from pyais.messages import TagBlock
    now = time.time()
    old = TagBlock.create_str(source_station="r1", receiver_timestamp=str(int(now - 10)))
    node._on_nmea(_S(f"\\{old}\\{line}".encode()))
    t = next(t for t in node.store.targets() if t.mmsi == 244000001)
    assert node.clock.now_s() - t.stamp_s == pytest.approx(10.0, abs=1.5)
    ancient = TagBlock.create_str(source_station="r1", receiver_timestamp="1241544035")     # 2009: a replay
    line2 = encode_position_nmea(244000002, lat, lon, 2.0, 90.0)[0]
    node._on_nmea(_S(f"\\{ancient}\\{line2}".encode()))
    t2 = next(t for t in node.store.targets() if t.mmsi == 244000002)
    assert node.clock.now_s() - t2.stamp_s < 1.0
    n = node.status_msg().nmea
    assert n["tag_time_used"] == 1 and n["receipt_time_used"] == 1


def test_far_vessels_are_held_but_not_planned_with():
    node = _node()
    node.world.set_ownship(OwnShipState(0.0, 0.0, 0.0, 1.0, None, node.clock.now_s()))
    near = node.datum.to_wgs84(80.0, 80.0)
    far = node.datum.to_wgs84(30_000.0, 0.0)
    node._on_nmea(_S("\n".join(encode_position_nmea(244000011, *near, 0.0, 0.0)
                               + encode_position_nmea(244000012, *far, 3.0, 270.0)).encode()))
    ids = {t.track_id for t in node.store.relevant_targets(node.world.ownship(), node.clock.now_s(),
                                                            node.scenario.chart.bounds)}
    assert ids == {"ais:244000011"} and len(node.store) == 2
    assert node.status_msg().traffic["relevant"] == 1


def test_datum_from_the_config_rebases_the_scene():
    sc = parse_scenario(tomllib.loads(SCENE_TOML), "scene.toml")
    lat0, lon0 = sc.datum.to_wgs84(100.0, 50.0)
    node = _node(datum={"source": "config", "lat_deg": lat0, "lon_deg": lon0})
    assert node.datum == Datum(lat0, lon0)
    # the same land is in the same place on the earth
    for poly_old, poly_new in zip(sc.chart.land_polygons, node.scenario.chart.land_polygons):
        for (e0, n0), (e1, n1) in zip(poly_old.vertices_enu_m, poly_new.vertices_enu_m):
            assert node.datum.to_wgs84(e1, n1) == pytest.approx(sc.datum.to_wgs84(e0, n0), abs=1e-9)
    b0, b1 = sc.chart.bounds, node.scenario.chart.bounds
    assert b1.east_min_m == pytest.approx(b0.east_min_m - 100.0, abs=0.5) and b1.width_m <= b0.width_m + 1e-6
    with pytest.raises(ConfigError):
        parse_config({"datum": {"source": "config", "lat_deg": 95.0, "lon_deg": 0.0}})
    with pytest.raises(ConfigError):
        parse_config({"datum": {"source": "scenario", "lat_deg": 10.0}})
    with pytest.raises(ValueError, match="first own-ship fix"):
        node_datum(parse_config({"datum": {"source": "ownship"}}), sc)


@pytest.mark.integration
def test_datum_from_the_first_ownship_fix():
    port = free_port()
    cfg = parse_config({"node": {"vessel_id": VID}, "zenoh": {"mode": "client", "listen": [],
                                                               "connect": [f"tcp/127.0.0.1:{port}"]},
                        "datum": {"source": "ownship", "wait_s": 15.0}})
    with open_session(loopback_config("router", listen=[f"tcp/127.0.0.1:{port}"])) as router:
        stop = threading.Event()

        def publish():
            while not stop.is_set():
                router.put(keys.ownship_state(VID), b"{junk")
                router.put(keys.ownship_state(VID), wire.encode_ownship_state(
                    wire.OwnShipStateMsg(VID, time.time(), 55.6761234, 12.5683219, 10.0, 0.0)))
                stop.wait(0.1)
        th = threading.Thread(target=publish, daemon=True)
        th.start()
        try:
            d = wait_for_ownship_datum(cfg)
        finally:
            stop.set()
            th.join(2)
    assert d == Datum(55.6761234, 12.5683219)
    with pytest.raises(TimeoutError):
        wait_for_ownship_datum(parse_config({"node": {"vessel_id": VID}, "zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]},
                                             "datum": {"source": "ownship"}}), timeout_s=0.5)
    assert math.isfinite(d.lat_deg)

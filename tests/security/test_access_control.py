"""Who may publish what, against the deploy/ router (`service router`, pinned certificates, access
control) with the real node behind it, configured as deploy/etc/asv-autonomy/node.toml."""

from __future__ import annotations

import time
import tomllib
from collections import Counter

import pytest

from asv_autonomy.interfaces import keys, wire
from node_fakes import DATUM, SCENE_TOML, fake_core, wait_until
from pki import DEPLOY, client_config, station_config

pytestmark = pytest.mark.integration
VID = "asv1"


def _boat_node(tmp_path, keydir, endpoint: str):
    """deploy/etc/asv-autonomy/node.toml with these keys and this router, a test chart, no autopilot."""
    from asv_autonomy.node.app import Node
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.scenario import load_scenario
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE_TOML)
    text = (DEPLOY / "etc/asv-autonomy/node.toml").read_text().replace("/etc/asv-autonomy/keys", str(keydir))
    data = tomllib.loads(text)
    del data["mavlink"]
    data["node"]["scenario"] = str(scene)
    data["zenoh"]["connect"] = [endpoint]
    data["publish"] = {"risk_map": False, "status_period_s": 0.2}
    return Node(parse_config(data, "boat-node-test"), scenario=load_scenario(scene), core=fake_core())


def signed_by_the_operator(keydir, msg) -> bytes:
    """Signed with the operator key asv-provision-keys.sh made (keys/operator/operator-1.key)."""
    from asv_autonomy.interfaces.command_auth import load_operator_key, sign_message
    return sign_message(msg, *load_operator_key(keydir / "operator/operator-1.key"))


def operator_station_config(keydir, tmp_path, guard_port: int):
    """deploy/etc/asv-autonomy/zenoh-client-operator.json5 with these keys, the guard on loopback."""
    return station_config(keydir, tmp_path, guard_port, "zenoh-client-operator.json5")


def _radar(track_id: str, east_m: float) -> bytes:
    lat, lon = DATUM.to_wgs84(east_m, 100.0)
    return wire.encode_radar_track(wire.RadarTrackMsg(VID, time.time(), track_id, lat, lon, 0.0, 0.0))


def _ownship(east_m: float) -> bytes:
    lat, lon = DATUM.to_wgs84(east_m, 0.0)
    return wire.encode_ownship_state(wire.OwnShipStateMsg(VID, time.time(), lat, lon, 0.0, 0.0))


def test_only_the_right_identity_reaches_the_node_and_the_monitors(router, tmp_path):
    import zenoh
    kd = router.keydir
    node = _boat_node(tmp_path, kd, router.direct).start()
    plans: Counter = Counter()
    status_seen = []
    try:
        with zenoh.open(client_config(kd, "asv-sensors", router.direct)) as sensors, \
                zenoh.open(client_config(kd, "asv-telemetry", router.direct)) as telemetry, \
                zenoh.open(client_config(kd, "asv-monitor", router.guarded)) as monitor, \
                zenoh.open(client_config(kd, "asv-node", router.direct)) as node_id:
            monitor.declare_subscriber(keys.plan(VID), lambda s: plans.update([bytes(s.payload.to_bytes())]))
            monitor.declare_subscriber(keys.status(VID), lambda s: status_seen.append(1))
            # the node's own publications get through the router to a read-only monitor
            wait_until(lambda: status_seen, 10.0, "the node's status at the monitor")
            for i in range(10):
                sensors.put(keys.radar_track(VID, "ok1"), _radar("ok1", 10.0))          # allowed
                telemetry.put(keys.ownship_state(VID), _ownship(1.0))                   # allowed
                node_id.put(keys.plan(VID), b"plan-from-node")                          # allowed
                monitor.put(keys.radar_track(VID, "bad1"), _radar("bad1", 20.0))        # not a sensor
                telemetry.put(keys.ais_track(VID, 257000001), b"{}")                    # telemetry is not a sensor
                sensors.put(keys.ownship_state(VID), _ownship(50.0))                    # sensors may not fake own ship
                sensors.put(keys.plan(VID), b"plan-from-sensors")                       # only the node plans
                for who in (sensors, monitor, telemetry):
                    who.put(keys.goal_set(VID), b"{}")                                  # only the operator asks
                time.sleep(0.02)
            # a validly signed request is stopped at the router too when the identity may not ask
            hold = signed_by_the_operator(kd, wire.HoldRequestMsg(VID, time.time(), "mon-hold", "hold", "x"))
            assert not [r for r in monitor.get(keys.hold_set(VID), payload=hold, timeout=0.5) if r.ok]
            wait_until(lambda: node.received["radar"] >= 10 and node.received["ownship"] >= 10
                       and plans[b"plan-from-node"] >= 10, 10.0, "the allowed samples")
            time.sleep(0.5)      # anything denied but in flight would have arrived by now
        ids = {t.track_id for t in node.store.targets()}
        # the node got exactly the allowed samples (a denied one would be received or rejected) ...
        assert dict(node.received) == {"radar": 10, "ownship": 10}, dict(node.received)
        assert sum(node.rejected.values()) == 0, dict(node.rejected)
        assert any("ok1" in t for t in ids) and not any("bad1" in t for t in ids), ids
        assert node.world.ownship().east_m == pytest.approx(1.0, abs=0.01)
        assert node.world.hold_reason is None
        # ... and no plan but the node identity's reached the monitor
        assert set(plans) == {b"plan-from-node"}, plans
    finally:
        node.stop()


def test_the_operator_station_commands_the_node_as_deploy_readme_says(router, tmp_path, capsys):
    """deploy/README.md's operator: the provisioned operator key and the operator station's client
    config, through the accept guard: `asv-autonomy command hold`, then the monitor with
    --operator-key and --zenoh-config sees the vessel and resumes it from its page."""
    import argparse
    import http.client
    import json
    import zenoh
    from asv_autonomy.monitor import start_monitor
    from asv_autonomy.node import command_cli
    kd = router.keydir
    station = operator_station_config(kd, tmp_path, router.guard)
    key = kd / "operator/operator-1.key"
    node = _boat_node(tmp_path, kd, router.direct).start()
    try:
        parser = argparse.ArgumentParser()
        command_cli.configure_parser(parser)
        args = parser.parse_args(["hold", "--reason", "readme", "--key", str(key), "--zenoh-config", str(station)])
        assert command_cli.main(args) == 0, capsys.readouterr()
        assert "readme" in node.world.hold_reason
        with start_monitor(zenoh.Config.from_file(str(station)), [VID], operator_key=key) as mon:
            wait_until(lambda: mon.state.snapshot()["live"]["vessels"][VID]["status"], 10.0, "the node's status")
            conn = http.client.HTTPConnection("127.0.0.1", mon.port, timeout=10)
            host = f"127.0.0.1:{mon.port}"
            conn.request("GET", "/api/session", headers={"Host": host})
            token = json.loads(conn.getresponse().read())["csrf_token"]
            conn.request("POST", "/api/command", json.dumps({"action": "resume", "vessel_id": VID}),
                         {"Host": host, "Origin": f"http://{host}", "Content-Type": "application/json",
                          "X-CSRF-Token": token})
            reply = json.loads(conn.getresponse().read())
            conn.close()
        assert reply["accepted"], reply
        assert node.world.hold_reason is None
    finally:
        node.stop()

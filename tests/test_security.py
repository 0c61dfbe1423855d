"""Security on loopback: the deploy/ Zenoh router config (mutual TLS + access control)
with certificates from deploy/bin/asv-provision-keys.sh, and the real node behind it.

A denied publisher's samples never reach the node; only the node's identity may
publish plans; a certificate from another CA is not admitted.  The same access
control is also exercised without TLS (user/password authentication on plain TCP).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest

from asv_autonomy.node import keys, wire
from node_fakes import DATUM, SCENE_TOML, fake_core

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
VID = "asv1"

pytestmark = pytest.mark.integration


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(pred, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed (needed to issue throwaway certificates)")
    kd = tmp_path_factory.mktemp("keys")
    env = {**os.environ, "KEYDIR": str(kd)}
    r = subprocess.run(["sh", str(DEPLOY / "bin/asv-provision-keys.sh"), "tls"], env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    other = tmp_path_factory.mktemp("other-ca")        # a second, unrelated CA
    r = subprocess.run(["sh", str(DEPLOY / "bin/asv-provision-keys.sh"), "tls"],
                       env={**os.environ, "KEYDIR": str(other), "CLIENTS": "asv-sensors"},
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return kd, other


def _router_conf(kd: Path, port: int):
    import zenoh
    text = (DEPLOY / "etc/asv-autonomy/zenoh-router.json5").read_text()
    text = text.replace("/etc/asv-autonomy/keys", str(kd))
    text = text.replace('"tls/127.0.0.1:7447", "tls/192.168.2.10:7447"', f'"tls/127.0.0.1:{port}"')
    assert f"tls/127.0.0.1:{port}" in text
    return zenoh.Config.from_json5(text)


def _client_conf(kd: Path, cn: str, port: int):
    import zenoh
    text = (DEPLOY / "etc/asv-autonomy/zenoh-client-sensors.json5").read_text()
    text = text.replace("/etc/asv-autonomy/keys", str(kd)).replace("asv-sensors", cn)
    text = text.replace("tls/127.0.0.1:7447", f"tls/127.0.0.1:{port}")
    return zenoh.Config.from_json5(text)


def _radar(track_id: str, east_m: float) -> bytes:
    lat, lon = DATUM.to_wgs84(east_m, 100.0)
    return wire.encode_radar_track(wire.RadarTrackMsg(VID, time.time(), track_id, lat, lon, 0.0, 0.0))


def _node(tmp_path: Path, kd: Path, port: int):
    """The real node (fake planner) as the CN asv-node TLS client, configured like deploy/node.toml."""
    from asv_autonomy.node.app import Node
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.scenario import load_scenario
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE_TOML)
    boat = __import__("tomllib").loads((DEPLOY / "etc/asv-autonomy/node.toml").read_text())
    extra = {k: (v.replace("/etc/asv-autonomy/keys", str(kd)) if isinstance(v, str) else v)
             for k, v in boat["zenoh"]["extra"].items()}
    cfg = parse_config({
        "node": {"vessel_id": VID, "scenario": str(scene)},
        "zenoh": {**boat["zenoh"], "connect": [f"tls/127.0.0.1:{port}"], "extra": extra},
        "goal": {"source": "none"}, "publish": {"risk_map": False, "status_period_s": 0.2},
    }, "security-test")
    return Node(cfg, scenario=load_scenario(scene), core=fake_core())


def test_access_control_over_mutual_tls_keeps_denied_samples_from_the_node(tmp_path, pki):
    import zenoh
    kd, _ = pki
    port = _free_port()
    got: Counter = Counter()
    with zenoh.open(_router_conf(kd, port)):
        node = _node(tmp_path, kd, port).start()
        try:
            with zenoh.open(_client_conf(kd, "asv-sensors", port)) as sensors, \
                    zenoh.open(_client_conf(kd, "asv-monitor", port)) as monitor, \
                    zenoh.open(_client_conf(kd, "asv-node", port)) as node_id:
                monitor.declare_subscriber(keys.plan(VID), lambda s: got.update([bytes(s.payload.to_bytes())]))
                status_seen = []
                monitor.declare_subscriber(keys.status(VID), lambda s: status_seen.append(1))
                # the node's own publications get through the router to a read-only monitor
                assert _wait(lambda: status_seen, 10.0), "node status never reached the monitor"
                time.sleep(0.3)
                for i in range(20):
                    sensors.put(keys.radar_track(VID, "ok1"), _radar("ok1", 10.0))       # allowed
                    monitor.put(keys.radar_track(VID, "bad1"), _radar("bad1", 20.0))     # denied: not a sensor
                    node_id.put(keys.plan(VID), b"plan-from-node")                       # allowed
                    sensors.put(keys.plan(VID), b"plan-from-sensors")                    # denied
                    time.sleep(0.02)
                assert _wait(lambda: node.received["radar"] >= 20 and got[b"plan-from-node"] >= 20, 10.0), \
                    (dict(node.received), got)
                time.sleep(0.5)      # anything denied but in flight would have arrived by now
            ids = {t.track_id for t in node.store.targets()}
            # every radar sample the node got was the sensors' (never the monitor's) ...
            assert node.received["radar"] == 20 and sum(node.rejected.values()) == 0
            assert any("ok1" in t for t in ids) and not any("bad1" in t for t in ids), ids
            # ... and no plan but the node identity's reached the monitor
            assert got == Counter({b"plan-from-node": 20})
        finally:
            node.stop()


def test_certificate_from_another_ca_is_not_admitted(pki):
    import zenoh
    kd, other = pki
    port = _free_port()
    with zenoh.open(_router_conf(kd, port)):
        with pytest.raises(zenoh.ZError):
            # trusts our CA for the router, but presents a certificate from a foreign CA
            conf = _client_conf(other, "asv-sensors", port)
            conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(kd / "tls/ca.pem")))
            with zenoh.open(conf):
                pass
        with pytest.raises(zenoh.ZError):
            # no client certificate at all
            conf = _client_conf(kd, "asv-sensors", port)
            conf.insert_json5("transport/link/tls/enable_mtls", "false")
            conf.insert_json5("transport/link/tls/connect_certificate", "null")
            conf.insert_json5("transport/link/tls/connect_private_key", "null")
            with zenoh.open(conf):
                pass


def test_access_control_on_plain_tcp_with_user_password(tmp_path):
    """The router's ACL rules and policies, with usernames instead of certificate CNs."""
    import zenoh
    from asv_autonomy.node.zenoh_util import loopback_config, make_config
    router_acl = json.loads(zenoh.Config.from_file(str(DEPLOY / "etc/asv-autonomy/zenoh-router.json5"))
                            .get_json("access_control"))
    for s in router_acl["subjects"]:
        s["usernames"] = [s.pop("cert_common_names")[0]]
    users = tmp_path / "users.txt"
    users.write_text("".join(f"{s['usernames'][0]}:pw-{s['usernames'][0]}\n" for s in router_acl["subjects"])
                     + "intruder:pw-intruder\n")
    port = _free_port()
    rconf = make_config(loopback_config("router", listen=[f"tcp/127.0.0.1:{port}"], extra={
        "transport/auth/usrpwd/dictionary_file": str(users), "access_control": router_acl}))

    def client(user):
        return make_config(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"], extra={
            "transport/auth/usrpwd/user": user, "transport/auth/usrpwd/password": f"pw-{user}"}))

    got: Counter = Counter()
    with zenoh.open(rconf):
        with zenoh.open(client("asv-node")) as node, zenoh.open(client("asv-sensors")) as sensors, \
                zenoh.open(client("asv-telemetry")) as telemetry, zenoh.open(client("intruder")) as intruder:
            node.declare_subscriber(f"asv/@v1/{VID}/**", lambda s: got.update([(str(s.key_expr),
                                                                                 bytes(s.payload.to_bytes()))]))
            time.sleep(0.5)
            for _ in range(10):
                sensors.put(keys.ais_track(VID, 257000001), b"ok")
                telemetry.put(keys.ownship_state(VID), b"ok")
                intruder.put(keys.ais_track(VID, 257000001), b"bad")        # no subject at all
                telemetry.put(keys.ais_track(VID, 257000001), b"bad")       # a subject, but not a sensor
                sensors.put(keys.ownship_state(VID), b"bad")                # sensors may not fake own-ship state
                sensors.put(keys.goal_set(VID), b"bad")                     # ... nor set goals
                time.sleep(0.02)
            assert _wait(lambda: sum(got.values()) >= 20, 5.0), got
            time.sleep(0.5)
    assert got == Counter({(keys.ais_track(VID, 257000001), b"ok"): 10, (keys.ownship_state(VID), b"ok"): 10})


def _tls_node_toml(tmp_path, kd: Path) -> Path:
    p = tmp_path / "tls-node.toml"
    p.write_text(f"""
[node]
vessel_id = "{VID}"
scenario = "harbour"
[zenoh]
mode = "client"
listen = []
connect = ["tls/127.0.0.1:{_free_port()}"]
extra = {{ "transport/link/tls/root_ca_certificate" = "{kd}/tls/ca.pem", "transport/link/tls/enable_mtls" = true, "transport/link/tls/connect_certificate" = "{kd}/tls/asv-node.pem", "transport/link/tls/connect_private_key" = "{kd}/tls/asv-node-key.pem" }}
[publish]
risk_map = false
""")
    return p


def test_node_refuses_to_start_with_tls_enabled_but_files_missing(tmp_path, pki):
    import argparse
    from asv_autonomy.node import app
    parser = argparse.ArgumentParser()
    app.configure_parser(parser)
    kd, _ = pki
    ok = _tls_node_toml(tmp_path, kd)
    assert app.main(parser.parse_args(["--config", str(ok), "--check-config"])) == 0
    missing = _tls_node_toml(tmp_path, tmp_path / "no-keys-here")
    for extra in (["--check-config"], []):       # validation, and a real start: both refuse, before any I/O
        assert app.main(parser.parse_args(["--config", str(missing), *extra])) == 2

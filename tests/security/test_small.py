"""The smaller findings: liveliness tokens of others, the provisioning script and symlinks or
half-present keys, a forged log line, and `service router` refusing unsafe configs."""

from __future__ import annotations

import json
import logging
import time

import pytest

from asv_autonomy import service
from pki import DEPLOY, client_config, provision

ROUTER_JSON5 = DEPLOY / "etc/asv-autonomy/zenoh-router.json5"


def _watch_liveliness(session, key: str) -> list[str]:
    seen: list[str] = []
    session.liveliness().declare_subscriber(key, lambda s: seen.append(str(s.key_expr)), history=True)
    return seen


def _wait_for(pred, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not pred():
        time.sleep(0.05)
    return pred()


FORGED = ("asv/@v1/asv1/alive/node", "asv/@v1/asv1/alive/bridge", "asv/@v1/asv1/alive/sensors-x",
          "asv/@v1/asv1/alive/operator-x")


@pytest.mark.integration
def test_an_identity_cannot_declare_liveliness_for_other_processes(router):
    """The shipped router: a monitor's own token reaches the node, the ones it forges for the node,
    the bridge, a sensor or an operator do not.  (A subscriber must stay inside what the ACL lets it
    declare, asv/@v1/asv1/**: the router refuses a liveliness subscriber on asv/@v1/** outright.)"""
    import zenoh
    with zenoh.open(client_config(router.keydir, "asv-node", router.direct)) as node, \
            zenoh.open(client_config(router.keydir, "asv-sensors", router.direct)) as sensors, \
            zenoh.open(client_config(router.keydir, "asv-monitor", router.guarded)) as mon:
        seen = _watch_liveliness(node, "asv/@v1/asv1/alive/*")
        toks = [mon.liveliness().declare_token(k) for k in (*FORGED, "asv/@v1/asv1/alive/monitor-abc")]
        toks.append(sensors.liveliness().declare_token("asv/@v1/asv1/alive/sensors-ais"))
        allowed = {"asv/@v1/asv1/alive/monitor-abc", "asv/@v1/asv1/alive/sensors-ais"}
        assert _wait_for(lambda: allowed <= set(seen), 5.0), seen      # delivery works ...
        time.sleep(0.5)                                                # ... and anything else had time
        alive = {str(r.ok.key_expr) for r in node.liveliness().get("asv/@v1/asv1/alive/*", timeout=2.0) if r.ok}
        for t in toks:
            t.undeclare()
    assert set(seen) == allowed and alive == allowed, (seen, alive)


@pytest.mark.integration
def test_an_identity_cannot_declare_liveliness_for_another_vessel(pki):
    """No identity of asv1 may subscribe to another vessel's keys, so to show the monitor's ingress
    rule stops its tokens for vessel "ghost", the node gets a test-only extra right to watch every
    vessel: then that ingress rule is all that stands between the forged tokens and the node."""
    import zenoh
    from sec_util import free_port
    from pki import router_config_text
    port = free_port()
    conf = zenoh.Config.from_json5(router_config_text(pki, port, free_port()))
    acl = json.loads(conf.get_json("access_control"))
    acl["rules"].append({"id": "witness", "permission": "allow", "flows": ["ingress", "egress"],
                         "messages": ["liveliness_token", "declare_liveliness_subscriber", "liveliness_query"],
                         "key_exprs": ["asv/@v1/**"]})
    acl["policies"].append({"rules": ["witness"], "subjects": ["node"]})
    conf.insert_json5("access_control", json.dumps(acl))
    ep = f"tls/127.0.0.1:{port}"
    with zenoh.open(conf), zenoh.open(client_config(pki, "asv-node", ep)) as node, \
            zenoh.open(client_config(pki, "asv-monitor", ep)) as mon:
        seen = _watch_liveliness(node, "asv/@v1/**")
        toks = [mon.liveliness().declare_token(k) for k in
                ("asv/@v1/ghost/alive/node", "asv/@v1/ghost/alive/monitor-abc", "asv/@v1/asv1/alive/monitor-abc")]
        assert _wait_for(lambda: "asv/@v1/asv1/alive/monitor-abc" in seen, 5.0), seen
        time.sleep(0.5)
        for t in toks:
            t.undeclare()
    assert set(seen) == {"asv/@v1/asv1/alive/monitor-abc"}, seen


def test_provisioning_never_writes_through_a_symlink(tmp_path):
    kd = tmp_path / "keys"
    kd.mkdir(mode=0o700)
    target = tmp_path / "elsewhere"
    (kd / "mavlink-signing.key").symlink_to(target)           # dangling
    r = provision(kd, "mavlink")
    assert r.returncode != 0 and "symlink" in r.stderr
    assert not target.exists()


def test_provisioning_refuses_a_key_without_its_certificate(tmp_path):
    kd = tmp_path / "keys"
    assert provision(kd, "tls", CLIENTS="asv-operator").returncode == 0
    key = kd / "tls/asv-operator-key.pem"
    before = key.read_bytes()
    (kd / "tls/asv-operator.pem").unlink()
    r = provision(kd, "tls", CLIENTS="asv-operator")
    assert r.returncode != 0 and "exists without the other" in r.stderr
    assert key.read_bytes() == before


def test_a_newline_in_a_rejected_message_cannot_forge_a_log_line(caplog):
    from asv_autonomy.node.app import RejectLog
    from asv_autonomy.interfaces import wire
    payload = json.dumps({"schema": "asv.radar_track/v1", "x\nWARNING forged": 1}).encode()
    with pytest.raises(wire.WireError) as ei:
        wire.decode_radar_track(payload)
    with caplog.at_level(logging.WARNING):
        RejectLog(10.0)("radar", ei.value.reason, ei.value.detail)
    text = caplog.records[-1].getMessage()
    assert "\n" not in text and "forged" in text
    with pytest.raises(wire.WireError):          # an id with a trailing newline is not an id
        wire.decode_radar_track(json.dumps({"schema": "asv.radar_track/v1", "vessel_id": "asv1\n",
                                            "stamp_utc_s": 1.0, "frame": "wgs84", "track_id": "r1",
                                            "lat_deg": 0, "lon_deg": 0, "course_deg": 0, "speed_mps": 0}))


def _router_items(text: str):
    import zenoh
    conf = zenoh.Config.from_json5(text)
    whole = {k: json.loads(conf.get_json(k)) for k in ("transport", "access_control")}
    return service.zenoh_items(conf), whole


@pytest.mark.parametrize("change, why", [
    (('"tls/127.0.0.1:7447#', '"tcp/127.0.0.1:7447#'), "only tls/"),
    (("enable_mtls: true", "enable_mtls: false"), "enable_mtls"),
    (('enabled: true,\n    default_permission', 'enabled: false,\n    default_permission'), "access_control"),
    (("max_message_size: 131072", "max_message_size: 1073741824"), "max_message_size"),
    (("shared_memory: { enabled: false }", "shared_memory: { enabled: true }"), "shared_memory"),
    (('"tls/127.0.0.1:7447#', '"tls/0:7447#'), "wildcard"),
    (("tls_handshake_timeout_ms=2000\",\n", "tls_handshake_timeout_ms=20000\",\n"), "tls_handshake_timeout_ms"),
])
def test_service_router_refuses_unsafe_configs(change, why):
    text = ROUTER_JSON5.read_text()
    assert change[0] in text
    items, whole = _router_items(text.replace(change[0], change[1], 1))
    assert any(why in p for p in service.router_config_problems(items, whole))


def test_service_router_accepts_the_shipped_config_with_keys(pki, tmp_path):
    from pki import router_config_text
    items, whole = _router_items(router_config_text(pki, 17447, 17448))
    assert service.router_config_problems(items, whole) == []


def test_service_router_refuses_a_ca_or_an_unknown_identity_in_the_pins(pki, tmp_path):
    from pki import router_config_text
    bad = tmp_path / "admitted.pem"
    bad.write_bytes((pki / "tls/admitted.pem").read_bytes() + (pki / "tls/ca.pem").read_bytes())
    text = router_config_text(pki, 17447, 17448).replace(str(pki / "tls/admitted.pem"), str(bad))
    problems = service.router_config_problems(*_router_items(text))
    assert any("is a CA certificate" in p for p in problems), problems
    other = tmp_path / "k2"
    assert provision(other, "tls", CLIENTS="asv-stranger").returncode == 0
    text = router_config_text(pki, 17447, 17448).replace(str(pki / "tls/admitted.pem"), str(other / "tls/admitted.pem"))
    problems = service.router_config_problems(*_router_items(text))
    assert any("asv-stranger" in p and "no access-control subject" in p for p in problems), problems


def test_run_refuses_a_tls_config_whose_files_are_missing(pki, tmp_path):
    """`asv-autonomy run` (not only `service node`): --check-config and a real start both refuse, exit 2,
    before any I/O, when the certificates the config names are not there."""
    import argparse
    from asv_autonomy.node import app
    from sec_util import free_port
    parser = argparse.ArgumentParser()
    app.configure_parser(parser)

    def node_toml(keydir):
        p = tmp_path / f"tls-node-{keydir.name}.toml"
        p.write_text(f"""
[node]
vessel_id = "asv1"
scenario = "harbour"
[zenoh]
mode = "client"
listen = []
connect = ["tls/127.0.0.1:{free_port()}"]
extra = {{ "transport/link/tls/root_ca_certificate" = "{keydir}/tls/ca.pem", "transport/link/tls/enable_mtls" = true, "transport/link/tls/connect_certificate" = "{keydir}/tls/asv-node.pem", "transport/link/tls/connect_private_key" = "{keydir}/tls/asv-node-key.pem" }}
[publish]
risk_map = false
""")
        return p
    assert app.main(parser.parse_args(["--config", str(node_toml(pki)), "--check-config"])) == 0
    missing = node_toml(tmp_path / "no-keys-here")
    for extra in (["--check-config"], []):
        assert app.main(parser.parse_args(["--config", str(missing), *extra])) == 2

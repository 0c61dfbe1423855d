"""Monitor commands over HTTP: read-only without an operator key; with one, signed goal / hold /
resume reach the real node, and cross-site requests (no or foreign Origin, a DNS-rebinding Host,
no or wrong CSRF token, a form post, an oversized body) are refused before anything is signed."""

from __future__ import annotations

import http.client
import json

import pytest

from asv_autonomy.monitor import start_monitor
from asv_autonomy.interfaces.command_auth import KeyFileError, write_new_keyring
from node_fakes import DATUM, OPERATOR_KEYS_FILE, SCENE_TOML, loopback_node

pytestmark = pytest.mark.integration
VID = "testboat"


def request(mon, method, path, body=None, headers=None):
    """(status, parsed JSON or raw bytes, headers) of one HTTP request, with exactly these headers."""
    conn = http.client.HTTPConnection("127.0.0.1", mon.port, timeout=10)
    try:
        conn.request(method, path, body=body, headers={"Host": f"127.0.0.1:{mon.port}", **(headers or {})})
        r = conn.getresponse()
        raw = r.read()
        try:
            return r.status, json.loads(raw), r.headers
        except ValueError:
            return r.status, raw, r.headers
    finally:
        conn.close()


def page_headers(mon, token, **over):
    """What the monitor page's fetch() sends."""
    h = {"Origin": f"http://127.0.0.1:{mon.port}", "Content-Type": "application/json", "X-CSRF-Token": token,
         "Sec-Fetch-Site": "same-origin"}
    h.update(over)
    return {k: v for k, v in h.items() if v is not None}


def post(mon, cmd, headers):
    return request(mon, "POST", "/api/command", json.dumps(cmd).encode(), headers)


@pytest.fixture
def node_and_scene(tmp_path):
    scene = tmp_path / "monitor-scene.toml"
    scene.write_text(SCENE_TOML)
    with loopback_node(tmp_path, VID) as (node, port):
        yield node, port, scene


def monitor(port, scene, **kw):
    return start_monitor({"mode": "client", "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}, [VID],
                         scenario=str(scene), **kw)


def test_without_an_operator_key_the_monitor_is_read_only(node_and_scene):
    node, port, scene = node_and_scene
    with monitor(port, scene) as mon:
        code, info, _ = request(mon, "GET", "/api/session")
        assert code == 200 and info == {"commands": False}
        code, reply, _ = post(mon, {"action": "hold", "vessel_id": VID}, page_headers(mon, "anything"))
        assert code == 403 and "read-only" in reply["error"]
    assert node.world.hold_reason is None and node.received["hold"] == 0


def test_signed_goal_hold_and_resume_from_the_page_reach_the_node(node_and_scene):
    node, port, scene = node_and_scene
    with monitor(port, scene, operator_key=OPERATOR_KEYS_FILE) as mon:
        code, info, _ = request(mon, "GET", "/api/session")
        assert code == 200 and info["commands"] and info["key_id"] == "test-operator"
        token = info["csrf_token"]
        assert len(token) >= 32
        code, reply, _ = post(mon, {"action": "hold", "vessel_id": VID}, page_headers(mon, token))
        assert code == 200 and reply["accepted"], reply
        assert "monitor" in node.world.hold_reason
        code, reply, _ = post(mon, {"action": "resume", "vessel_id": VID}, page_headers(mon, token))
        assert code == 200 and reply["accepted"] and node.world.hold_reason is None
        # a point picked on the map: ENU metres in the frame of the datum the page drew
        datum = {"lat_deg": DATUM.lat_deg, "lon_deg": DATUM.lon_deg}
        code, reply, _ = post(mon, {"action": "goal", "vessel_id": VID, "east_m": 20.0, "north_m": 180.0,
                                    "datum": datum}, page_headers(mon, token))
        assert code == 200 and reply["accepted"], reply
        route = node.world.route()
        assert route.goal_id == reply["request_id"]
        # the node converts the WGS84 waypoint back into its own frame: the same point
        assert route.waypoints_enu_m[0] == pytest.approx((20.0, 180.0), abs=0.01)
        # a route picked on the map, point by point
        pts = [{"east_m": 20.0, "north_m": 120.0}, {"east_m": 40.0, "north_m": 170.0}]
        code, reply, _ = post(mon, {"action": "route", "vessel_id": VID, "points": pts, "datum": datum},
                              page_headers(mon, token))
        assert code == 200 and reply["accepted"], reply
        route = node.world.route()
        assert route.goal_id == reply["request_id"]
        assert [tuple(w) for w in route.waypoints_enu_m] == [pytest.approx((20.0, 120.0), abs=0.01),
                                                            pytest.approx((40.0, 170.0), abs=0.01)]
        # a goal on land is signed and sent, and the node's refusal comes back with its reason
        code, reply, _ = post(mon, {"action": "goal", "vessel_id": VID, "east_m": 150.0, "north_m": 150.0,
                                    "datum": datum}, page_headers(mon, token))
        assert code == 200 and not reply["accepted"] and reply["reason"]


def test_cross_site_and_malformed_requests_are_refused_before_signing(node_and_scene):
    node, port, scene = node_and_scene
    with monitor(port, scene, operator_key=OPERATOR_KEYS_FILE) as mon:
        token = request(mon, "GET", "/api/session")[1]["csrf_token"]
        hold = {"action": "hold", "vessel_id": VID}
        other = f"http://evil.example:{mon.port}"
        for headers, status in (
                (page_headers(mon, token, Origin=None), 403),                          # no Origin
                (page_headers(mon, token, Origin="http://evil.example"), 403),         # another site
                (page_headers(mon, token, Origin="null"), 403),                        # sandboxed frame
                ({**page_headers(mon, token, Origin=other), "Host": f"evil.example:{mon.port}"}, 403),  # rebinding
                (page_headers(mon, token, **{"X-CSRF-Token": None}), 403),
                (page_headers(mon, ("y" if token[0] == "x" else "x") + token[1:]), 403),   # one character off
                (page_headers(mon, token, **{"Sec-Fetch-Site": "cross-site"}), 403),
                (page_headers(mon, token, **{"Content-Type": "text/plain"}), 415),     # what a <form> can send
        ):
            code, reply, _ = post(mon, hold, headers)
            assert code == status and reply["error"], (headers, code, reply)
        code, _, _ = request(mon, "POST", "/api/command", b"{" + b" " * 5000 + b"}", page_headers(mon, token))
        assert code == 413
        # a DNS-rebinding page cannot read the token either
        code, reply, _ = request(mon, "GET", "/api/session", headers={"Host": f"evil.example:{mon.port}"})
        assert code == 403 and "csrf_token" not in reply
        # well-formed but wrong: a clear reason, nothing sent
        for cmd, why in (({"action": "launch", "vessel_id": VID}, "action"),
                         ({"action": "hold", "vessel_id": "other"}, "not one this monitor watches"),
                         ({"action": "hold", "vessel_id": "a/b"}, "not a valid key chunk"),
                         ({"action": "goal", "vessel_id": VID, "east_m": 1.0, "north_m": 2.0,
                           "datum": {"lat_deg": 1.0, "lon_deg": 2.0}}, "datum changed"),
                         ({"action": "goal", "vessel_id": VID, "east_m": "1", "north_m": 2.0}, "finite number"),
                         ({"action": "hold", "vessel_id": VID, "extra": 1}, "unknown fields"),
                         ({"action": "route", "vessel_id": VID, "points": []}, "1 to 50 waypoints"),
                         ({"action": "route", "vessel_id": VID, "points": [{"east_m": 1.0, "north_m": 2.0,
                                                                            "up_m": 3.0}]}, "points[0]"),
                         ({"action": "route", "vessel_id": VID, "points": [{"east_m": 1.0, "north_m": 2.0}] * 51},
                          "1 to 50 waypoints")):
            code, reply, _ = post(mon, cmd, page_headers(mon, token))
            assert code == 400 and why in reply["error"], (cmd, reply)
        code, reply, _ = request(mon, "POST", "/api/command", b"not json", page_headers(mon, token))
        assert code == 400 and "JSON" in reply["error"]
        # the page itself may not be framed by another site
        code, _, headers = request(mon, "GET", "/")
        assert code == 200 and headers["X-Frame-Options"] == "DENY"
    assert node.world.hold_reason is None
    assert node.received["hold"] == 0 and sum(node.rejected.values()) == 0     # the node never heard of them


def test_a_key_the_node_does_not_know_gets_the_nodes_refusal(node_and_scene, tmp_path):
    node, port, scene = node_and_scene
    key = tmp_path / "stranger.key"
    write_new_keyring(key, "stranger")
    with monitor(port, scene, operator_key=key) as mon:
        token = request(mon, "GET", "/api/session")[1]["csrf_token"]
        code, reply, _ = post(mon, {"action": "hold", "vessel_id": VID}, page_headers(mon, token))
    assert code == 200 and not reply["accepted"] and reply["reason"].startswith("unknown_key")
    assert node.world.hold_reason is None and node.rejected["unknown_key"] == 1


def test_a_bad_operator_key_is_a_clear_error_before_anything_opens(tmp_path, capsys):
    import argparse
    from asv_autonomy.monitor import app
    key = tmp_path / "loose.key"
    write_new_keyring(key, "op")
    key.chmod(0o644)
    with pytest.raises(KeyFileError, match="0600"):
        start_monitor({"mode": "client", "connect/endpoints": ["tcp/127.0.0.1:9"]}, operator_key=key)
    parser = argparse.ArgumentParser()
    app.configure_parser(parser)
    assert app.main(parser.parse_args(["--operator-key", str(key), "--port", "0"])) == 2
    assert "0600" in capsys.readouterr().err
    with pytest.raises(ValueError, match="replay"):
        start_monitor(replay_path=tmp_path / "x.jsonl", operator_key=OPERATOR_KEYS_FILE)

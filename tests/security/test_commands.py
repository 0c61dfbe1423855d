"""Commands with authority: goal, route, clear, hold and resume only signed with a known operator
key, fresh and once; refused and counted otherwise, on a plain loopback config too."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from asv_autonomy.interfaces import command_auth as ca
from asv_autonomy.interfaces import keys, wire
import node_fakes
from node_fakes import DATUM, OPERATOR_KEY, OPERATOR_KEY_ID, OPERATOR_KEYS_FILE, SCENE_TOML, fake_core, signed

ROOT = Path(__file__).resolve().parents[2]
VID = "testboat"


def _goal(gid="g1", e=0.0, n=150.0, vid=VID):
    lat, lon = DATUM.to_wgs84(e, n)
    return wire.GoalRequestMsg(vid, time.time(), gid, (wire.Waypoint(float(lat), float(lon)),))


def test_interfaces_test_vector():
    """interfaces/commands.md's vector: another language can check its implementation against it."""
    env = json.loads((ROOT / "interfaces/examples/signed_request.json").read_text())
    key = bytes.fromhex("00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff")
    canon = ca.canonical_bytes(env["vessel_id"], env["key_id"], env["nonce"], env["issued_ms"], env["expires_ms"],
                               env["body_schema"], env["body"])
    assert canon.startswith(b"asv.signed_request/v1\nasv1\noperator-1\n0123456789abcdef0123456789abcdef\n"
                            b"1765500000000\n1765500010000\nasv.goal_request/v1\neyJ2")
    assert ca.mac_hex(key, canon) == env["mac"] == "d28872f3094c2cbfd36b8c2eb2af00265b7fcfc73a472272dba2dbe3bfc40ee0"
    doc = (ROOT / "interfaces/commands.md").read_text()
    assert env["mac"] in doc


def _verifier(now, **kw):
    return ca.Verifier({OPERATOR_KEY_ID: OPERATOR_KEY}, VID, now_utc_s=lambda: now[0], started_utc_s=now[0], **kw)


@pytest.mark.parametrize("case, reason", [
    ("unsigned", "unsigned"), ("unknown_key", "unknown_key"), ("bad_mac", "bad_mac"), ("expired", "expired"),
    ("future", "not_yet_valid"), ("too_long", "validity_too_long"), ("before_start", "issued_before_start"),
    ("wrong_body", "wrong_request"), ("other_vessel", "vessel_mismatch"),
])
def test_verifier_refuses_by_reason(case, reason):
    now = [1_800_000_000.0]
    v = _verifier(now)
    t = now[0]
    body = wire.encode(_goal())
    if case == "unsigned":
        payload = body
    elif case == "unknown_key":
        payload = ca.sign(body, "asv.goal_request/v1", VID, "stranger", OPERATOR_KEY, now_utc_s=t)
    elif case == "bad_mac":
        payload = ca.sign(body, "asv.goal_request/v1", VID, OPERATOR_KEY_ID, b"\1" * 32, now_utc_s=t)
    elif case == "expired":
        payload = ca.sign(body, "asv.goal_request/v1", VID, OPERATOR_KEY_ID, OPERATOR_KEY, now_utc_s=t - 20, validity_s=10)
    elif case == "future":
        payload = ca.sign(body, "asv.goal_request/v1", VID, OPERATOR_KEY_ID, OPERATOR_KEY, now_utc_s=t + 60)
    elif case == "too_long":
        payload = ca.sign(body, "asv.goal_request/v1", VID, OPERATOR_KEY_ID, OPERATOR_KEY, now_utc_s=t, validity_s=3600)
    elif case == "before_start":
        payload = ca.sign(body, "asv.goal_request/v1", VID, OPERATOR_KEY_ID, OPERATOR_KEY, now_utc_s=t - 8, validity_s=20)
    elif case == "wrong_body":
        payload = ca.sign(body, "asv.hold_request/v1", VID, OPERATOR_KEY_ID, OPERATOR_KEY, now_utc_s=t)
    else:
        payload = ca.sign(wire.encode(_goal(vid="other")), "asv.goal_request/v1", "other", OPERATOR_KEY_ID,
                          OPERATOR_KEY, now_utc_s=t)
    with pytest.raises(wire.WireError) as ei:
        v.verify(payload, "asv.goal_request/v1")
    assert ei.value.reason == reason


def test_tampering_with_any_signed_field_breaks_the_mac():
    now = [1_800_000_000.0]
    payload = json.loads(ca.sign(wire.encode(_goal()), "asv.goal_request/v1", VID, OPERATOR_KEY_ID, OPERATOR_KEY,
                                 now_utc_s=now[0]))
    for field, value in (("nonce", "f" * 32), ("issued_ms", payload["issued_ms"] + 1),
                         ("expires_ms", payload["expires_ms"] + 1000), ("body", payload["body"][:-4] + "AAA=")):
        bad = dict(payload, **{field: value})
        with pytest.raises(wire.WireError) as ei:
            _verifier(now).verify(json.dumps(bad).encode(), "asv.goal_request/v1")
        assert ei.value.reason == "bad_mac", field


def test_replay_refused_and_nonce_memory_bounded():
    now = [1_800_000_000.0]
    v = _verifier(now, max_nonces=3)
    p = ca.sign(wire.encode(_goal()), "asv.goal_request/v1", VID, OPERATOR_KEY_ID, OPERATOR_KEY, now_utc_s=now[0])
    assert v.verify(p, "asv.goal_request/v1").body
    for dt in (0.0, 5.0, 14.0):            # within its validity + skew: a replay at any time is refused
        now[0] = 1_800_000_000.0 + dt
        with pytest.raises(wire.WireError) as ei:
            v.verify(p, "asv.goal_request/v1")
        assert ei.value.reason == "replayed"
    now[0] = 1_800_000_000.0 + 16          # after it: expired, never accepted again
    with pytest.raises(wire.WireError) as ei:
        v.verify(p, "asv.goal_request/v1")
    assert ei.value.reason == "expired"
    fresh = [ca.sign(wire.encode(_goal()), "asv.goal_request/v1", VID, OPERATOR_KEY_ID, OPERATOR_KEY,
                     now_utc_s=now[0]) for _ in range(4)]
    for p in fresh[:3]:
        v.verify(p, "asv.goal_request/v1")
    with pytest.raises(wire.WireError) as ei:
        v.verify(fresh[3], "asv.goal_request/v1")
    assert ei.value.reason == "rate_limited"


def test_key_files_are_checked(tmp_path):
    f = tmp_path / "k"
    ring = ca.write_new_keyring(f, "op-1")
    assert ca.load_keyring(f) == ring and len(ring["op-1"]) == 32
    with pytest.raises(FileExistsError):
        ca.write_new_keyring(f, "op-2")
    link = tmp_path / "dangling"
    link.symlink_to(tmp_path / "nowhere")
    with pytest.raises(OSError):
        ca.write_new_keyring(link, "op-3")
    assert not (tmp_path / "nowhere").exists()
    f.chmod(0o644)
    with pytest.raises(ca.KeyFileError, match="0600"):
        ca.load_keyring(f)
    g = tmp_path / "g"
    g.write_text("op-1 nothex\n")
    g.chmod(0o600)
    with pytest.raises(ca.KeyFileError, match="64 hex"):
        ca.load_keyring(g)


# --------------------------------------------------------------------------- the node over Zenoh, no TLS
@pytest.fixture
def loopback_node(tmp_path):
    with node_fakes.loopback_node(tmp_path, VID) as node_port:
        yield node_port


@pytest.mark.integration
def test_anonymous_goal_route_and_replay_are_refused_over_zenoh(loopback_node):
    from asv_autonomy.interfaces.zenoh_util import loopback_config, open_session
    node, port = loopback_node

    def ask(key, payload):
        replies = list(s.get(key, payload=payload, timeout=1.5))
        # one decision, and the query finished with it: no timeout error after a refusal
        assert len(replies) == 1 and replies[0].ok is not None, [(r.ok, r.err) for r in replies]
        return wire.decode_goal_reply(replies[0].ok.payload.to_bytes())

    with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as s:
        # an anonymous client: plain goal, 1000-waypoint route, a forged MAC -- none has authority
        assert not ask(keys.goal_set(VID), wire.encode(_goal("anon"))).accepted
        lat, lon = DATUM.to_wgs84(0.0, 150.0)
        route = wire.GoalRequestMsg(VID, time.time(), "long", tuple(wire.Waypoint(lat, lon) for _ in range(1000)))
        assert not ask(keys.goal_set(VID), wire.encode(route)).accepted
        forged = ca.sign(wire.encode(_goal("forged")), "asv.goal_request/v1", VID, OPERATOR_KEY_ID, b"\0" * 32)
        assert ask(keys.goal_set(VID), forged).reason.startswith("bad_mac")
        assert node.world.route() is None
        # the operator's signed goal is accepted; captured and replayed, it is refused
        good = signed(_goal("op"))
        assert ask(keys.goal_set(VID), good).accepted and node.world.route().goal_id == "op"
        node.world.clear_route()
        rep = ask(keys.goal_set(VID), good)
        assert not rep.accepted and rep.reason.startswith("replayed") and node.world.route() is None
        # hold and resume
        rep = ask(keys.hold_set(VID), signed(wire.HoldRequestMsg(VID, time.time(), "h1", "hold", "test")))
        assert rep.accepted and node.world.hold_reason and "test" in node.world.hold_reason
        assert not ask(keys.hold_set(VID), wire.encode(wire.HoldRequestMsg(VID, time.time(), "h2", "resume"))).accepted
        assert node.world.hold_reason is not None                  # the unsigned resume changed nothing
        assert ask(keys.hold_set(VID), signed(wire.HoldRequestMsg(VID, time.time(), "h3", "resume"))).accepted
        assert node.world.hold_reason is None
    for reason in ("unsigned", "bad_mac", "replayed"):
        assert node.rejected[reason] >= 1, dict(node.rejected)


def test_operator_hold_holds_the_vehicle_and_resume_plans_again():
    import tomllib
    from asv_autonomy.node.app import Node
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.node.vehicle import NullVehicle
    from asv_autonomy.scenario import parse_scenario
    from asv_autonomy.world.snapshot import OwnShipState
    sc = parse_scenario(tomllib.loads(SCENE_TOML), "scene.toml")
    vehicle = NullVehicle()
    node = Node(parse_config({"node": {"vessel_id": VID}, "command": {"keys_file": OPERATOR_KEYS_FILE},
                              "publish": {"risk_map": False}}), scenario=sc, vehicle=vehicle, core=fake_core())

    def step():
        node.world.set_ownship(OwnShipState(0.0, 0.0, 0.0, 0.0, None, node.clock.now_s()))
        node.replanner.step()
    step()
    assert node.replanner.state == "tracking"
    assert node.handle_hold(signed(wire.HoldRequestMsg(VID, time.time(), "h1", "hold", "swimmer"))).accepted
    step()
    assert node.replanner.state == "holding" and "swimmer" in node.replanner.reason
    assert node.replanner.served is None and vehicle.holding
    assert node.handle_hold(signed(wire.HoldRequestMsg(VID, time.time(), "h2", "resume"))).accepted
    step()
    assert node.replanner.state == "tracking" and not vehicle.holding


@pytest.mark.integration
def test_command_cli_signs_what_the_node_accepts_and_reports_a_refusal(loopback_node, tmp_path, capsys):
    import argparse
    from asv_autonomy.node import command_cli
    node, port = loopback_node
    parser = argparse.ArgumentParser()
    command_cli.configure_parser(parser)

    def run(*argv):
        return command_cli.main(parser.parse_args([*argv, "--vessel-id", VID, "--connect", f"tcp/127.0.0.1:{port}",
                                                   "--timeout-s", "3"]))
    assert run("hold", "--key", OPERATOR_KEYS_FILE, "--reason", "from the cli") == 0
    assert "accepted" in capsys.readouterr().out and "from the cli" in node.world.hold_reason
    stranger = tmp_path / "stranger.key"
    assert command_cli.main(parser.parse_args(["new-key", "--key-id", "stranger", "--out", str(stranger)])) == 0
    assert (stranger.stat().st_mode & 0o777) == 0o600
    capsys.readouterr()
    assert run("resume", "--key", str(stranger)) == 1                     # a key the node does not know
    assert "refused" in capsys.readouterr().out and node.world.hold_reason is not None
    lat, lon = DATUM.to_wgs84(0.0, 150.0)
    assert run("goal", f"{lat}", f"{lon}", "--key", OPERATOR_KEYS_FILE, "--id", "cli-goal") == 0
    assert node.world.route().goal_id == "cli-goal"
    assert run("goal", "1", "--key", OPERATOR_KEYS_FILE) == 2               # bad input: a clear error, no traceback
    assert "goal needs LAT LON" in capsys.readouterr().err

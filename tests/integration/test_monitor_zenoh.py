"""Monitor over real Zenoh sessions on loopback: the contract alone drives it.

A stand-in "node" session listens on a free 127.0.0.1 port (the node is the hub,
as in the shipped config); the monitor connects to it as a client.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest
import zenoh

from zenoh_wait import wait_subscribed

from asv_autonomy.monitor import start_monitor
from asv_autonomy.monitor.bus import ZenohIngest, make_config
from asv_autonomy.monitor.record import Replayer, ZenohSink, read_recording, start_recorder
from asv_autonomy.monitor.state import MonitorState
from asv_autonomy.monitor.synthetic import SyntheticVessel
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.scenario import load_scenario
from repo_paths import REPO

pytestmark = pytest.mark.integration


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def hub_config(port: int) -> zenoh.Config:
    return make_config({"mode": "peer", "listen/endpoints": [f"tcp/127.0.0.1:{port}"],
                        "transport/link/tx/lease": 1000})


def client_inserts(port: int) -> dict:
    return {"mode": "client", "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}


def wait_for(pred, timeout_s=10.0, what="condition"):
    end = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < end:
        try:
            last = pred()
            if last:
                return last
        except (KeyError, TypeError, IndexError):
            pass
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


def api(url: str) -> dict:
    with urllib.request.urlopen(url + "api/state", timeout=5) as r:
        return json.loads(r.read())


def publish(session, samples):
    for k, p, e in samples:
        session.put(k, p, encoding=e)


@pytest.fixture(scope="module")
def harbour():
    return load_scenario("harbour")


@pytest.fixture
def hub():
    port = free_port()
    s = zenoh.open(hub_config(port))
    try:
        yield port, s
    finally:
        s.close()


def test_make_config_defaults_are_loopback_safe():
    conf = make_config({"mode": "client", "connect/endpoints": ["tcp/127.0.0.1:1"]})
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
    # zenoh's own default listens on every interface ("tcp/[::]:0"); ours listens nowhere
    assert json.loads(conf.get_json("listen/endpoints")) == []
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1"]


def test_live_view_from_contract_messages(hub, harbour):
    port, node = hub
    sv = SyntheticVessel(harbour)
    token = node.liveliness().declare_token(keys.alive("asv1", "node"))
    with start_monitor(client_inserts(port), ["asv1"], scenario="harbour") as mon:
        wait_for(lambda: api(mon.url)["live"]["vessels"]["asv1"]["online"], what="node liveliness")
        publish(node, sv.samples(2.0))
        # every key is decoded independently (keep-latest per key): wait for all of them
        snap = wait_for(lambda: (s := api(mon.url))["risk/asv1"]["risk"] and s["plan/asv1"]["plan"]
                        and s["live"]["vessels"]["asv1"]["status"] and s["live"]["vessels"]["asv1"]["targets"] and s,
                        what="plan, risk map, status and targets")
        live = snap["live"]["vessels"]["asv1"]
        assert live["ownship"] is not None and [t["id"] for t in live["targets"]] == ["257000001"]
        assert live["status"]["state"] == "tracking" and live["status"]["rejected"] == {"stamp_past": 2}
        assert snap["plan/asv1"]["plan"]["plan_id"] == "plan-0000"
        assert snap["chart"]["chart"]["name"] == "harbour"
        # updates flow: a later sample moves the ship and brings the next plan
        publish(node, sv.samples(11.0))
        e, n, _ = sv.ownship_enu(11.0)
        wait_for(lambda: api(mon.url)["plan/asv1"]["previous"]["plan_id"] == "plan-0000", what="second plan")
        own = api(mon.url)["live"]["vessels"]["asv1"]["ownship"]
        assert (own["east_m"], own["north_m"]) == pytest.approx((e, n), abs=0.02)
        # node restarts: token goes (NODE OFFLINE alarm), comes back (resumes)
        token.undeclare()
        wait_for(lambda: "node_offline" in {a["id"] for a in api(mon.url)["live"]["vessels"]["asv1"]["alarms"]},
                 what="offline")
        token = node.liveliness().declare_token(keys.alive("asv1", "node"))
        publish(node, sv.samples(12.0))
        live = wait_for(lambda: (v := api(mon.url)["live"]["vessels"]["asv1"])["online"] and v, what="back online")
        assert live["node_restarts"] == 1
        assert [a for a in live["alarms"] if a["level"] != "caution"] == []
    token.undeclare()


def test_quick_node_restart_is_not_lost(hub, harbour):
    port, node = hub
    token = node.liveliness().declare_token(keys.alive("asv1", "node"))
    with start_monitor(client_inserts(port), ["asv1"], scenario=harbour) as mon:
        wait_for(lambda: api(mon.url)["live"]["vessels"]["asv1"]["online"], what="online")
        token.undeclare()
        token = node.liveliness().declare_token(keys.alive("asv1", "node"))   # back at once
        live = wait_for(lambda: (v := api(mon.url)["live"]["vessels"]["asv1"])["node_restarts"] == 1 and v,
                        what="restart counted")
        assert live["online"]
    token.undeclare()


def test_killed_node_session_goes_offline_after_lease(harbour):
    """The node process dies (its session closes without undeclaring): offline via the transport."""
    port = free_port()
    node = zenoh.open(hub_config(port))
    try:
        token = node.liveliness().declare_token(keys.alive("asv1", "node"))  # noqa: F841 - dropped = undeclared
        with start_monitor(client_inserts(port), None, scenario=harbour) as mon:
            wait_for(lambda: api(mon.url)["live"]["vessels"]["asv1"]["online"], what="online")
            node.close()
            wait_for(lambda: not api(mon.url)["live"]["vessels"]["asv1"]["online"], timeout_s=15, what="offline")
    finally:
        if not node.is_closed():
            node.close()


def test_current_plan_is_fetched_when_monitor_starts_late(hub, harbour):
    port, node = hub
    sv = SyntheticVessel(harbour)
    plan = sv.plan(30.0)

    def on_query(q):
        q.reply(keys.plan_current("asv1"), wire.encode(plan), encoding=wire.zenoh_encoding(plan.schema))

    qb = node.declare_queryable(keys.plan_current("asv1"), on_query)
    try:
        with start_monitor(client_inserts(port), ["asv1"], scenario=harbour) as mon:
            got = wait_for(lambda: api(mon.url)["plan/asv1"]["plan"], what="plan from plan/current")
            assert got["plan_id"] == plan.plan_id
    finally:
        qb.undeclare()


def test_several_vessels_all_or_one(hub, harbour):
    port, node = hub
    a, b = SyntheticVessel(harbour, "asv1"), SyntheticVessel(harbour, "asv2")
    with start_monitor(client_inserts(port), None, scenario=harbour) as every, \
            start_monitor(client_inserts(port), ["asv2"], scenario=harbour) as only2:
        wait_subscribed(node, keys.ownship_state("asv1"))
        wait_subscribed(node, keys.ownship_state("asv2"))
        time.sleep(0.5)    # the asv2-only monitor: no way to tell its subscription apart
        publish(node, a.samples(1.0) + b.samples(1.0))
        wait_for(lambda: sorted(api(every.url)["live"]["vessels"]) == ["asv1", "asv2"], what="both vessels")
        wait_for(lambda: api(only2.url)["live"]["vessels"]["asv2"]["ownship"], what="asv2")
        assert list(api(only2.url)["live"]["vessels"]) == ["asv2"]
        assert "plan/asv1" not in api(only2.url)


class SlowSink:
    """A sink slower than the publisher: ingest must coalesce, never back up."""

    def __init__(self):
        self.state = MonitorState()
        self.calls = 0

    def ingest(self, *a):
        time.sleep(0.02)
        self.calls += 1
        self.state.ingest(*a)

    def liveliness(self, *a):
        self.state.liveliness(*a)


def test_slow_consumer_keeps_latest_and_never_blocks_publisher(hub, harbour):
    port, node = hub
    sv = SyntheticVessel(harbour)
    with zenoh.open(make_config(client_inserts(port))) as mon_session:
        sink = SlowSink()
        ing = ZenohIngest(mon_session, sink, ["asv1"], query_plan=False)
        try:
            wait_subscribed(node, keys.ownship_state("asv1"))
            # BLOCK: the transport may not drop anything, so the last sample must arrive, and a
            # monitor whose callbacks did real work would hold this publisher up
            pub = node.declare_publisher(keys.ownship_state("asv1"), congestion_control=zenoh.CongestionControl.BLOCK)
            for i in range(400):
                pub.put(wire.encode(sv.ownship(i * 0.1)))
            last = sv.ownship(39.9)
            wait_for(lambda: sink.state.snapshot()["live"]["vessels"]["asv1"]["ownship"]["stamp_utc_s"]
                     == last.stamp_utc_s, what="latest own-ship state")
            assert sink.calls < 400 and ing.samples_replaced > 0
            pub.undeclare()
        finally:
            ing.close()


def test_record_then_replay_into_monitor_and_onto_zenoh(tmp_path, hub, harbour):
    port, node = hub
    sv = SyntheticVessel(harbour)
    path = tmp_path / "run.jsonl.gz"
    rec = start_recorder(client_inserts(port), path, ["asv1"])
    try:
        wait_subscribed(node, keys.ownship_state("asv1"))
        token = node.liveliness().declare_token(keys.alive("asv1", "node"))
        for t in (0.0, 5.0, 10.0):
            publish(node, sv.samples(t))
            time.sleep(0.05)
        wait_for(lambda: rec.recorder.written + rec.recorder._q.qsize() >= 3 * 5 + 1, what="samples recorded")
        time.sleep(0.2)
        token.undeclare()
        time.sleep(0.2)
    finally:
        rec.close()
    header, records = read_recording(path)
    assert header["format"] == "asv-autonomy-recording"
    kinds = [(r["ch"], r["kind"]) for r in records if r["ch"] == "alive"]
    assert ("alive", "put") in kinds and kinds[-1] == ("alive", "delete")
    plans = [json.loads(r["text"])["plan_id"] for r in records if r["key"] == keys.plan("asv1")]
    assert plans == ["plan-0000", "plan-0000", "plan-0001"]
    assert [r["t"] for r in records] == sorted(r["t"] for r in records)

    # into a monitor, no Zenoh
    rp = Replayer(path)
    state = MonitorState(scenario=harbour, clock=rp.clock)
    rp.start(state, speed=50.0)
    assert rp.done.wait(10)
    snap = state.snapshot()
    assert snap["plan/asv1"]["plan"]["plan_id"] == "plan-0001"
    assert snap["live"]["vessels"]["asv1"]["node_seen"] and not snap["live"]["vessels"]["asv1"]["online"]

    # onto Zenoh, seen by a live monitor
    with start_monitor(client_inserts(port), ["asv1"], scenario=harbour) as mon:
        wait_subscribed(node, keys.plan("asv1"))
        sink = ZenohSink(node)
        rp2 = Replayer(path).start(sink, speed=50.0)
        assert rp2.done.wait(10)
        wait_for(lambda: api(mon.url)["plan/asv1"]["plan"]["plan_id"] == "plan-0001", what="replayed plan")
        sink.close()


def test_monitor_records_while_it_shows(tmp_path, hub, harbour):
    port, node = hub
    sv = SyntheticVessel(harbour)
    path = tmp_path / "live.jsonl"
    with start_monitor(client_inserts(port), ["asv1"], scenario=harbour, record_path=path) as mon:
        wait_subscribed(node, keys.ownship_state("asv1"))
        publish(node, sv.samples(1.0))
        wait_for(lambda: api(mon.url)["plan/asv1"]["plan"], what="plan shown")
    _, records = read_recording(path)        # closing the monitor flushed the file
    assert {r["key"] for r in records} >= {keys.plan("asv1"), keys.status("asv1"), keys.ownship_state("asv1"),
                                           keys.risk_map("asv1"), keys.ais_track("asv1", 257000001)}


def test_cli_replay_serves_page(tmp_path, harbour):
    sv = SyntheticVessel(harbour)
    from asv_autonomy.monitor.record import Recorder
    path = tmp_path / "run.jsonl"
    rec = Recorder(path)
    rec.tap("alive", keys.alive("asv1", "node"), "put", None, None)
    for k, p, e in sv.samples(4.0):
        rec.tap("data", k, "put", p, e)
    rec.close()
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "asv_autonomy", "monitor", "--replay", str(path),
                             "--scenario", "harbour", "--port", str(port), "--duration", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO)
    try:
        line = proc.stdout.readline()
        assert line.strip() == f"monitor: http://127.0.0.1:{port}/"
        snap = wait_for(lambda: api(f"http://127.0.0.1:{port}/")["plan/asv1"]["plan"], what="replayed plan")
        assert snap["plan_id"] == "plan-0000"
    finally:
        proc.terminate()
        try:
            assert proc.wait(10) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    bad = subprocess.run([sys.executable, "-m", "asv_autonomy", "monitor", "--host", "0.0.0.0", "--port", "0",
                          "--replay", str(path)], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "loopback" in bad.stderr
    nobody = subprocess.run([sys.executable, "-m", "asv_autonomy", "monitor", "--connect",
                             f"tcp/127.0.0.1:{free_port()}", "--port", "0", "--duration", "1"],
                            capture_output=True, text=True, timeout=60)
    assert nobody.returncode == 2 and "cannot open the Zenoh session" in nobody.stderr


def test_cli_live_monitor_stops_cleanly_on_sigterm(hub, harbour):
    port, node = hub
    sv = SyntheticVessel(harbour)
    http_port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "asv_autonomy", "monitor", "--connect", f"tcp/127.0.0.1:{port}",
                             "--vessel", "asv1", "--scenario", "harbour", "--port", str(http_port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO)
    try:
        assert proc.stdout.readline().strip() == f"monitor: http://127.0.0.1:{http_port}/"
        url = f"http://127.0.0.1:{http_port}/"

        def shown():
            publish(node, sv.samples(5.0, risk=False))    # again until the subscription has reached the hub
            return api(url)["plan/asv1"]["plan"]

        assert wait_for(shown, what="plan via the CLI monitor")["plan_id"] == "plan-0000"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(15) == 0                       # Zenoh session closed: no hang at exit
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

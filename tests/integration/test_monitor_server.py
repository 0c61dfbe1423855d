"""Monitor HTTP server: static page, JSON, server-sent events, loopback only, slow clients."""

from __future__ import annotations

import http.client
import json
import socket
import threading
import urllib.error
import urllib.request

import pytest

from asv_autonomy.monitor.server import MonitorServer, check_loopback
from asv_autonomy.monitor.state import MonitorState
from asv_autonomy.monitor.synthetic import SyntheticVessel
from asv_autonomy.scenario import load_scenario


@pytest.fixture(scope="module")
def harbour():
    return load_scenario("harbour")


@pytest.fixture
def served(harbour):
    state = MonitorState(scenario=harbour)
    srv = MonitorServer(state, "127.0.0.1", 0, min_interval_s=0.02).start()
    try:
        yield state, srv
    finally:
        srv.close()


def get(url, timeout=5):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.status, r.headers.get("Content-Type"), r.read()


def read_events(resp, want, limit=400):
    """Read SSE events until every name in ``want`` (name -> predicate) matched; returns them."""
    got = {}
    name = None
    for _ in range(limit):
        line = resp.readline().decode().rstrip("\n")
        if line.startswith("event: "):
            name = line[7:]
        elif line.startswith("data: ") and name:
            data = json.loads(line[6:])
            if name in want and want[name](data):
                got[name] = data
            if set(got) == set(want):
                return got
    raise AssertionError(f"events {sorted(set(want) - set(got))} never arrived")


def test_check_loopback():
    assert check_loopback("127.0.0.1") == "127.0.0.1"
    assert check_loopback("localhost") == "127.0.0.1"
    for bad in ("0.0.0.0", "", "192.168.1.10", "example.com", "::"):
        with pytest.raises(ValueError, match="loopback"):
            check_loopback(bad)
    with pytest.raises(ValueError):
        MonitorServer(MonitorState(), "0.0.0.0", 0)


def test_static_page_and_api(served, harbour):
    state, srv = served
    assert srv.server_address[0] == "127.0.0.1" and srv.url.startswith("http://127.0.0.1:")
    code, ctype, body = get(srv.url)
    assert code == 200 and ctype.startswith("text/html")
    assert b'src="/static/app.js"' in body and b"http" not in body.replace(b"http-equiv", b"").split(b"<body>")[1]
    code, ctype, js = get(srv.url + "static/app.js")
    assert ctype.startswith("text/javascript") and b"EventSource" in js and b"__monitorState" in js
    assert b"https://" not in js and b"http://" not in js           # no CDN, nothing external
    code, ctype, css = get(srv.url + "static/style.css")
    assert ctype.startswith("text/css")
    for bad in ("static/../state.py", "static/nope.js", "nothing"):
        with pytest.raises(urllib.error.HTTPError) as e:
            get(srv.url + bad)
        assert e.value.code == 404
    sv = SyntheticVessel(harbour)
    for k, p, e in sv.samples(3.0):
        state.ingest(k, p, e)
    code, ctype, body = get(srv.url + "api/state")
    snap = json.loads(body)
    assert set(snap) == {"chart", "live", "plan/asv1", "risk/asv1"}
    assert snap["plan/asv1"]["plan"]["plan_id"] == "plan-0000"
    code, ctype, body = get(srv.url + "api/part/plan/asv1")
    assert json.loads(body)["plan"]["plan_id"] == "plan-0000"


def test_sse_sends_parts_then_updates(served, harbour):
    state, srv = served
    sv = SyntheticVessel(harbour)
    for k, p, e in sv.samples(1.0):
        state.ingest(k, p, e)
    conn = http.client.HTTPConnection("127.0.0.1", srv.server_address[1], timeout=10)
    try:
        conn.request("GET", "/events")
        resp = conn.getresponse()
        assert resp.status == 200 and resp.getheader("Content-Type") == "text/event-stream"
        first = read_events(resp, {"chart": lambda d: d["chart"]["name"] == "harbour",
                                   "live": lambda d: "asv1" in d["vessels"],
                                   "plan": lambda d: d["plan"]["plan_id"] == "plan-0000",
                                   "risk": lambda d: d["risk"]["nx"] == 32})
        assert first["live"]["vessels"]["asv1"]["ownship"] is not None
        # a new plan and own-ship state are pushed without asking
        for k, p, e in sv.samples(12.0, risk=False):
            state.ingest(k, p, e)
        upd = read_events(resp, {"plan": lambda d: d["plan"]["plan_id"] == "plan-0001",
                                 "live": lambda d: d["vessels"]["asv1"]["plan_id"] == "plan-0001"})
        e12, n12, _ = sv.ownship_enu(12.0)
        assert upd["live"]["vessels"]["asv1"]["ownship"]["east_m"] == pytest.approx(e12, abs=0.02)
    finally:
        conn.close()


def test_stalled_browser_does_not_block_ingest_or_other_clients(harbour):
    state = MonitorState(scenario=harbour)
    srv = MonitorServer(state, "127.0.0.1", 0, min_interval_s=0.0, write_timeout_s=2.0).start()
    stalled = socket.create_connection(("127.0.0.1", srv.server_address[1]))
    try:
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.sendall(b"GET /events HTTP/1.1\r\nHost: x\r\n\r\n")     # ...and never read
        sv = SyntheticVessel(harbour)
        done = threading.Event()

        def producer():
            for i in range(150):      # ~150 risk maps + plans: far more than the stalled socket buffers
                for k, p, e in sv.samples(float(i)):
                    state.ingest(k, p, e)
            done.set()

        th = threading.Thread(target=producer, daemon=True)
        th.start()
        th.join(60)
        assert done.is_set(), "ingest blocked behind a browser that does not read"
        _, _, body = get(srv.url + "api/part/plan/asv1")
        assert json.loads(body)["plan"]["plan_id"] == "plan-0014"      # the latest, not a queued old one
        conn = http.client.HTTPConnection("127.0.0.1", srv.server_address[1], timeout=10)
        conn.request("GET", "/events")
        got = read_events(conn.getresponse(), {"plan": lambda d: d["plan"]["plan_id"] == "plan-0014"})
        assert got["plan"]["previous"]["plan_id"] == "plan-0013"
        conn.close()
    finally:
        stalled.close()
        srv.close()


class GzipEvents:
    """An SSE stream read as a browser does: gzip-decoded as it arrives, split into events."""

    def __init__(self, resp):
        import zlib
        self.resp = resp
        self.z = zlib.decompressobj(16 + zlib.MAX_WBITS)
        self.buf = b""
        self.wire = 0

    def next(self):
        while b"\n\n" not in self.buf:
            chunk = self.resp.fp.read1(65536)
            assert chunk, "stream ended"
            self.wire += len(chunk)
            self.buf += self.z.decompress(chunk)
        raw, self.buf = self.buf.split(b"\n\n", 1)
        name, data = None, None
        for line in raw.decode().split("\n"):
            if line.startswith("event: "):
                name = line[7:]
            elif line.startswith("data: "):
                data = json.loads(line[6:])
        return name, data

    def until(self, pred, limit=400):
        for _ in range(limit):
            name, data = self.next()
            if name and pred(name, data):
                return name, data
        raise AssertionError("event never came")


def test_sse_gzip_trail_deltas_previous_plan_once_and_heartbeat(served, harbour):
    import time
    state, srv = served
    sv = SyntheticVessel(harbour)
    for t in range(4):
        for k, p, e in sv.samples(float(t), risk=t == 0):
            state.ingest(k, p, e)
    conn = http.client.HTTPConnection("127.0.0.1", srv.server_address[1], timeout=10)
    try:
        conn.request("GET", "/events", headers={"Accept-Encoding": "gzip, deflate"})
        resp = conn.getresponse()
        assert resp.getheader("Content-Encoding") == "gzip"
        ev = GzipEvents(resp)
        assert ev.until(lambda n, d: n == "hello")[1]["profile"]["name"] == "default"
        _, first = ev.until(lambda n, d: n == "trail")
        assert first["reset"] and len(first["points"]) == 4
        _, plan = ev.until(lambda n, d: n == "plan")
        assert plan["plan"]["plan_id"] == "plan-0000" and plan.get("previous") is None
        for t in (10.0, 11.0):
            for k, p, e in sv.samples(t, risk=False):
                state.ingest(k, p, e)
        _, d = ev.until(lambda n, d: n == "trail" and d["points"])
        assert not d["reset"] and 1 <= len(d["points"]) <= 2          # the new points only
        _, plan = ev.until(lambda n, d: n == "plan" and d["plan"]["plan_id"] == "plan-0001")
        assert "previous" not in plan and plan["previous_plan_id"] == "plan-0000"   # the page has it
        # nothing new: still an event at least every second (the page judges the link by them)
        gaps, last = [], time.monotonic()
        while time.monotonic() - last < 3.0 and len(gaps) < 4:
            ev.next()
            now = time.monotonic()
            gaps.append(now - last)
            last = now
        assert gaps and max(gaps) < 1.6, gaps
    finally:
        conn.close()
    assert srv.bytes_sent < srv.bytes_raw          # compressed


def test_sse_link_profile_from_the_page_and_a_bad_one(served):
    state, srv = served
    conn = http.client.HTTPConnection("127.0.0.1", srv.server_address[1], timeout=10)
    try:
        conn.request("GET", "/events?link=radio")
        first = read_events(conn.getresponse(), {"hello": lambda d: True})
        assert first["hello"]["profile"]["name"] == "radio" and first["hello"]["compressed"] is False
    finally:
        conn.close()
    with pytest.raises(urllib.error.HTTPError) as e:
        get(srv.url + "events?link=pigeon")
    assert e.value.code == 400 and b"unknown link profile" in e.value.read()


def test_a_new_alarm_does_not_wait_for_the_live_period(harbour, monkeypatch):
    """The live picture is sent at most once a period, but a picture with an alarm or warning the
    client has not been sent goes out at once, also while other parts wait for their periods
    (20 s periods and a 30 s heartbeat here: the alarm arrives in well under)."""
    import math
    import time

    from asv_autonomy.interfaces import keys, wire
    from asv_autonomy.monitor import server as server_mod
    from asv_autonomy.monitor.link import profile
    monkeypatch.setattr(server_mod, "HEARTBEAT_S", 30.0)
    state = MonitorState(scenario=harbour)
    slow = profile("default", live_period_s=20.0, status_period_s=20.0, plan_period_s=20.0, risk_period_s=20.0)
    srv = MonitorServer(state, "127.0.0.1", 0, min_interval_s=0.02, link=slow).start()
    sv = SyntheticVessel(harbour)
    conn = http.client.HTTPConnection("127.0.0.1", srv.server_address[1], timeout=30)
    try:
        for t in range(4):
            for k, p, e in sv.samples(float(t), risk=False):
                state.ingest(k, p, e)
        conn.request("GET", "/events")
        resp = conn.getresponse()
        first = read_events(resp, {"live": lambda d: True})["live"]
        assert not [a for a in first["vessels"]["asv1"]["alarms"] if a["level"] in ("alarm", "warning")]
        for k, p, e in sv.samples(3.5, risk=False):       # a new status, trail and plan: held back
            state.ingest(k, p, e)
        time.sleep(0.2)
        e, n, hd = sv.ownship_enu(3.5)
        lat, lon = harbour.datum.to_wgs84(e + 45.0 * math.sin(hd), n + 45.0 * math.cos(hd))
        rammer = wire.AisTrackMsg("asv1", sv.t0_utc_s + 3.5, 257000077, lat, lon, (math.degrees(hd) + 180.0) % 360.0,
                                  2.0, length_m=8.0, beam_m=3.0, name="RAMMER")
        t0 = time.monotonic()
        state.ingest(keys.ais_track("asv1", 257000077), wire.encode(rammer), wire.zenoh_encoding(rammer.schema))
        got = read_events(resp, {"live": lambda d: any(a["id"] == "cpa:ais:257000077"
                                                       for a in d["vessels"]["asv1"]["alarms"])})
        assert time.monotonic() - t0 < 10.0, "the alarm waited for the live period"
        assert got["live"]["vessels"]["asv1"]["targets"][0]["danger"] == "alarm"
    finally:
        conn.close()
        srv.close()

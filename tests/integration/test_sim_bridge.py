"""Traffic simulator, telemetry bridge and the `sim` command, over real loopback
Zenoh and MAVLink.  Messages are checked with the node's own decoders (the wire contract)."""

import json
import math
import subprocess
import sys
import threading
import time

import pytest

from asv_autonomy.geo import Datum
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.feeds.ais import AisDecoder
from asv_autonomy.interfaces.zenoh_util import free_port, loopback_config, open_session
from asv_autonomy.scenario import load_scenario
from sim_bridge.traffic import SimTarget, TrafficModel
from sim_bridge.truth import TruthRecorder
from sim_bridge.process import stop_process
from repo_paths import REPO



# --------------------------------------------------------------------------- pure parts
def test_traffic_constant_velocity_and_route():
    cv = SimTarget("a", 257000001, 0.0, 0.0, math.pi / 2, 2.0)
    rt = SimTarget("b", 257000002, 0.0, 0.0, 0.0, 1.0, route_enu_m=((0.0, 10.0), (10.0, 10.0)))
    m = TrafficModel([cv, rt])
    for _ in range(100):
        m.advance(0.1)              # 10 s
    assert (cv.east_m, cv.north_m) == pytest.approx((20.0, 0.0), abs=1e-9)
    # b went north until within its 3 m route radius of (0, 10), then turned east.
    assert 6.5 < rt.north_m < 10.5
    assert 0.0 < rt.east_m < 10.0
    assert 1.0 < rt.course_rad < 1.7         # heading east-ish for (10, 10)


def test_truth_recorder_counts_collision_and_cpa():
    sc = load_scenario("harbour")
    rec = TruthRecorder(sc.chart, (110.0, 100.0), 3.0, 1.2, 5.0)
    tgt = SimTarget("t", 1, 100.0, 120.0, 0.0, 0.0)
    for k in range(60):              # own ship passes right through the target
        rec.update(float(k), 100.0, 90.0 + k, [tgt])
    r = rec.report()
    assert r["collisions"] == 1
    assert r["min_distance_target_m"]["t"] == pytest.approx(0.0)
    assert len(r["encounters"]) == 1 and r["encounters"][0]["cpa_m"] == pytest.approx(0.0)
    assert r["path_length_m"] == pytest.approx(59.0)
    assert r["arrived"] is False     # passed 10 m west of the goal (radius 3 m)


def test_truth_recorder_arrival_and_land_distance():
    sc = load_scenario("harbour")
    rec = TruthRecorder(sc.chart, (110.0, 100.0), 3.0, 1.2, 5.0)
    for k in range(41):              # (40, 130) -> (110, 100), north of the islands
        rec.update(float(k), 40.0 + 1.75 * k, 130.0 - 0.75 * k, [])
    r = rec.report()
    # At t = 39 s the boat is 1.9 m from the goal: inside its 3 m radius.
    assert r["arrived"] and r["arrival_time_s"] == pytest.approx(39.0)
    assert r["path_length_m"] == pytest.approx(math.hypot(70, 30), abs=0.01)
    assert r["collisions"] == 0 and r["min_distance_land_m"] > 0


# --------------------------------------------------------------------------- the sim command, end to end
def _start_sim(tmp_path, zport, mport, *extra):
    ready = tmp_path / "ready.json"
    report = tmp_path / "report.json"
    cmd = [sys.executable, "-m", "asv_autonomy_tools", "sim", "harbour", "--port", str(mport), "--speedup", "4",
           "--ekf-delay-s", "1", "--zenoh-mode", "peer", "--zenoh-listen", f"tcp/127.0.0.1:{zport}",
           "--zenoh-connect", f"tcp/127.0.0.1:{free_port()}", "--ready-file", str(ready), "--report-out", str(report),
           "--radar-dropout", "0", *extra]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    end = time.monotonic() + 20
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > end:
            proc.kill()
            raise AssertionError(f"sim did not start: {proc.stderr.read().decode()[-2000:]}")
        time.sleep(0.05)
    return proc, json.loads(ready.read_text()), report


def _stop(proc):
    stop_process(proc, timeout_s=10.0)


@pytest.mark.integration
@pytest.mark.slow
def test_sim_command_publishes_contract_messages(tmp_path):
    zport, mport = free_port(), free_port()
    proc, ready, report = _start_sim(tmp_path, zport, mport)
    got = {"own": [], "ais": [], "radar": [], "nmea": []}
    lock = threading.Lock()

    raw = []

    def on(kind, decode):
        def cb(sample):
            b = bytes(sample.payload.to_bytes())
            with lock:
                got[kind].append(decode(b) if decode else (str(sample.encoding), b.decode()))
                if decode:
                    raw.append((str(sample.encoding), b))
        return cb

    try:
        assert ready["ports"] == [mport] and ready["speedup"] == 4.0
        with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{zport}"])) as s:
            subs = [s.declare_subscriber(keys.ownship_state("asv1"), on("own", wire.decode_ownship_state)),
                    s.declare_subscriber(keys.ais_tracks_all("asv1"), on("ais", wire.decode_ais_track)),
                    s.declare_subscriber(keys.radar_tracks_all("asv1"), on("radar", wire.decode_radar_track)),
                    s.declare_subscriber(keys.ais_nmea("asv1"), on("nmea", None))]
            end = time.monotonic() + 15
            while time.monotonic() < end:
                with lock:
                    if all(len(v) >= 3 for v in got.values()):
                        break
                time.sleep(0.05)
            for sub in subs:
                sub.undeclare()
    finally:
        _stop(proc)
    assert all(len(v) >= 3 for v in got.values()), {k: len(v) for k, v in got.items()}
    sc = load_scenario("harbour")
    own = got["own"][-1]
    e, n = sc.datum.to_enu(own.lat_deg, own.lon_deg)
    assert math.hypot(e - sc.start.east_m, n - sc.start.north_m) < 3.0       # at the start (drifted a little)
    assert own.source == "sim"
    # Stamps are on the simulated clock: epoch + sim time (4x faster than the wall).
    assert own.stamp_utc_s >= ready["clock_epoch"]
    ais = got["ais"][-1]
    assert ais.mmsi == 257000001 and ais.speed_mps == pytest.approx(1.5)
    assert got["radar"][-1].track_id == "R001"
    enc, text = got["nmea"][0]
    assert enc.startswith("text/plain") and text.startswith("!AIVDM")
    dec = AisDecoder()
    decoded = [d.update for _, t in got["nmea"] for d in dec.feed_and_use(t, time.monotonic())]
    assert any(getattr(d, "mmsi", None) == 257000001 for d in decoded)
    # Every JSON payload conforms to the language-neutral schema files and names it in its encoding.
    import jsonschema
    for enc, b in raw:
        obj = json.loads(b)
        assert enc == f"application/json;{obj['schema']}"
        schema = json.loads((REPO / "interfaces" / "schemas" / (obj["schema"].replace("/", "_") + ".schema.json")).read_text())
        jsonschema.validate(obj, schema)
    rep = json.loads(report.read_text())
    assert rep["collisions"] == 0 and rep["traffic"]["ais"] >= 3 and rep["bridge"]["published"] >= 3


class _FakeSession:
    def __init__(self):
        self.puts = []

    def put(self, key, payload, encoding=None):
        self.puts.append((key, payload, encoding))


def _publisher(sensors, own=(0.0, 0.0), targets=None):
    from sim_bridge.clock import SimClock
    from sim_bridge.traffic import TrafficPublisher
    model = TrafficModel(targets or [SimTarget("t1", 257000001, 100.0, 0.0, 0.0, 1.0)])
    sess = _FakeSession()
    pub = TrafficPublisher(sess, "asv1", Datum(63.44, 10.40), model, SimClock(1_760_000_000.0, 1.0), sensors,
                           ownship_enu=lambda: own, seed=3)
    return pub, sess


def test_sensor_rates_are_independent():
    from sim_bridge.traffic import SensorConfig
    pub, sess = _publisher(SensorConfig(ais_period_s=2.0, radar_period_s=0.5, radar_dropout=0.0, nmea=False))
    for k in range(101):                    # 10 s of simulated time
        pub.tick(0.1 * k)
    kinds = [k.split("/")[4] for k, _, _ in sess.puts]
    assert kinds.count("ais") == 5 + 1      # t = 0, 2, 4, 6, 8, 10
    assert kinds.count("radar") == 20 + 1
    assert all(enc.startswith("application/json;asv.") for _, _, enc in sess.puts)


def test_radar_noise_range_and_dropout():
    from sim_bridge.traffic import SensorConfig
    datum = Datum(63.44, 10.40)
    pub, sess = _publisher(SensorConfig(ais_tracks=False, nmea=False, radar_period_s=0.1, radar_dropout=0.0,
                                        radar_position_sigma_m=2.0))
    for k in range(400):
        pub.tick(0.1 * k)
    pos = [datum.to_enu(m.lat_deg, m.lon_deg) for m in
           (wire.decode_radar_track(p) for _, p, _ in sess.puts)]
    errs = [e - 100.0 for e, _ in pos]
    import statistics
    assert abs(statistics.mean(errs)) < 0.5 and 1.5 < statistics.pstdev(errs) < 2.5
    # Out of range: nothing published, counted.
    far, sess2 = _publisher(SensorConfig(ais_tracks=False, nmea=False, radar_range_m=50.0), own=(0.0, 0.0))
    far.tick(0.0)
    assert sess2.puts == [] and far.counts["radar_out_of_range"] == 1
    # Dropouts: about the configured fraction is missing.
    lossy, sess3 = _publisher(SensorConfig(ais_tracks=False, nmea=False, radar_period_s=0.1, radar_dropout=0.5))
    for k in range(400):
        lossy.tick(0.1 * k)
    sent, dropped = len(sess3.puts), lossy.counts["radar_dropped"]
    assert sent == lossy.counts["radar"] and sent + dropped > 200
    assert 0.35 < dropped / (sent + dropped) < 0.65


def test_a_child_that_ignores_sigterm_leaves_its_stacks_in_its_log_and_is_killed(tmp_path, caplog):
    from sim_bridge.process import stop_process
    log_file = tmp_path / "child.log"
    code = ("import faulthandler, signal, sys, time\n"
            "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
            "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
            "print('up', file=sys.stderr, flush=True)\n"
            "def stuck_in_report():\n"
            "    time.sleep(60)\n"
            "stuck_in_report()\n")
    with open(log_file, "w") as err:
        proc = subprocess.Popen([sys.executable, "-c", code], stderr=err)
    try:
        for _ in range(100):
            if "up" in log_file.read_text():
                break
            time.sleep(0.05)
        with caplog.at_level("WARNING", logger="sim_bridge.process"):
            stop_process(proc, timeout_s=0.5)
        assert proc.returncode is not None and proc.returncode != 0
        assert "stuck_in_report" in log_file.read_text()           # where it hung
        assert "did not end" in caplog.text
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

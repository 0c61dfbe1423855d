"""Small fakes for node tests: a chart, a straight-line planner and a domain checker."""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from asv_autonomy.geo import Datum
from asv_autonomy.planning.types import Plan, PlanningError, Trajectory
from asv_autonomy.world.chart import Bounds, Polygon, build_chart
from asv_autonomy.world.snapshot import OwnShipLimits

DATUM = Datum(59.9, 10.7)
CHART = build_chart(Bounds(-100, 300, -100, 300), (Polygon("rock", ((140, 140), (160, 140), (160, 160), (140, 160))),),
                    resolution_m=2.0)
LIMITS = OwnShipLimits()


def wait_until(pred, timeout_s: float, what: str = "condition") -> None:
    """Poll ``pred`` every 20 ms; AssertionError naming ``what`` if it is not true in time."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"{what}: not within {timeout_s} s")


def densify(points, step: float = 0.5) -> np.ndarray:
    """A polyline through ``points`` sampled about every ``step`` metres (a fake smoothed curve)."""
    out = [np.asarray(points[0], dtype=float)]
    for a, b in zip(points, points[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        k = max(2, int(np.hypot(*(b - a)) / step))
        out.extend(a + (b - a) * t for t in np.linspace(0, 1, k)[1:])
    return np.array(out)


def straight_plan(snapshot, plan_id="p", offset_m=0.0, speed_mps=2.0):
    """A timed straight line own -> goal (optionally bent sideways at the middle)."""
    o, g = snapshot.ownship, snapshot.goal
    mid = ((o.east_m + g.east_m) / 2 + offset_m, (o.north_m + g.north_m) / 2)
    pts = np.array([(o.east_m, o.north_m), mid, (g.east_m, g.north_m)])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0], np.cumsum(seg)])
    ss = np.linspace(0, s[-1], max(3, int(s[-1] / 2)))
    e = np.interp(ss, s, pts[:, 0])
    n = np.interp(ss, s, pts[:, 1])
    t = snapshot.stamp_s + ss / speed_mps
    hd = np.mod(np.arctan2(np.gradient(e), np.gradient(n)), 2 * np.pi)
    tr = Trajectory(t, e, n, hd, np.full_like(t, speed_mps), np.zeros_like(t), ss)
    return Plan(plan_id, snapshot.stamp_s, 0.5, 10.0, pts, np.c_[e, n], tr, float(s[-1]), 0.1, float(s[-1]) / 2,
                0.01, 0.02, 0.02, 0.0, 5.0, math.inf, 0.01, 100, 50, "polyline", hazard_along=np.full_like(t, 0.01))


@dataclass
class Check:
    valid: bool
    reason: str
    hazard_max: float
    min_target_distance_m: float
    later: str = ""


def domain_checker(plan, snapshot, from_time_s, radius_m=15.0):
    tr = plan.trajectory
    keep = tr.t_s >= from_time_s
    if not np.any(keep):
        return Check(False, "plan_expired", 0.0, math.inf)
    dmin = math.inf
    for tgt in snapshot.targets:
        te, tn = tgt.position_at(tr.t_s[keep])
        d = float(np.min(np.hypot(te - tr.east_m[keep], tn - tr.north_m[keep])))
        dmin = min(dmin, d)
    if dmin < radius_m:
        return Check(False, "target_domain", 0.5, dmin)
    return Check(True, "", 0.01, dmin)


class AvoidingPlanner:
    """Tries a few sideways offsets until the domain checker is happy."""

    def __init__(self, fail=False):
        self.calls = []
        self.fail = fail
        self.lock = threading.Lock()

    def __call__(self, snapshot, plan_id, seed, should_abort=None, urgent=False):
        with self.lock:
            self.calls.append((snapshot.stamp_s, plan_id, seed, urgent))
        if self.fail:
            raise PlanningError("no_solution", "fake planner told to fail")
        for off in (0, 40, -40, 80, -80):
            p = straight_plan(snapshot, plan_id, off)
            if domain_checker(p, snapshot, snapshot.stamp_s).valid:
                return p
        raise PlanningError("no_solution", "all offsets blocked")


# --------------------------------------------------------------------------- the operator's key (signed requests)
OPERATOR_KEY_ID = "test-operator"
OPERATOR_KEY = bytes(range(32))


def _operator_keys_file() -> str:
    import atexit
    import os
    import shutil
    import tempfile
    d = tempfile.mkdtemp(prefix="asv-test-keys-")
    atexit.register(shutil.rmtree, d, True)
    path = os.path.join(d, "operator-keys")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(f"{OPERATOR_KEY_ID} {OPERATOR_KEY.hex()}\n")
    return path


OPERATOR_KEYS_FILE = _operator_keys_file()      # the node's keyring in tests: [command] keys_file


def signed(msg, **kw) -> bytes:
    """A goal / hold request signed with the tests' operator key (asv.signed_request/v1)."""
    from asv_autonomy.interfaces.command_auth import sign_message
    return sign_message(msg, OPERATOR_KEY_ID, OPERATOR_KEY, **kw)


# --------------------------------------------------------------------------- scene + processes for integration tests
SCENE_TOML = """
[scenario]
name = "test_open"
[datum]
lat_deg = 59.9
lon_deg = 10.7
[bounds]
east_min_m = -100.0
east_max_m = 300.0
north_min_m = -100.0
north_max_m = 300.0
[chart]
resolution_m = 2.0
[[chart.land]]
name = "rock"
polygon = [[140, 140], [160, 140], [160, 160], [140, 160]]
[start]
east_m = 0.0
north_m = 0.0
[goal]
east_m = 0.0
north_m = 200.0
radius_m = 5.0
"""


def write_node_files(tmp_path, port, *, goal_source="scenario", extra=""):
    """Scene + node config on loopback port ``port``; returns the config path."""
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE_TOML)
    cfg = tmp_path / "node.toml"
    cfg.write_text(f"""
[node]
vessel_id = "testboat"
scenario = "{scene}"
[zenoh]
listen = ["tcp/127.0.0.1:{port}"]
lease_ms = 1000
[goal]
source = "{goal_source}"
[replan]
period_s = 1.0
check_period_s = 0.1
[publish]
status_period_s = 0.2
risk_map = false
[command]
keys_file = "{OPERATOR_KEYS_FILE}"
{extra}
""")
    return cfg


def fake_core():
    from asv_autonomy.node.app import Core
    return Core(AvoidingPlanner(), domain_checker, None)


@contextlib.contextmanager
def loopback_node(tmp_path, vessel_id: str = "testboat"):
    """The real node (fake planner, no goal, the tests' operator keyring) listening on a free loopback
    port, plain TCP; yields (node, port) and stops it."""
    from asv_autonomy.node.app import Node
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.interfaces.zenoh_util import free_port
    from asv_autonomy.scenario import load_scenario
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE_TOML)
    port = free_port()
    cfg = parse_config({"node": {"vessel_id": vessel_id, "scenario": str(scene)},
                        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]}, "goal": {"source": "none"},
                        "publish": {"risk_map": False}, "command": {"keys_file": OPERATOR_KEYS_FILE}}, "loopback-node")
    node = Node(cfg, scenario=load_scenario(scene), core=fake_core()).start()
    try:
        yield node, port
    finally:
        node.stop()


def run_fake_node(config_path):
    """Run a node with the fake planner until SIGTERM (subprocess entry point)."""
    import signal
    import sys
    import logging
    from asv_autonomy.node.app import Node
    from asv_autonomy.node.config import load_config
    logging.basicConfig(level=logging.INFO, stream=sys.stderr)
    node = Node(load_config(config_path), core=fake_core())
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    node.start()
    sys.stdout.write("READY\n")
    sys.stdout.flush()
    try:
        while not stop.wait(0.2):
            pass
    finally:
        node.stop()


def publish_tracks(port, vessel_id, count, rate_hz, east_m, north_m):
    """Subprocess entry: publish a stationary radar track 'rt1' at (east, north) forever."""
    import sys
    import time
    from asv_autonomy.interfaces import keys, wire
    from asv_autonomy.interfaces.zenoh_util import loopback_config, open_session
    lat, lon = DATUM.to_wgs84(east_m, north_m)
    with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as s:
        pub = s.declare_publisher(keys.radar_track(vessel_id, "rt1"), encoding=wire.zenoh_encoding("asv.radar_track/v1"))
        sys.stdout.write("READY\n")
        sys.stdout.flush()
        while True:
            pub.put(wire.encode_radar_track(wire.RadarTrackMsg(vessel_id, time.time(), "rt1", lat, lon, 0.0, 0.0)))
            time.sleep(1.0 / rate_hz)


if __name__ == "__main__":
    import sys
    if sys.argv[1] == "node":
        run_fake_node(sys.argv[2])
    elif sys.argv[1] == "tracks":
        publish_tracks(int(sys.argv[2]), sys.argv[3], 0, float(sys.argv[4]), float(sys.argv[5]), float(sys.argv[6]))

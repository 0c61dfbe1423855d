"""No lock-out: raw TCP waves, a session flood from an admitted identity without the right to
command, and 50 MB puts, against the deploy/ router (`service router` with its accept guard).
The operator must connect within 2 s throughout, and the router stay under its unit's
MemoryMax=256M.  Small waves and short windows (CI); the full-size measurement is
test_lockout_long.py (`pytest -m long`, docs/security.md has its figures)."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time

import pytest

from asv_autonomy.service import LOCAL_SESSION_RESERVE
from sec_util import ROOT, connect_time_s, peak_rss_mb

pytestmark = pytest.mark.integration
ATTACKER = "127.0.0.2"        # another host on the boat network (all of 127/8 is loopback)
MEMORY_MAX_MB = 256


def raw_wave(port: int, n: int, source: str = ATTACKER) -> list[socket.socket]:
    """n TCP connections that never say a word (what a port scanner or a SYN-and-hold attacker does)."""
    socks = []
    for _ in range(n):
        s = socket.socket()
        try:
            s.bind((source, 0))
            s.settimeout(1.0)
            s.connect(("127.0.0.1", port))
            socks.append(s)
        except OSError:
            s.close()
    return socks


def operator_probe(router, endpoint: str, stop: threading.Event, out: list, period_s: float = 0.3) -> None:
    while not stop.is_set():
        out.append(connect_time_s(router.keydir, "asv-operator", endpoint))
        stop.wait(period_s)


def test_raw_tcp_waves_never_lock_the_operator_out(router):
    stop, times = threading.Event(), []
    probe = threading.Thread(target=operator_probe, args=(router, router.guarded, stop, times))
    held: list[socket.socket] = []
    probe.start()
    try:
        for _ in range(3):                       # waves of 150, each after the guard closed the last
            held += raw_wave(router.guard, 150)
            time.sleep(1.3)                      # (first-bytes deadline 1 s)
        # the guard let none of them through to Zenoh: it closed each after its first-bytes deadline
        closed = 0
        for s in held:
            s.settimeout(0.05)
            try:
                closed += s.recv(1) == b""
            except (ConnectionError, OSError):
                closed += 1
        time.sleep(1.0)                          # and after the attack
    finally:
        stop.set()
        probe.join()
        for s in held:
            s.close()
    assert len(held) >= 200 and closed == len(held), (len(held), closed)
    assert times and max(times) < 2.0, times


def fake_handshakes(port: int, source: str, stop: threading.Event) -> None:
    """What passes a first-bytes check: a TLS record header, then garbage and a close -- each one a
    failed handshake at the router, and its TLS acceptor's 100 ms sleep."""
    while not stop.is_set():
        s = socket.socket()
        try:
            s.bind((source, 0))
            s.settimeout(1.0)
            s.connect(("127.0.0.1", port))
            s.sendall(b"\x16\x03\x01\x00\x05hello")
        except OSError:
            pass
        finally:
            s.close()
        stop.wait(0.02)


def test_tls_looking_garbage_from_a_few_hosts_is_banned_and_never_locks_the_operator_out(router):
    """Three hosts sending fake TLS records as fast as the guard lets them: without a ban this
    stalled the router's acceptor so that the operator was refused for as long as it lasted."""
    stop, times = threading.Event(), []
    sources = ["127.0.0.5", "127.0.0.6", "127.0.0.7"]
    attackers = [threading.Thread(target=fake_handshakes, args=(router.guard, src, stop)) for src in sources]
    for a in attackers:
        a.start()
    try:
        time.sleep(0.5)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            times.append(connect_time_s(router.keydir, "asv-operator", router.guarded))
            time.sleep(0.2)
    finally:
        stop.set()
        for a in attackers:
            a.join()
    assert times and max(times) < 2.0, times
    log = router.log.read_text()
    assert all(f"{src} refused for 60 s after 3 failed TLS handshakes" in log for src in sources), log[-2000:]


def test_without_the_guard_a_small_raw_wave_stalls_the_router(router):
    """The control: Zenoh's TLS listener itself stalls 100 ms per failed handshake (zenoh#2685),
    so 40 silent connections on the listener behind the guard keep the operator out for seconds."""
    held = raw_wave(router.inner, 40)
    try:
        time.sleep(2.3)       # the handshake timeout (2 s): then 40 failures x 100 ms
        t = connect_time_s(router.keydir, "asv-operator", router.inner_endpoint)
    finally:
        for s in held:
            s.close()
    assert t > 2.0, t
    assert connect_time_s(router.keydir, "asv-operator", router.guarded) < 2.0


FLOOD = r"""
import sys, time, zenoh
sys.path.insert(0, sys.argv[1])
from pki import client_config
from pathlib import Path
kd, endpoint, n, source = Path(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5]
sessions = []
for i in range(n):
    src = source if source != "spread" else f"127.0.{1 + i // 250}.{2 + i % 250}"   # one host, or n hosts
    try:
        sessions.append(zenoh.open(client_config(kd, "asv-monitor", f"{endpoint}#bind={src}:0")))
    except zenoh.ZError:
        pass
print(len(sessions), flush=True)
sys.stdin.read()
for s in sessions:
    s.close()
"""


def start_flood(router, n: int, source: str) -> tuple[subprocess.Popen, int]:
    """n asv-monitor sessions through the guard from ``source`` (an address, or "spread": n addresses),
    held until the process's stdin closes; returns it and how many opened."""
    flood = subprocess.Popen([sys.executable, "-c", FLOOD, str(ROOT / "tests"), str(router.keydir), router.guarded,
                              str(n), source], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    return flood, int(flood.stdout.readline() or -1)


def stop_flood(flood: subprocess.Popen) -> None:
    flood.stdin.close()
    try:
        flood.wait(30)
    except subprocess.TimeoutExpired:
        flood.kill()
        flood.wait(5)


def test_session_flood_from_an_admitted_identity_does_not_lock_the_operator_out(router, tmp_path):
    """asv-monitor is admitted (pinned, in the ACL) but may not command: 349 sessions of it, from
    one host, through the guard.  It gets at most the guard's per-source share."""
    flood, opened = start_flood(router, 349, ATTACKER)
    try:
        times = [connect_time_s(router.keydir, "asv-operator", router.guarded) for _ in range(5)]
        times.append(connect_time_s(router.keydir, "asv-node", router.direct))     # a restarted node rejoins
    finally:
        stop_flood(flood)
    assert 0 < opened <= 8, opened
    assert max(times) < 2.0, times
    assert peak_rss_mb(router.proc.pid) < MEMORY_MAX_MB


def test_a_spread_flood_with_an_admitted_certificate_leaves_the_boat_its_own_sessions(own_router):
    """From 60 addresses the guard's per-source limits do not help: it cannot tell identities apart
    inside TLS, so a stolen asv-monitor certificate takes every session the guard may forward (the
    router's 64 less the 16 kept for the boat's own processes) and the operator station is refused
    -- but a restarted node still rejoins on the loopback listener, and revoking the certificate
    (revoke + reload) cuts the flood and lets the operator in again."""
    from pki import provision
    router = own_router
    flood, opened = start_flood(router, 60, "spread")
    try:
        node = [connect_time_s(router.keydir, "asv-node", router.direct) for _ in range(3)]
        operator_during = connect_time_s(router.keydir, "asv-operator", router.guarded)
        assert provision(router.keydir, "revoke", "asv-monitor").returncode == 0
        router.reload()
        # the flood's sessions are cut; its clients retrying with the revoked certificate are banned
        end, operator_after = time.monotonic() + 30, float("inf")
        while time.monotonic() < end and operator_after > 2.0:
            operator_after = connect_time_s(router.keydir, "asv-operator", router.guarded)
            time.sleep(0.2)
    finally:
        stop_flood(flood)
    assert opened == 64 - LOCAL_SESSION_RESERVE, opened         # zenoh-router.json5: max_sessions 64
    assert max(node) < 2.0, node
    assert operator_during == float("inf")
    assert operator_after < 2.0


def test_50_mb_puts_are_dropped_at_the_link_and_memory_stays_bounded(router):
    import zenoh
    from pki import client_config
    got = []
    big = b"x" * (50 * 1024 * 1024)
    with zenoh.open(client_config(router.keydir, "asv-node", router.direct)) as node, \
            zenoh.open(client_config(router.keydir, "asv-operator", router.guarded)) as op:
        node.declare_subscriber("asv/@v1/asv1/goal/set", lambda s: got.append(len(s.payload.to_bytes())))
        time.sleep(0.5)
        for _ in range(3):
            op.put("asv/@v1/asv1/goal/set", big)        # the operator may put here: only size stops it
            time.sleep(0.5)                             # (the sender's own queue drops what comes behind)
        end = time.monotonic() + 10
        while time.monotonic() < end and 5 not in got:
            op.put("asv/@v1/asv1/goal/set", b"small")
            time.sleep(0.2)
        assert connect_time_s(router.keydir, "asv-operator", router.guarded) < 2.0
    assert got and set(got) == {5}, got                      # small ones arrive; none of the big ones
    assert peak_rss_mb(router.proc.pid) < MEMORY_MAX_MB

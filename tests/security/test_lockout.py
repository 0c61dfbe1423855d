"""No lock-out: raw TCP waves, a session flood from an admitted identity without the right to
command, and 50 MB puts, against the deploy/ router (`service router` with its accept guard).
The operator must connect within 2 s throughout, and the router stay under its unit's
MemoryMax=256M.  Small waves and short windows (CI); the full-size measurement is
docs/security.md's, `ASV_LONG_TESTS=1` runs it (test_lockout_long.py)."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time

import pytest

from conftest import ROOT, connect_time_s, peak_rss_mb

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
        for _ in range(3):                       # waves of 150, every 2 s
            held += raw_wave(router.guard, 150)
            time.sleep(2.0)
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
kd, endpoint, n = Path(sys.argv[2]), sys.argv[3], int(sys.argv[4])
sessions = []
for _ in range(n):
    try:
        sessions.append(zenoh.open(client_config(kd, "asv-monitor", endpoint)))
    except zenoh.ZError:
        pass
print(len(sessions), flush=True)
sys.stdin.read()
for s in sessions:
    s.close()
"""


def test_session_flood_from_an_admitted_identity_does_not_lock_the_operator_out(router, tmp_path):
    """asv-monitor is admitted (pinned, in the ACL) but may not command: 349 sessions of it, from
    one host, through the guard.  It gets at most the guard's per-source share."""
    endpoint = router.guarded + f"#bind={ATTACKER}:0"
    flood = subprocess.Popen([sys.executable, "-c", FLOOD, str(ROOT / "tests"), str(router.keydir), endpoint, "349"],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        opened = int(flood.stdout.readline() or -1)
        times = [connect_time_s(router.keydir, "asv-operator", router.guarded) for _ in range(5)]
        times.append(connect_time_s(router.keydir, "asv-node", router.direct))     # a restarted node rejoins
    finally:
        flood.stdin.close()
        flood.wait(30)
    assert 0 < opened <= 8, opened
    assert max(times) < 2.0, times
    assert peak_rss_mb(router.proc.pid) < MEMORY_MAX_MB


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

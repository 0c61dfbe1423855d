"""The full-size lock-out measurement (issue 38's numbers), minutes long: not in CI.

    pytest -m long -p no:cacheprovider tests/security/test_lockout_long.py -s

All at once for ``DURATION_S`` against the deploy/ router (`service router` + accept guard):
waves of 150 raw TCP connections every 12 s from one host, 349 sessions of an admitted identity
without command rights (asv-monitor) from another, and 50 MB puts by an identity allowed to put
(asv-operator on goal/set) from a third; meanwhile the operator station connects every 0.5 s
through the guard and a restarted node rejoins every 3 s on the loopback listener.  Then what a
per-source guard cannot limit: the admitted certificate from 349 different addresses, and fake
TLS handshakes from 349 addresses; and the control, the waves without the guard.  The figures
are printed (and written to $ASV_LONG_RESULTS as JSON when set); docs/security.md quotes them.
"""

from __future__ import annotations

import json
import os
import statistics
import threading
import time
from pathlib import Path

import pytest

from asv_autonomy.service import LOCAL_SESSION_RESERVE
from sec_util import connect_time_s
from pki import client_config, provision
from test_lockout import MEMORY_MAX_MB, raw_wave, start_flood, stop_flood

pytestmark = [pytest.mark.long, pytest.mark.integration, pytest.mark.slow]
DURATION_S = 60.0
WAVE_EVERY_S, WAVE_SIZE = 12.0, 150
SESSIONS = 349
PUT_MB, PUT_EVERY_S = 50, 6.0
WAVES_FROM, SESSIONS_FROM, PUTS_FROM = "127.0.0.2", "127.0.0.3", "127.0.0.4"


def _summary(xs: list[float]) -> dict:
    finite = sorted(x for x in xs if x != float("inf"))
    return {"n": len(xs), "refused": len(xs) - len(finite),
            "median_s": round(statistics.median(finite), 3) if finite else None,
            "p95_s": round(finite[int(0.95 * (len(finite) - 1))], 3) if finite else None,
            "max_s": round(max(xs), 3) if xs else None}


def _longest_lockout_s(attempts: list[tuple[float, float]]) -> float:
    """The longest stretch, in s, from a connect attempt that took 2 s or more (or was refused) to
    the next one that took less (or the last attempt's end)."""
    out_s, start = 0.0, None
    for t, d in attempts:
        if d >= 2.0:
            start = t if start is None else start
        elif start is not None:
            out_s, start = max(out_s, t - start), None
    if start is not None:
        t, d = attempts[-1]
        out_s = max(out_s, t + (d if d != float("inf") else 0.0) - start)
    return out_s


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _report(name: str, result: dict) -> None:
    print(f"\n{name}: {json.dumps(result, indent=1)}")
    out = os.environ.get("ASV_LONG_RESULTS")
    if out:
        p = Path(out)
        data = json.loads(p.read_text()) if p.exists() else {}
        data[name] = result
        p.write_text(json.dumps(data, indent=1) + "\n")


def test_full_size_flood_never_locks_the_operator_out(router):
    import zenoh
    kd = router.keydir
    stop = threading.Event()
    op_times: list[float] = []
    node_times: list[float] = []
    rss: list[float] = []
    waves: list[dict] = []
    puts = {"sent": 0, "big_delivered": 0, "small_delivered": 0}

    def every(period_s, fn):
        def loop():
            while not stop.is_set():
                fn()
                stop.wait(period_s)
        t = threading.Thread(target=loop, daemon=True)
        t.start()
        return t

    def big_puts():
        big = b"x" * (PUT_MB * 1024 * 1024)
        with zenoh.open(client_config(kd, "asv-operator", router.guarded + f"#bind={PUTS_FROM}:0")) as op:
            while not stop.is_set():
                op.put("asv/@v1/asv1/goal/set", big)
                op.put("asv/@v1/asv1/goal/set", b"small")
                puts["sent"] += 1
                stop.wait(PUT_EVERY_S)

    def on_goal(sample):
        n = len(sample.payload.to_bytes())
        puts["big_delivered" if n > 1000 else "small_delivered"] += 1

    flood, opened = start_flood(router, SESSIONS, SESSIONS_FROM)
    threads = []
    try:
        with zenoh.open(client_config(kd, "asv-node", router.direct)) as node:
            node.declare_subscriber("asv/@v1/asv1/goal/set", on_goal)
            threads = [every(0.5, lambda: op_times.append(connect_time_s(kd, "asv-operator", router.guarded))),
                       every(3.0, lambda: node_times.append(connect_time_s(kd, "asv-node", router.direct))),
                       every(1.0, lambda: rss.append(_rss_mb(router.proc.pid)))]
            putter = threading.Thread(target=big_puts, daemon=True)
            putter.start()
            threads.append(putter)
            t0 = time.monotonic()
            while time.monotonic() - t0 < DURATION_S:
                held = raw_wave(router.guard, WAVE_SIZE, WAVES_FROM)
                waves.append({"at_s": round(time.monotonic() - t0, 1), "connected": len(held)})
                stop.wait(WAVE_EVERY_S)
                for s in held:
                    s.close()
            stop.set()
            for t in threads:
                t.join(30)
            time.sleep(1.0)
    finally:
        stop.set()
        stop_flood(flood)
    peak = None
    for line in Path(f"/proc/{router.proc.pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            peak = int(line.split()[1]) / 1024.0
    result = {"duration_s": DURATION_S, "waves": waves, "admitted_sessions_opened": opened,
              "operator_connect": _summary(op_times), "node_rejoin": _summary(node_times),
              "puts": puts, "router_rss_max_mb": round(max(rss), 1), "router_peak_mb": round(peak, 1),
              "load_average": os.getloadavg()}
    _report("full_size_flood", result)
    assert len(waves) >= 5 and all(w["connected"] >= 100 for w in waves), waves
    assert 0 < opened <= 8, opened
    assert op_times and max(op_times) < 2.0, result["operator_connect"]
    assert node_times and max(node_times) < 2.0, result["node_rejoin"]
    assert puts["sent"] >= 5 and puts["big_delivered"] == 0 and puts["small_delivered"] > 0, puts
    assert peak < MEMORY_MAX_MB


def test_full_size_spread_flood_with_an_admitted_certificate(own_router):
    """349 addresses, one stolen asv-monitor certificate: the guard forwards its share and no more; the
    boat's processes keep their reserve; the operator station is out until the certificate is
    revoked -- how long that takes after `revoke` + reload is the figure."""
    own, kd = own_router, own_router.keydir
    t0 = time.monotonic()
    flood, opened = start_flood(own, SESSIONS, "spread")
    opened_in_s = time.monotonic() - t0
    try:
        node = [connect_time_s(kd, "asv-node", own.direct) for _ in range(5)]
        during = [connect_time_s(kd, "asv-operator", own.guarded) for _ in range(5)]
        t_revoke = time.monotonic()
        assert provision(kd, "revoke", "asv-monitor").returncode == 0
        own.reload()
        attempts = []          # (s after the revocation, connect s): the flood's clients keep retrying
        while time.monotonic() - t_revoke < 60:
            attempts.append((time.monotonic() - t_revoke, connect_time_s(kd, "asv-operator", own.guarded)))
            time.sleep(0.3)
    finally:
        stop_flood(flood)
    first_in = next((t for t, d in attempts if d < 2.0), None)
    stable_from = next((t for i, (t, d) in enumerate(attempts) if all(x < 2.0 for _, x in attempts[i:])), None)
    result = {"addresses": SESSIONS, "sessions_opened": opened, "opened_in_s": round(opened_in_s, 1),
              "node_rejoin": _summary(node), "operator_during": _summary(during),
              "operator_first_in_after_revoke_s": None if first_in is None else round(first_in, 1),
              "operator_in_for_good_after_revoke_s": None if stable_from is None else round(stable_from, 1),
              "operator_after_revoke": _summary([d for _, d in attempts]), "load_average": os.getloadavg()}
    _report("spread_flood_admitted_certificate", result)
    assert opened == 64 - LOCAL_SESSION_RESERVE and max(node) < 2.0
    assert stable_from is not None and stable_from < 50.0


def test_full_size_raw_waves_without_the_guard(router):
    """The control: the same waves straight at the router's TLS listener (what the issue measured),
    how long the operator then waits for a session."""
    stop = threading.Event()
    attempts: list[tuple[float, float]] = []          # (started at, seconds to connect; inf: refused)

    def probe():
        while not stop.is_set():
            t = time.monotonic()
            attempts.append((t, connect_time_s(router.keydir, "asv-operator", router.inner_endpoint)))
            stop.wait(0.5)
    th = threading.Thread(target=probe, daemon=True)
    th.start()
    t0 = time.monotonic()
    try:
        for _ in range(3):
            held = raw_wave(router.inner, WAVE_SIZE, WAVES_FROM)
            stop.wait(WAVE_EVERY_S)
            for s in held:
                s.close()
    finally:
        stop.set()
        th.join(60)
    times = [d for _, d in attempts]
    result = {"waves": 3, "every_s": WAVE_EVERY_S, "operator_connect": _summary(times),
              "slower_than_2_s": sum(d > 2.0 for d in times),
              "longest_lockout_s": round(_longest_lockout_s([(t - t0, d) for t, d in attempts]), 1),
              "load_average": os.getloadavg()}
    _report("raw_waves_without_guard", result)
    assert max(times) > 2.0          # the stall the guard exists for (zenoh#2685)


def test_full_size_spread_fake_handshakes(router):
    """Fake TLS records from 349 addresses: each address is banned after 3 failed handshakes, but
    each of those costs the router's acceptor 100 ms (zenoh#2685) -- how long the operator is out."""
    import socket
    stop = threading.Event()
    sources = [f"127.0.{1 + i // 250}.{2 + i % 250}" for i in range(SESSIONS)]
    sent = [0]

    def attacker(mine):
        while not stop.is_set():
            for src in mine:
                if stop.is_set():
                    break
                s = socket.socket()
                try:
                    s.bind((src, 0))
                    s.settimeout(1.0)
                    s.connect(("127.0.0.1", router.guard))
                    s.sendall(b"\x16\x03\x01\x00\x05hello")
                    sent[0] += 1
                except OSError:
                    pass
                finally:
                    s.close()
    attempts: list[tuple[float, float]] = []
    threads = [threading.Thread(target=attacker, args=(sources[i::8],), daemon=True) for i in range(8)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    try:
        while time.monotonic() - t0 < 90.0:
            t = time.monotonic() - t0
            attempts.append((t, connect_time_s(router.keydir, "asv-operator", router.guarded)))
            time.sleep(0.5)
    finally:
        stop.set()
        for t in threads:
            t.join(30)
    out_s = _longest_lockout_s(attempts)
    banned = router.log.read_text().count("failed TLS handshakes")
    result = {"addresses": SESSIONS, "fake_handshakes_sent": sent[0], "sources_banned": banned,
              "operator_connect": _summary([d for _, d in attempts]), "longest_lockout_s": round(out_s, 1),
              "load_average": os.getloadavg()}
    _report("spread_fake_handshakes", result)
    assert banned >= SESSIONS * 0.9

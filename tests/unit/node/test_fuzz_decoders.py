"""Hostile input on the Zenoh decoders and the AIS NMEA path, in-process.

10,000 hypothesis cases per decoder in CI (ASV_FUZZ_EXAMPLES=N for a longer run;
fixed seed, generation only, no shrinking
phases): random bytes, truncations, byte flips and structural mutations of the
valid example messages in interfaces/examples.  No exception but WireError
escapes a decoder; the node's ingest handlers count every JSON sample exactly once
(accepted or rejected by reason); valid traffic interleaved with garbage still gets
through; memory and the track store stay bounded under a flood of junk.
"""

from __future__ import annotations

import json
import math
import os
import random
import time
import tomllib
import tracemalloc

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from asv_autonomy.interfaces import wire
from asv_autonomy.feeds.ais import AisDecoder, encode_position_nmea, encode_static_nmea
from repo_paths import REPO

ROOT = REPO
EXAMPLES = ROOT / "interfaces" / "examples"
N = int(os.environ.get("ASV_FUZZ_EXAMPLES", "10000"))   # CI: 10,000 per decoder; more for a long run
FUZZ = settings(max_examples=N, deadline=None, derandomize=True, database=None, phases=(Phase.generate,),
                suppress_health_check=list(HealthCheck))

DECODERS = {
    "ownship_state": wire.decode_ownship_state, "ais_track": wire.decode_ais_track,
    "radar_track": wire.decode_radar_track, "goal_request": wire.decode_goal_request,
    "goal_reply": wire.decode_goal_reply, "plan": wire.decode_plan, "risk_map": wire.decode_risk_map,
    "status": wire.decode_status,
}
INPUTS = {"ownship_state", "ais_track", "radar_track", "goal_request"}   # decoders that take vessel/now


def _example(name: str) -> dict:
    return json.loads((EXAMPLES / f"{name}.json").read_text())


# Payloads are built from one hypothesis-drawn seed with a plain PRNG: cheap per case
# (10,000 cases per decoder stay within seconds) and reproducible from the seed.
def _rand_json(rng, depth=0):
    r = rng.random()
    if depth > 2 or r < 0.6:
        return rng.choice([None, True, False, 0, -1, 2**63, -2**70, 1e308, -1e-308, 0.5, 1e9, -999.0, "", "x" * 70,
                           "asv1", "\u0000", "\ud800", "NaN", rng.random() * 1e4, rng.randint(-10**6, 10**6)])
    if r < 0.8:
        return [_rand_json(rng, depth + 1) for _ in range(rng.randint(0, 4))]
    return {rng.choice(["a", "lat_deg", "schema", "", "stamp_utc_s"]): _rand_json(rng, depth + 1)
            for _ in range(rng.randint(0, 3))}


def _paths(obj, prefix=()):
    if prefix:
        yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:3]):
            yield from _paths(v, prefix + (i,))


_PATHS: dict[int, tuple] = {}


def _copy_along(obj, path):
    """``obj`` with fresh shallow copies of the containers along ``path`` (all else shared with
    the valid example, which is never written to), and the container holding ``path[-1]``."""
    root = obj.copy()
    parent = root
    for k in path[:-1]:
        child = parent[k]
        if not isinstance(child, (dict, list)):
            raise TypeError(k)
        parent[k] = parent = child.copy()
    return root, parent


def mutate(rng, base: dict) -> bytes:
    """A structurally mutated, possibly truncated / bit-flipped copy of a valid message."""
    # a deep copy and a path walk of each example per case cost more than the decoding
    hit = _PATHS.get(id(base))
    if hit is None or hit[0] is not base:          # (holding the example keeps its id unique)
        hit = _PATHS[id(base)] = (base, list(_paths(base)))
    paths = hit[1]
    obj = base
    for _ in range(rng.randint(1, 3)):
        path = rng.choice(paths)
        try:
            new, parent = _copy_along(obj, path)
            op = rng.random()
            if op < 0.6:
                parent[path[-1]] = _rand_json(rng)
            elif isinstance(parent, dict):
                if op < 0.8:
                    parent.pop(path[-1], None)
                else:
                    parent["extra_" + str(rng.randint(0, 9))] = _rand_json(rng)
            obj = new
        except (KeyError, IndexError, TypeError):
            pass                   # an earlier mutation removed or replaced this path
    raw = json.dumps(obj).encode()
    tail = rng.random()
    if tail < 0.2:
        raw = raw[:rng.randint(0, max(0, len(raw) - 1))]
    elif tail < 0.4 and raw:
        i = rng.randrange(len(raw))
        raw = raw[:i] + bytes([raw[i] ^ (1 << rng.randrange(8))]) + raw[i + 1:]
    elif tail < 0.45:
        raw = rng.randbytes(rng.randint(1, 8)) + raw
    return raw


def payload(seed: int, base: dict) -> bytes:
    rng = random.Random(seed)
    r = rng.random()
    if r < 0.25:
        return rng.randbytes(rng.randint(0, 300))
    if r < 0.3:
        return json.dumps(_rand_json(rng)).encode()
    if r < 0.31:
        return rng.choice([b"[" * 5000 + b"]" * 5000, b'{"a":' * 3000, b"1" * 70000, b'"' + b"\\" * 100])
    return mutate(rng, base)


seeds = st.integers(0, 2**63)


def test_every_decoder_raises_only_wireerror():
    """One hypothesis case feeds each decoder its own mutated message (10,000 per decoder)."""
    bases = {name: _example(name) for name in DECODERS}
    kws = {name: ({"vessel_id": ex.get("vessel_id"), "now_utc_s": ex.get("stamp_utc_s")} if name in INPUTS else {})
           for name, ex in bases.items()}
    seen = {name: {"ok": 0, "rejected": 0, "reasons": set()} for name in DECODERS}

    @FUZZ
    @given(seed=seeds)
    def case(seed):
        for k, (name, decode) in enumerate(DECODERS.items()):
            raw = payload(seed + k, bases[name])
            try:
                decode(raw, **kws[name])
                seen[name]["ok"] += 1
            except wire.WireError as exc:
                assert exc.reason and isinstance(exc.reason, str)
                seen[name]["rejected"] += 1
                seen[name]["reasons"].add(exc.reason)

    case()
    for name, s in seen.items():
        assert s["ok"] + s["rejected"] >= N, name
        # the mutations are not toothless: most are rejected, for several different reasons
        assert s["rejected"] > N // 2 and len(s["reasons"]) >= 3, (name, s)


# --------------------------------------------------------------------------- the node's ingest handlers
class _Payload:
    def __init__(self, b: bytes):
        self.b = b

    def to_bytes(self) -> bytes:
        return self.b


class _Sample:
    def __init__(self, b: bytes):
        self.payload = _Payload(b)


@pytest.fixture(scope="module")
def node():
    from asv_autonomy.node.app import Node
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.scenario import parse_scenario
    from node_fakes import SCENE_TOML, fake_core
    sc = parse_scenario(tomllib.loads(SCENE_TOML), "scene.toml")
    return Node(parse_config({"node": {"vessel_id": "testboat"}, "goal": {"source": "none"}}), scenario=sc,
                core=fake_core())


def _valid(kind: str, i: int) -> bytes:
    now = time.time()
    lat, lon = 59.9 + 1e-5 * (i % 50), 10.7
    if kind == "radar":
        return wire.encode_radar_track(wire.RadarTrackMsg("testboat", now, f"r{i % 7}", lat, lon, 90.0, 1.0))
    if kind == "ais":
        return wire.encode_ais_track(wire.AisTrackMsg("testboat", now, 257000100 + i % 7, lat, lon, 90.0, 1.0))
    return wire.encode_ownship_state(wire.OwnShipStateMsg("testboat", now, lat, lon, 0.0, 1.0))


def _total(node) -> int:
    return sum(node.received.values()) + sum(node.rejected.values())


def test_ingest_counts_every_sample_and_valid_traffic_survives_garbage(node):
    handlers = {"radar": node._on_radar, "ais": node._on_ais, "ownship": node._on_ownship}
    ex = {"radar": _example("radar_track"), "ais": _example("ais_track"), "ownship": _example("ownship_state")}
    for v in ex.values():
        v["vessel_id"] = "testboat"
    # stamped now (the node rejects stale stamps), encoded once: the encoder validates, which is slow
    pool = {kind: [_valid(kind, i) for i in range(200)] for kind in handlers}
    stats = {"valid": 0, "junk": 0}
    accepted0 = {k: node.received[k] for k in handlers}

    @FUZZ
    @given(seed=seeds)         # one draw: hypothesis's own cost per drawn value outweighs the handlers
    def case(seed):
        rng = random.Random(seed)
        kind, i = rng.choice(sorted(handlers)), rng.randrange(10**6)
        junk = payload(seed, ex[rng.choice(sorted(ex))])
        before = _total(node)
        handlers[kind](_Sample(junk))
        assert _total(node) == before + 1          # counted exactly once, one way or the other
        before = _total(node)
        acc, ooo = node.received[kind], node.rejected["out_of_order"]
        handlers[kind](_Sample(pool[kind][i % 200]))   # genuine traffic right after the junk
        assert _total(node) == before + 1
        # accepted - or, for an own-ship state older than the one held (the pool's stamps are in
        # order, its draws are not), counted out_of_order: never lost to the junk before it
        assert node.received[kind] == acc + 1 or (kind == "ownship" and node.rejected["out_of_order"] == ooo + 1)
        stats["valid"] += 1
        stats["junk"] += 1

    case()
    assert "internal_error" not in node.rejected, dict(node.rejected)
    assert sum(node.received[k] - accepted0[k] for k in handlers) + node.rejected["out_of_order"] >= stats["valid"]
    for t in node.store.targets():
        assert math.isfinite(t.east_m) and math.isfinite(t.north_m) and 0.0 <= t.speed_mps <= 30.0


def test_memory_and_track_store_stay_bounded_under_a_flood_of_fresh_ids(node):
    cap = node.store.config.max_tracks

    def flood(n, start):
        for i in range(start, start + n):
            node._on_radar(_Sample(wire.encode_radar_track(wire.RadarTrackMsg(
                "testboat", time.time(), f"flood{i}", 59.9 + 1e-6 * (i % 1000), 10.7, 0.0, 0.0))))
            node._on_radar(_Sample(b"\xff" * (i % 300)))

    flood(cap + 500, 0)                              # warm up: fill the store to its cap
    # at the cap a fresh id evicts the least recently heard track: fill it once more with
    # tracemalloc on, so the tracks evicted below were allocated under it and count as freed
    tracemalloc.start()
    flood(cap, 10**5)
    snap0 = tracemalloc.take_snapshot()
    evicted0 = node.store.evicted
    flood(5000, 10**6)
    snap1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    growth = sum(s.size_diff for s in snap1.compare_to(snap0, "filename"))
    assert len(node.store) <= cap and node.store.evicted - evicted0 == 5000
    assert growth < 2_000_000, f"heap grew {growth} bytes over 5000 fresh ids at the cap"


# --------------------------------------------------------------------------- AIS NMEA
def _valid_lines(i: int) -> list[str]:
    if i % 5 == 0:
        return encode_static_nmea(257000000 + i, f"SHIP{i % 97}", 20.0, 5.0, seq_id=i % 10)
    return encode_position_nmea(257000000 + i, 59.9 + 1e-4 * (i % 100), 10.7, 3.0, 90.0)


VALID_NMEA = [_valid_lines(i) for i in range(500)]      # pyais encoding is slow: a pool, drawn from by seed


def _nmea_junk(rng) -> str:
    r = rng.random()
    line = rng.choice(VALID_NMEA)[0]
    if r < 0.2:
        return "".join(chr(rng.randint(0, 0x2FF)) for _ in range(rng.randint(0, 120)))
    if r < 0.4:
        return f"!AIVDM,{rng.randint(-3, 12)},{rng.randint(-1, 12)},{rng.choice(['', '1', '9', 'x'])},A," \
               f"{rng.randbytes(rng.randint(0, 60)).hex()},0*{rng.randint(0, 255):02X}"
    if r < 0.6:
        return line[:rng.randint(0, len(line))]                                  # truncated
    if r < 0.8:
        k = rng.randrange(len(line))
        return line[:k] + chr(rng.randint(32, 126)) + line[k + 1:]               # wrong character / checksum
    # the first fragment of a two-part message whose second part never comes
    return encode_static_nmea(257000000 + rng.randint(0, 9999), "LOST", 10.0, 3.0, seq_id=rng.randint(0, 9))[0] \
        if rng.random() < 0.05 else rng.choice(VALID_NMEA[::5])[0]


def test_nmea_assembler_never_raises_bounded_and_valid_sentences_survive():
    dec = AisDecoder()
    stats = {"cases": 0, "max_pending": 0}
    clock = [0.0]

    @FUZZ
    @given(seed=seeds)
    def case(seed):
        rng = random.Random(seed)
        clock[0] += 0.01
        junk = [_nmea_junk(rng) for _ in range(rng.randint(1, 3))]
        try:
            dec.feed_and_use("\n".join(junk), clock[0])
            dec.feed_and_use("\n".join(junk).encode("utf-8", "surrogatepass"), clock[0])
        except Exception as exc:                     # the node's ingest relies on this
            raise AssertionError(f"feed raised {exc!r} on {junk!r}") from None
        i = rng.randrange(len(VALID_NMEA))
        updates = [d.update for d in dec.feed_and_use("\r\n".join(VALID_NMEA[i]), clock[0])]
        assert any(getattr(u, "mmsi", None) == 257000000 + i for u in updates), (junk, i)
        st = dec.status()
        assert st["lines"] == st["accepted"] + sum(st["rejected"].values()) + sum(st["ignored"].values()) \
            + st["pending"]
        stats["cases"] += 1
        stats["max_pending"] = max(stats["max_pending"], dec.pending)

    case()
    assert stats["cases"] >= N
    assert stats["max_pending"] <= 256          # AisDecoder's max_pending: lost fragments do not pile up

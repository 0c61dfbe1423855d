"""Hostile input on the MAVLink receive path: random bytes, truncated frames, wrong
CRC, wrong signature, unsigned frames on a signed link.

In-process: the parser exactly as :class:`MavlinkLink` builds it (MAVLink 2 dialect,
robust parsing, signing set up by ``setup_signing``, read through ``parse_stream``),
10,000 hypothesis cases.  Over loopback: a real link against a hostile "autopilot" that
mixes garbage into its heartbeats -- the link stays up, counts what it drops and hears every
genuine heartbeat.
"""

from __future__ import annotations

import os
import random
import socket
import threading
import time

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from asv_autonomy.mavlink.dialect import mavlink2
from asv_autonomy.mavlink.link import MavlinkLink
from asv_autonomy.mavlink.resync import parse_stream
from asv_autonomy.mavlink.signing import setup_signing, signing_counters, signing_timestamp

KEY = bytes(range(32))
N = int(os.environ.get("ASV_FUZZ_EXAMPLES", "10000"))   # CI: 10,000; more for a long run
FUZZ = settings(max_examples=N, deadline=None, derandomize=True, database=None, phases=(Phase.generate,),
                suppress_health_check=list(HealthCheck))


class _Sink:
    def write(self, buf):
        pass


def _mav(key: bytes | None = KEY, system: int = 1, component: int = 1):
    m = mavlink2.MAVLink(_Sink(), srcSystem=system, srcComponent=component)
    m.robust_parsing = True          # as MavlinkLink._connect
    if key is not None:
        setup_signing(m, key, link_id=0)
    return m


def _heartbeat(m) -> bytes:
    return m.heartbeat_encode(mavlink2.MAV_TYPE_SURFACE_BOAT, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                              mavlink2.MAV_STATE_ACTIVE).pack(m)


def _heartbeats(msgs) -> int:
    return sum(m.get_type() == "HEARTBEAT" for m in msgs)


# One hostile chunk: what a noisy UART or an attacker can put on the wire.  Built from a
# hypothesis-drawn seed with a plain PRNG (as the decoder fuzz does): drawing nested strategies
# cost hypothesis ~4 ms a case, five times the parsing under test.
def _garbage(rng, tx) -> bytes:
    kind = rng.randrange(7)
    if kind == 0:                                                    # random bytes
        return rng.randbytes(rng.randint(0, 300))
    if kind == 4:                                                    # wrong signature
        return _heartbeat(_mav(rng.randbytes(32)))
    if kind == 5:                                                    # unsigned
        return _heartbeat(_mav(None))
    if kind == 6:                                                    # fake start markers
        return b"\xfd" + rng.randbytes(rng.randint(0, 40))
    frame = _heartbeat(tx)
    if kind == 1:                                                    # truncated
        return frame[:rng.randint(0, 33)]
    if kind == 2:                                                    # one bit flipped
        k = rng.randint(0, 33)
        return frame[:k] + bytes([frame[k] ^ (1 << rng.randint(0, 7))]) + frame[k + 1:]
    return frame[:-15] + bytes([frame[-15] ^ 0xFF]) + frame[-14:]   # wrong CRC


def _with_start_markers(ts: int, rng) -> int:
    """``ts``, in half the cases with a start marker (0xFD/0xFE) put into one of its slowly
    changing bytes 1-5.  There it sits in every frame for hundreds of frames (byte 1) or for
    minutes to years (bytes 2-5); plain pymavlink re-synced on it frame after frame and lost
    every genuine heartbeat after the garbage (2,500 of 5,000 cases).  Never behind ``ts``:
    a fresh receiver refuses a new stream more than a minute behind its clock."""
    if rng.random() < 0.5:
        return ts
    k = rng.randint(1, 5)
    marked = (ts & ~(0xFF << (8 * k))) | (rng.choice((0xFD, 0xFE)) << (8 * k))
    if marked < ts:                   # byte k was 0xFE/0xFF: carry into the byte above
        marked += 1 << (8 * (k + 1))
    return marked if marked < 1 << 47 else ts     # the field is 48 bits: keep headroom


GENUINE_AFTER = 20


def test_parser_never_raises_and_every_genuine_frame_after_garbage_gets_through():
    marked = {"cases": 0}

    @FUZZ
    @given(seed=st.integers(0, 2**63))
    def case(seed):
        rng = random.Random(seed)
        # Each case is a fresh link, so no case depends on the ones before it.  (A shared
        # sender whose timestamp ratcheted up case after case once went backwards here; a
        # junk frame sent before the bump, truncated and completed by the next chunk's first
        # byte (1 in 256), was then newer than every genuine frame after it -- which the
        # receiver rightly refused as replays.)
        tx, rx = _mav(), _mav(component=191)
        now = tx.signing.timestamp
        tx.signing.timestamp = _with_start_markers(now, rng)
        marked["cases"] += tx.signing.timestamp != now
        junk = [_garbage(rng, tx) for _ in range(rng.randint(1, 4))]   # sent before what follows
        assert _heartbeats(parse_stream(rx, _heartbeat(tx))) == 1
        for chunk in junk:
            parse_stream(rx, chunk)      # must not raise (MavlinkLink would lose the whole chunk)
        # A stray start marker makes the parser wait for up to 280 bytes (8 heartbeats) before it
        # can tell the frame is false; parse_stream then re-scans those bytes, so not one genuine
        # heartbeat after the garbage is lost, whatever the timestamp bytes hold.
        got = sum(_heartbeats(parse_stream(rx, _heartbeat(tx))) for _ in range(GENUINE_AFTER))
        assert got == GENUINE_AFTER, (got, hex(tx.signing.timestamp), [c.hex() for c in junk])
        # bounded: the parser holds at most one partial frame
        assert len(rx.buf) - rx.buf_index <= 280

    case()
    assert marked["cases"] > 0.2 * N      # the hard timestamps were drawn


def test_plain_pymavlink_loses_frames_that_parse_stream_keeps():
    """The reason parse_stream exists: a stray start marker with the largest length byte (280
    bytes, 8 heartbeats, swallowed by plain pymavlink), then genuine heartbeats whose signing
    timestamp holds a 0xFD in byte 3 (as it does for 167 s in every 43,000)."""
    def stream(tx):
        return b"\xfd\xff" + b"".join(_heartbeat(tx) for _ in range(GENUINE_AFTER))

    counts = {}
    for name, parse in (("plain", lambda rx, b: rx.parse_buffer(b) or []), ("resync", parse_stream)):
        tx, rx = _mav(), _mav(component=191)
        now = signing_timestamp()
        marked = (now & ~(0xFF << 24)) | (0xFD << 24)
        tx.signing.timestamp = marked if marked >= now else marked + (1 << 32)   # never behind rx's clock
        assert _heartbeats(parse(rx, _heartbeat(tx))) == 1
        counts[name] = _heartbeats(parse(rx, stream(tx)))
    assert counts["resync"] == GENUINE_AFTER
    assert counts["plain"] <= GENUINE_AFTER - 8, counts


def test_one_forged_frame_does_not_lock_out_the_genuine_sender():
    """pymavlink stores a stream's timestamp before checking the signature; setup_signing
    must verify first (regression: one forged high-timestamp frame blocked every later one)."""
    tx, rx = _mav(), _mav(component=191)
    assert _heartbeats(parse_stream(rx, _heartbeat(tx))) == 1
    forger = _mav(os.urandom(32))                      # same system/component, wrong key
    forger.signing.timestamp = tx.signing.timestamp + 10**9
    forged = _heartbeat(forger)
    noisy = bytearray(_heartbeat(tx))
    noisy[-8] ^= 0x80                                  # noise in the timestamp (not covered by the CRC)
    for bad in (forged, bytes(noisy)):
        assert _heartbeats(parse_stream(rx, bad)) == 0
    # 14 = 5 + the 9 heartbeats (280 bytes) a start marker inside a rejected frame can hold back
    assert sum(_heartbeats(parse_stream(rx, _heartbeat(tx))) for _ in range(14)) == 14
    c = signing_counters(rx)
    assert c["bad_signature"] >= 2


def test_unsigned_frames_are_dropped_and_counted_on_a_signed_link():
    tx, rx = _mav(None), _mav(component=191)
    for _ in range(10):
        assert _heartbeats(parse_stream(rx, _heartbeat(tx))) == 0
    assert signing_counters(rx)["unsigned"] == 10


# --------------------------------------------------------------------------- over loopback
class HostileAutopilot:
    """TCP server on 127.0.0.1 sending signed heartbeats with garbage between them.

    ``timestamp_marker``: a start marker put into byte 3 of the signing timestamp, the worst
    case for re-synchronisation (see _with_start_markers)."""

    def __init__(self, key: bytes, timestamp_marker: int | None = None):
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.key = key
        self.stop = threading.Event()
        self.quiet = threading.Event()          # set: keep the connection, send nothing
        self.timestamp_marker = timestamp_marker
        self.sent_valid = 0
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        import random
        rng = random.Random(1)
        self.srv.settimeout(0.2)
        conn = None
        while not self.stop.is_set() and conn is None:
            try:
                conn, _ = self.srv.accept()
            except socket.timeout:
                continue
        if conn is None:
            return
        ap = _mav(self.key, system=1, component=1)
        if self.timestamp_marker is not None:
            ts = ap.signing.timestamp
            ap.signing.timestamp = (ts & ~(0xFF << 24)) | (self.timestamp_marker << 24) | (1 << 44)
        forger = _mav(os.urandom(32), system=1, component=1)
        with conn:
            while not self.stop.is_set():
                if self.quiet.is_set():
                    time.sleep(0.02)
                    continue
                junk = rng.choice([bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 200))),
                                   _heartbeat(forger), _heartbeat(_mav(None)), _heartbeat(ap)[:20]])
                forger.signing.timestamp += 10**7          # forged frames from "the future"
                try:
                    conn.sendall(junk + b"".join(_heartbeat(ap) for _ in range(10)))
                except OSError:
                    return
                self.sent_valid += 10
                time.sleep(0.02)

    def close(self):
        self.stop.set()
        self.t.join(3)
        self.srv.close()


@pytest.mark.integration
@pytest.mark.parametrize("timestamp_marker", [None, 0xFD], ids=["clock", "marker-in-timestamp"])
def test_link_hears_every_genuine_heartbeat_through_garbage_and_forgeries(timestamp_marker):
    ap = HostileAutopilot(KEY, timestamp_marker)
    link = MavlinkLink(f"tcp:127.0.0.1:{ap.port}", signing_key=KEY, heartbeat_timeout_s=1.0, name="fuzz")
    try:
        link.start()
        assert link.wait_autopilot(5.0)
        # at least 2.5 s of hostile traffic, and until both kinds of rejection have been counted
        # (a loaded machine sends fewer junk frames per second; the counts, not the time, matter)
        t_end = time.monotonic() + 2.5
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and (time.monotonic() < t_end or link.dropped["bad_signature"] <= 10
                                               or link.dropped["unsigned"] <= 10):
            time.sleep(0.1)
        # never lost the autopilot for longer than the heartbeat timeout
        assert link.autopilot_alive and link.heartbeat_losses == 0 and link.disconnects == 0
        assert link.dropped["bad_signature"] > 10 and link.dropped["unsigned"] > 10
        # every genuine heartbeat sent was heard: let the reader drain, then count exactly
        ap.quiet.set()
        time.sleep(0.3)
        sent = ap.sent_valid
        heard = link.rx_count
        for _ in range(30):
            if heard >= sent:
                break
            time.sleep(0.1)
            heard = link.rx_count
        assert heard == sent, (heard, sent, link.status())
    finally:
        link.close()
        ap.close()

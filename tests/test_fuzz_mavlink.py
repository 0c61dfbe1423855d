"""Hostile input on the MAVLink receive path: random bytes, truncated frames, wrong
CRC, wrong signature, unsigned frames on a signed link.

In-process: the parser exactly as :class:`MavlinkLink` builds it (MAVLink 2 dialect,
robust parsing, signing set up by ``setup_signing``), 10,000 hypothesis cases.  Over
loopback: a real link against a hostile "autopilot" that mixes garbage into its
heartbeats -- the link stays up, counts what it drops and keeps hearing the autopilot.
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


def _benign_timestamp(ts: int) -> int:
    """The next signing timestamp >= ts whose slowly changing bytes hold no start marker.

    A 0xFD/0xFE in byte 1-5 of the timestamp sits in every frame for hundreds of frames (byte 1)
    or longer, and pymavlink can re-sync on it frame after frame: then "after how many frames does
    a genuine heartbeat get through" depends on the wall clock at which the test runs.  The
    recovery bound below is about the garbage, so the stream starts where bytes 1-5 are clear
    for the next 2,000 frames (byte 0 still sweeps every value)."""
    ts = (ts | 0xFFFF) + 1                                # bytes 0-1 = 0: byte 1 stays < 8 for 2,048 frames
    while any(((ts >> (8 * k)) & 0xFF) in (0xFD, 0xFE) for k in range(2, 6)):
        ts += 1 << 16
    return ts


def test_parser_never_raises_and_genuine_frames_get_through_after_garbage():
    tx = _mav()
    worst = {"frames": 0, "cases": 0}

    @FUZZ
    @given(seed=st.integers(0, 2**63))
    def case(seed):
        rng = random.Random(seed)
        junk = [_garbage(rng, tx) for _ in range(rng.randint(1, 4))]
        rx = _mav(component=191)
        # a fresh receiver accepts a new stream only if it is < 1 min behind its clock; a real
        # sender's clock moves on between cases, so move tx's along (it only counts frames)
        tx.signing.timestamp = _benign_timestamp(max(tx.signing.timestamp, signing_timestamp()))
        assert _heartbeats(rx.parse_buffer(_heartbeat(tx))) == 1
        for chunk in junk:
            rx.parse_buffer(chunk)       # must not raise (MavlinkLink would lose the whole chunk)
        # A stray start marker makes the parser wait for up to 280 bytes, and a marker
        # inside those can start another wait.  Worst case seen: a 0xFE (MAVLink 1 magic)
        # in the slowly changing bytes of the signing timestamp, on which pymavlink re-syncs
        # frame after frame until that byte changes (~256 frames, twice if the next byte is
        # a marker too).  Typical: <= 20 frames.
        for n in range(1, 600):
            if _heartbeats(rx.parse_buffer(_heartbeat(tx)) or []):
                break
        else:
            raise AssertionError("genuine heartbeats never got through after the garbage")
        worst["frames"] = max(worst["frames"], n)
        worst["cases"] += 1
        # bounded: the parser holds at most one partial frame
        assert len(rx.buf) - rx.buf_index <= 280

    case()
    assert worst["cases"] >= 0.9 * N
    assert worst["frames"] > 1          # the garbage did bite sometimes (the strategies are not toothless)


def test_one_forged_frame_does_not_lock_out_the_genuine_sender():
    """pymavlink stores a stream's timestamp before checking the signature; setup_signing
    must verify first (regression: one forged high-timestamp frame blocked every later one)."""
    tx, rx = _mav(), _mav(component=191)
    assert _heartbeats(rx.parse_buffer(_heartbeat(tx))) == 1
    forger = _mav(os.urandom(32))                      # same system/component, wrong key
    forger.signing.timestamp = tx.signing.timestamp + 10**9
    forged = _heartbeat(forger)
    noisy = bytearray(_heartbeat(tx))
    noisy[-8] ^= 0x80                                  # noise in the timestamp (not covered by the CRC)
    for bad in (forged, bytes(noisy)):
        assert _heartbeats(rx.parse_buffer(bad) or []) == 0
    assert sum(_heartbeats(rx.parse_buffer(_heartbeat(tx)) or []) for _ in range(5)) == 5
    c = signing_counters(rx)
    assert c["bad_signature"] >= 2


def test_unsigned_frames_are_dropped_and_counted_on_a_signed_link():
    tx, rx = _mav(None), _mav(component=191)
    for _ in range(10):
        assert _heartbeats(rx.parse_buffer(_heartbeat(tx)) or []) == 0
    assert signing_counters(rx)["unsigned"] == 10


# --------------------------------------------------------------------------- over loopback
class HostileAutopilot:
    """TCP server on 127.0.0.1 sending signed heartbeats with garbage between them."""

    def __init__(self, key: bytes):
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.key = key
        self.stop = threading.Event()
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
        forger = _mav(os.urandom(32), system=1, component=1)
        with conn:
            while not self.stop.is_set():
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
def test_link_keeps_hearing_the_autopilot_through_garbage_and_forgeries():
    ap = HostileAutopilot(KEY)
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
        heard = link.rx_count
        assert heard > 0.5 * ap.sent_valid, (heard, ap.sent_valid)
    finally:
        link.close()
        ap.close()

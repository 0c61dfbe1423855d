"""MAVLink 2 message signing: key files and per-connection setup.

Key file format: 32 raw bytes, or 64 hex characters (one line), or any other text
line, which is hashed with SHA-256 the way MAVProxy's ``signing setup <passphrase>``
derives a key.  The same file must be given to both ends of the link.
"""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

# Signing timestamps count 10 microsecond units since 2015-01-01 00:00:00 UTC.
_EPOCH_2015_S = 1420070400


def load_key(path: str | os.PathLike) -> bytes:
    raw = Path(path).read_bytes()
    if len(raw) == 32:
        return raw
    text = raw.decode("utf-8", errors="strict").strip()
    if not text:
        raise ValueError(f"{path}: empty signing key file")
    try:
        key = bytes.fromhex(text)
        if len(key) == 32:
            return key
    except ValueError:
        pass
    return hashlib.sha256(text.encode()).digest()


def write_key(path: str | os.PathLike, key: bytes | None = None) -> bytes:
    """Write a (new random) key as hex, readable only by the owner."""
    key = os.urandom(32) if key is None else bytes(key)
    if len(key) != 32:
        raise ValueError("a MAVLink signing key is 32 bytes")
    p = Path(path)
    p.write_text(key.hex() + "\n")
    os.chmod(p, 0o600)
    return key


def signing_timestamp(now_utc_s: float | None = None) -> int:
    t = time.time() if now_utc_s is None else now_utc_s
    return max(0, int((t - _EPOCH_2015_S) * 100_000))


def setup_signing(mav, key: bytes, *, link_id: int = 0, timestamp: int | None = None) -> None:
    """Sign everything ``mav`` sends and reject every unsigned or wrongly signed
    message it receives.  Rejections surface as MAVLink_bad_data and in the
    counters of :func:`signing_counters`."""
    mav.signing.secret_key = bytes(key)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = int(link_id) & 0xFF
    # Never behind the wall clock (a peer rejects a new stream more than a minute old),
    # never behind what this link already used (replay protection on reconnect).
    mav.signing.timestamp = max(int(mav.signing.timestamp), signing_timestamp(), int(timestamp or 0))
    # A callback that always refuses: pymavlink then counts unsigned rejections.
    mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: False
    _verify_before_replay_state(mav)


def keep_timestamp_current(mav) -> None:
    """Advance the outgoing signing timestamp to the wall clock when it has fallen behind.

    pymavlink only adds one per signed packet, so on a quiet link the timestamp drifts
    behind real time; a peer that restarts (ArduPilot after a reboot, behind a router that
    keeps our socket) rejects a stream more than a minute old.  The spec derives it from
    system time; it must only never go backwards, which max() guarantees."""
    if getattr(mav, "signing", None) is not None and mav.signing.sign_outgoing:
        mav.signing.timestamp = max(int(mav.signing.timestamp), signing_timestamp())


def _verify_before_replay_state(mav) -> None:
    """pymavlink (2.4.x) records a stream's timestamp *before* checking the signature, so
    one forged frame -- or line noise in the unprotected signature block -- with a high
    timestamp makes every later genuine frame "old" and locks the link out.  Check the
    HMAC first; only authentic frames reach the replay logic."""
    if getattr(mav, "_asv_verified_signing", False):
        return
    original = mav.check_signature

    def check_signature(msgbuf, src_system, src_component):
        h = hashlib.sha256()
        h.update(mav.signing.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return False
        return original(msgbuf, src_system, src_component)

    mav.check_signature = check_signature
    mav._asv_verified_signing = True


def signing_counters(mav) -> dict[str, int]:
    """{'bad_signature', 'unsigned'} messages dropped so far by this parser."""
    s = mav.signing
    # pymavlink counts a bad signature in badsig_count AND (via the callback) in reject_count.
    return {"bad_signature": int(s.badsig_count), "unsigned": max(0, int(s.reject_count) - int(s.badsig_count))}


def mavlink_key_problem(mavlink: dict | None) -> str | None:
    """A signing key file that is missing, not a regular file, or readable by group/others."""
    if not mavlink or not mavlink.get("signing_key_file"):
        return None
    from asv_autonomy.interfaces.command_auth import key_file_problem
    why = key_file_problem(mavlink["signing_key_file"])
    return f"mavlink.signing_key_file: {why}" if why else None

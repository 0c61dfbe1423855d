"""Operator requests with authority: HMAC-SHA256 over a canonical form, a nonce, a short validity.

Goal, route, clear, hold and resume requests reach the node only inside an
``asv.signed_request/v1`` envelope (interfaces/commands.md is the language-neutral
description; this module is its reference implementation):

    canonical = "\\n".join(["asv.signed_request/v1", vessel_id, key_id, nonce,
                            str(issued_ms), str(expires_ms), body_schema, body]).encode("utf-8")
    mac = hex(HMAC-SHA256(key, canonical))

``body`` is the base64 text of the inner request's JSON bytes exactly as sent, so no JSON
canonicalisation is needed; every other field is restricted by the schema to characters
without a line break, so the joined form is unambiguous.

The node (:class:`Verifier`) refuses, by reason: an unknown key id, a wrong MAC, a request
not yet valid or expired (clock skew ``max_skew_s`` allowed either way), one valid for longer
than ``max_validity_s``, one issued before the node started (its nonce memory begins then), and
a nonce it has seen (replay).  Only a request whose MAC verifies reaches the nonce memory, so
strangers cannot fill it; it forgets a nonce once the request has expired.

Keyring files (node and operator alike): UTF-8 text, one key per line ``KEY_ID HEX``
(HEX: 64 hex digits, 32 random bytes), ``#`` starts a comment; mode 0600.
"""

from __future__ import annotations

import base64
import binascii
import hmac
import os
import re
import secrets
import stat
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from hashlib import sha256
from pathlib import Path
from typing import Callable

from asv_autonomy.interfaces import wire
from asv_autonomy.interfaces.keys import check_id

DOMAIN = "asv.signed_request/v1"
_HEX64 = re.compile(r"[0-9a-fA-F]{64}")


class KeyFileError(ValueError):
    """A keyring file that is missing, unreadable, malformed or readable by others."""


# --------------------------------------------------------------------------- key files
def parse_keyring(text: str, source: str = "<keyring>") -> dict[str, bytes]:
    keys: dict[str, bytes] = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2 or not _HEX64.fullmatch(parts[1]):
            raise KeyFileError(f"{source}:{n}: expected 'KEY_ID HEX' with 64 hex digits")
        try:
            check_id(parts[0], "key id")
        except ValueError as exc:
            raise KeyFileError(f"{source}:{n}: {exc}") from None
        if parts[0] in keys:
            raise KeyFileError(f"{source}:{n}: key id {parts[0]!r} given twice")
        keys[parts[0]] = bytes.fromhex(parts[1])
    if not keys:
        raise KeyFileError(f"{source}: no key in the file")
    return keys


def key_file_problem(path: str | os.PathLike) -> str | None:
    """Why a secret file must not be used: missing, not a regular file, readable by group/others."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        return f"{p} does not exist"
    except OSError as exc:
        return f"{p}: {exc.strerror}"
    if not stat.S_ISREG(st.st_mode):
        return f"{p} is not a regular file"
    if st.st_mode & 0o077:
        return f"{p} has mode {st.st_mode & 0o777:o}; it must be 0600 (chmod 600 {p})"
    return None


def load_keyring(path: str | os.PathLike) -> dict[str, bytes]:
    """key id -> key; :class:`KeyFileError` with a one-line reason otherwise (never a traceback)."""
    why = key_file_problem(path)
    if why:
        raise KeyFileError(why)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"{path}: cannot read: {exc}") from None
    return parse_keyring(text, str(path))


def load_operator_key(path: str | os.PathLike, key_id: str | None = None) -> tuple[str, bytes]:
    """(key id, key) of an operator station's key file: ``key_id``, or the file's first key."""
    ring = load_keyring(path)
    key_id = key_id or next(iter(ring))
    if key_id not in ring:
        raise KeyFileError(f"{path}: no key {key_id!r}")
    return key_id, ring[key_id]


def new_key_line(key_id: str) -> str:
    check_id(key_id, "key id")
    return f"{key_id} {secrets.token_hex(32)}\n"


def write_new_keyring(path: str | os.PathLike, key_id: str) -> dict[str, bytes]:
    """Create a keyring with one fresh key, 0600; refuses an existing path or a symlink."""
    line = new_key_line(key_id)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(path, flags, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(line)
    return parse_keyring(line, str(path))


# --------------------------------------------------------------------------- signing (operator side)
def canonical_bytes(vessel_id: str, key_id: str, nonce: str, issued_ms: int, expires_ms: int,
                    body_schema: str, body_b64: str) -> bytes:
    return "\n".join([DOMAIN, vessel_id, key_id, nonce, str(int(issued_ms)), str(int(expires_ms)),
                      body_schema, body_b64]).encode("utf-8")


def mac_hex(key: bytes, canonical: bytes) -> str:
    return hmac.new(key, canonical, sha256).hexdigest()


def sign(body: bytes, body_schema: str, vessel_id: str, key_id: str, key: bytes, *, validity_s: float = 10.0,
         now_utc_s: float | None = None, nonce: str | None = None) -> bytes:
    """An inner request's JSON bytes -> the ``asv.signed_request/v1`` bytes to send."""
    issued_ms = int((time.time() if now_utc_s is None else now_utc_s) * 1000)
    expires_ms = issued_ms + int(validity_s * 1000)
    nonce = nonce or secrets.token_hex(16)
    b64 = base64.b64encode(body).decode("ascii")
    mac = mac_hex(key, canonical_bytes(vessel_id, key_id, nonce, issued_ms, expires_ms, body_schema, b64))
    return wire.encode_signed_request(wire.SignedRequestMsg(vessel_id, key_id, nonce, issued_ms, expires_ms,
                                                            body_schema, b64, mac))


def sign_message(msg, key_id: str, key: bytes, **kw) -> bytes:
    """A typed goal/hold request -> signed bytes."""
    return sign(wire.encode(msg), msg.schema, msg.vessel_id, key_id, key, **kw)


# --------------------------------------------------------------------------- verifying (node side)
@dataclass(frozen=True)
class Verified:
    key_id: str
    body_schema: str
    body: bytes
    nonce: str


class Verifier:
    """Checks envelopes for one vessel.  Thread-safe.  ``now_utc_s`` is the wall clock: validity is
    about the operator's and the node's clocks, not about a simulated vessel time."""

    def __init__(self, keyring: dict[str, bytes], vessel_id: str, *, max_validity_s: float = 30.0,
                 max_skew_s: float = 5.0, max_nonces: int = 4096,
                 now_utc_s: Callable[[], float] = time.time, started_utc_s: float | None = None):
        self.keyring = dict(keyring)
        self.vessel_id = vessel_id
        self.max_validity_ms = int(max_validity_s * 1000)
        self.max_skew_ms = int(max_skew_s * 1000)
        self.max_nonces = int(max_nonces)
        self.now_utc_s = now_utc_s
        self.started_ms = int((now_utc_s() if started_utc_s is None else started_utc_s) * 1000)
        self._seen: OrderedDict[tuple[str, str], int] = OrderedDict()    # (key id, nonce) -> forget after (ms)
        self._lock = threading.Lock()

    def verify(self, payload: bytes, expect_schema: str, limits: wire.DecodeLimits = wire.DEFAULT_LIMITS) -> Verified:
        try:
            env = wire.decode_signed_request(payload, vessel_id=self.vessel_id, limits=limits)
        except wire.WireError as exc:
            if exc.reason == "wrong_schema":      # a bare goal request, say: no authority at all
                raise wire.WireError("unsigned", "operator requests must come as asv.signed_request/v1 "
                                     "(interfaces/commands.md)") from None
            raise
        key = self.keyring.get(env.key_id)
        if key is None:
            raise wire.WireError("unknown_key", f"key id {env.key_id!r} is not in the node's operator keyring")
        want = mac_hex(key, canonical_bytes(env.vessel_id, env.key_id, env.nonce, env.issued_ms, env.expires_ms,
                                            env.body_schema, env.body))
        if not hmac.compare_digest(want, env.mac):
            raise wire.WireError("bad_mac", f"MAC does not verify with key {env.key_id!r}")
        if env.body_schema != expect_schema:
            raise wire.WireError("wrong_request", f"{env.body_schema} on the key for {expect_schema}")
        now = int(self.now_utc_s() * 1000)
        if env.expires_ms <= env.issued_ms or env.expires_ms - env.issued_ms > self.max_validity_ms:
            raise wire.WireError("validity_too_long", f"valid {(env.expires_ms - env.issued_ms) / 1000:.1f} s; "
                                 f"the node allows (0, {self.max_validity_ms / 1000:g}] s")
        if now < env.issued_ms - self.max_skew_ms:
            raise wire.WireError("not_yet_valid", f"issued {(env.issued_ms - now) / 1000:.1f} s ahead of the node's clock")
        if now > env.expires_ms + self.max_skew_ms:
            raise wire.WireError("expired", f"expired {(now - env.expires_ms) / 1000:.1f} s ago")
        if env.issued_ms < self.started_ms - self.max_skew_ms:
            raise wire.WireError("issued_before_start", "issued before this node started; sign it again")
        with self._lock:
            self._forget(now)
            ident = (env.key_id, env.nonce)
            if ident in self._seen:
                raise wire.WireError("replayed", f"nonce {env.nonce} of key {env.key_id!r} was used already")
            if len(self._seen) >= self.max_nonces:
                raise wire.WireError("rate_limited", f"more than {self.max_nonces} requests within their validity")
            self._seen[ident] = env.expires_ms + self.max_skew_ms
        try:
            body = base64.b64decode(env.body, validate=True)
        except (binascii.Error, ValueError):
            raise wire.WireError("malformed_json", "body is not base64") from None
        return Verified(env.key_id, env.body_schema, body, env.nonce)

    def _forget(self, now_ms: int) -> None:
        # entries expire in insertion order only roughly (validities differ): scan while expired at the front,
        # and fully when the memory is full
        while self._seen:
            k, until = next(iter(self._seen.items()))
            if until >= now_ms:
                break
            self._seen.popitem(last=False)
        if len(self._seen) >= self.max_nonces:
            for k in [k for k, until in self._seen.items() if until < now_ms]:
                del self._seen[k]

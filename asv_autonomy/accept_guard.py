"""A TCP front for the Zenoh router's TLS listener on an untrusted network (boat Wi-Fi, 4G, shore).

Zenoh's TLS acceptor sleeps 100 ms after *every* failed handshake (eclipse-zenoh/zenoh#2685):
150 raw TCP connections that time out stall it for 15 s, and it admits nobody meanwhile.  The
guard listens on the network address instead and forwards a connection to the router's
loopback TLS listener only when

* its first bytes are a TLS handshake record (0x16 0x03 ...) within ``first_bytes_s`` -- a raw
  or silent connection never reaches Zenoh;
* its source address has fewer than ``max_per_source`` connections through the guard, and at
  most ``max_pending`` connections in all are still waiting for their first bytes;
* its source has a forwarding token: ``rate_per_source`` new connections per second, burst
  ``burst_per_source`` -- a host that churns handshakes is slowed, others are not;
* fewer than ``max_forwarded`` connections are forwarded already: `service router` sets it below
  the router's session limit, so sessions from the network (many sources with one stolen but
  admitted certificate, say) can never take the sessions the boat's own processes need on the
  loopback listener;
* its source is not banned: a source whose forwarded handshakes failed ``max_failures`` times
  within ``failure_window_s`` is refused for ``ban_s``.  Every failed handshake costs the router's
  TLS acceptor its 100 ms sleep, so without this a few addresses sending TLS-looking garbage (or
  clients retrying with a revoked certificate) stall it as surely as silent connections do.

Whether a forwarded handshake succeeded is judged from the router's side of the stream
(:class:`_HandshakeWatch`): after the client's second flight (its certificate and Finished) an
accepting router sends session data (tickets, Zenoh's InitAck), a refusing one a short alert or
nothing.  A client crafted to mimic that traffic pattern can evade the count; the per-source
limits still bound it, and the fix belongs in Zenoh's acceptor (eclipse-zenoh/zenoh#2685).

A forwarded connection is spliced byte for byte (mutual TLS stays end to end, so the router
still sees the client certificate); the guard never reads past the first record header.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections import defaultdict
from dataclasses import dataclass

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GuardLimits:
    first_bytes_s: float = 1.0
    max_per_source: int = 8
    max_pending: int = 512
    rate_per_source: float = 4.0
    burst_per_source: float = 8.0
    max_total: int = 256
    max_forwarded: int = 48
    max_failures: int = 3
    failure_window_s: float = 60.0
    ban_s: float = 60.0


def _looks_like_tls(head: bytes) -> bool:
    # TLS record: content type 22 (handshake), version 3.x, then a length
    return len(head) >= 3 and head[0] == 0x16 and head[1] == 0x03 and head[2] <= 0x04


class _HandshakeWatch:
    """Bytes each way through one forwarded connection, in order: did the router accept the
    client's second flight, and if not, was it the client's fault?"""

    SUCCESS_BYTES = 64      # more than a TLS alert record (~24 bytes) after the client's second flight

    def __init__(self, head: bytes):
        self.client_head = bytearray(head)     # the client's first bytes, up to its first record
        self.server_spoke = False
        self.client_answered = False
        self.server_after = 0

    def from_client(self, data: bytes) -> None:
        if len(self.client_head) < 5 + 16384:
            self.client_head += data[: 5 + 16384 - len(self.client_head)]
        if self.server_spoke and data:
            self.client_answered = True

    def from_server(self, data: bytes) -> None:
        if self.client_answered:
            self.server_after += len(data)
        elif data:
            self.server_spoke = True

    def _whole_client_hello(self) -> bool:
        h = self.client_head
        if len(h) < 6 or not _looks_like_tls(h):
            return False
        length = int.from_bytes(h[3:5], "big")
        return 0 < length <= 16384 and len(h) >= 5 + length and h[5] == 0x01

    @property
    def succeeded(self) -> bool:
        return self.server_after > self.SUCCESS_BYTES

    @property
    def client_failed(self) -> bool:
        """The handshake failed and the client is to blame: the router refused it, or it never sent a
        whole ClientHello.  A real client whose handshake the router never answered (a stalled
        acceptor: the client timed out) is not counted."""
        return not self.succeeded and (self.server_spoke or not self._whole_client_hello())


class AcceptGuard:
    def __init__(self, listen: tuple[str, int], target: tuple[str, int], limits: GuardLimits = GuardLimits()):
        self.listen, self.target, self.limits = listen, target, limits
        self.counts = defaultdict(int)          # refused/forwarded counters (status, tests)
        self._per_source: dict[str, int] = defaultdict(int)
        self._tokens: dict[str, tuple[float, float]] = {}
        self._pending = 0
        self._total = 0
        self._forwarded = 0
        self._failures: dict[str, list[float]] = {}      # source -> monotonic times of failed handshakes
        self._banned: dict[str, float] = {}              # source -> banned until (monotonic)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "AcceptGuard":
        self._thread = threading.Thread(target=self._run, name="accept-guard", daemon=True)
        self._thread.start()
        self._ready.wait(5.0)
        if self._error is not None:
            raise self._error
        return self

    def _run(self) -> None:
        loop = self._loop = asyncio.new_event_loop()
        try:
            self._server = loop.run_until_complete(
                asyncio.start_server(self._handle, self.listen[0], self.listen[1], backlog=1024))
            self.listen = self._server.sockets[0].getsockname()[:2]
        except OSError as exc:
            self._error = exc
            self._ready.set()
            loop.close()
            return
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    def close(self) -> None:
        loop = self._loop
        if loop is None or self._thread is None:
            return

        async def _stop():
            self._server.close()
            for t in [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]:
                t.cancel()
        try:
            asyncio.run_coroutine_threadsafe(_stop(), loop).result(5.0)
        except Exception:      # already stopped
            pass
        loop.call_soon_threadsafe(loop.stop)
        self._thread.join(5.0)

    # ------------------------------------------------------------------ admission
    def _take_token(self, src: str) -> bool:
        now = time.monotonic()
        lim = self.limits
        tokens, last = self._tokens.get(src, (lim.burst_per_source, now))
        tokens = min(lim.burst_per_source, tokens + (now - last) * lim.rate_per_source)
        if tokens < 1.0:
            self._tokens[src] = (tokens, now)
            return False
        self._tokens[src] = (tokens - 1.0, now)
        if len(self._tokens) > 4096:       # forget full buckets: a scan of many sources cannot grow this
            self._tokens = {k: v for k, v in self._tokens.items() if v[0] < lim.burst_per_source}
        return True

    def _is_banned(self, src: str) -> bool:
        until = self._banned.get(src)
        if until is None:
            return False
        if time.monotonic() < until:
            return True
        del self._banned[src]
        return False

    def _handshake_failed(self, src: str) -> None:
        now = time.monotonic()
        lim = self.limits
        self.counts["failed_handshakes"] += 1
        times = [t for t in self._failures.get(src, []) if now - t < lim.failure_window_s] + [now]
        if len(times) >= lim.max_failures:
            self._failures.pop(src, None)
            self._banned[src] = now + lim.ban_s
            self.counts["banned_sources"] += 1
            log.warning("accept guard: %s refused for %.0f s after %d failed TLS handshakes in %.0f s", src,
                        lim.ban_s, len(times), lim.failure_window_s)
        else:
            self._failures[src] = times
        if len(self._failures) > 4096:     # many sources failing once each: keep the newest
            for k in sorted(self._failures, key=lambda k: self._failures[k][-1])[:2048]:
                del self._failures[k]
        if len(self._banned) > 4096:
            self._banned = {k: v for k, v in self._banned.items() if v > now}

    def _refuse(self, why: str, writer) -> None:
        self.counts[why] += 1
        writer.transport.abort()

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        src = (writer.get_extra_info("peername") or ("?",))[0]
        lim = self.limits
        if self._total >= lim.max_total or self._per_source[src] >= lim.max_per_source:
            self._refuse("over_connection_limit", writer)
            return
        if self._pending >= lim.max_pending:
            self._refuse("over_pending_limit", writer)
            return
        if self._is_banned(src):
            self._refuse("banned", writer)
            return
        self._per_source[src] += 1
        self._total += 1
        self._pending += 1
        pending = True
        forwarded = False
        try:
            try:
                head = await asyncio.wait_for(reader.readexactly(3), lim.first_bytes_s)
            except (asyncio.TimeoutError, asyncio.IncompleteReadError, ConnectionError):
                self._refuse("no_tls_handshake", writer)
                return
            self._pending -= 1
            pending = False
            if not _looks_like_tls(head):
                self._refuse("not_tls", writer)
                return
            if not self._take_token(src):
                self._refuse("rate_limited", writer)
                return
            if self._forwarded >= lim.max_forwarded:
                self._refuse("over_forward_limit", writer)
                return
            self._forwarded += 1
            forwarded = True
            try:
                up_r, up_w = await asyncio.open_connection(*self.target)
            except OSError:
                self._refuse("router_unreachable", writer)
                return
            self.counts["forwarded"] += 1
            up_w.write(head)
            watch = _HandshakeWatch(head)
            await asyncio.gather(self._pipe(reader, up_w, watch.from_client), self._pipe(up_r, writer, watch.from_server),
                                 return_exceptions=True)
            if watch.client_failed:
                self._handshake_failed(src)
        finally:
            if pending:
                self._pending -= 1
            if forwarded:
                self._forwarded -= 1
            self._total -= 1
            self._per_source[src] -= 1
            if self._per_source[src] <= 0:
                del self._per_source[src]
            if not writer.is_closing():
                writer.close()

    @staticmethod
    async def _pipe(src: asyncio.StreamReader, dst: asyncio.StreamWriter, seen) -> None:
        try:
            while True:
                data = await src.read(65536)
                if not data:
                    break
                seen(data)
                dst.write(data)
                await dst.drain()
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            try:
                dst.close()
            except Exception:      # already gone
                pass

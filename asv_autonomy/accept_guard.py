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
  ``burst_per_source`` -- a host that churns handshakes is slowed, others are not.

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


def _looks_like_tls(head: bytes) -> bool:
    # TLS record: content type 22 (handshake), version 3.x, then a length
    return len(head) >= 3 and head[0] == 0x16 and head[1] == 0x03 and head[2] <= 0x04


class AcceptGuard:
    def __init__(self, listen: tuple[str, int], target: tuple[str, int], limits: GuardLimits = GuardLimits()):
        self.listen, self.target, self.limits = listen, target, limits
        self.counts = defaultdict(int)          # refused/forwarded counters (status, tests)
        self._per_source: dict[str, int] = defaultdict(int)
        self._tokens: dict[str, tuple[float, float]] = {}
        self._pending = 0
        self._total = 0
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
        self._per_source[src] += 1
        self._total += 1
        self._pending += 1
        pending = True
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
            try:
                up_r, up_w = await asyncio.open_connection(*self.target)
            except OSError:
                self._refuse("router_unreachable", writer)
                return
            self.counts["forwarded"] += 1
            up_w.write(head)
            await asyncio.gather(self._pipe(reader, up_w), self._pipe(up_r, writer), return_exceptions=True)
        finally:
            if pending:
                self._pending -= 1
            self._total -= 1
            self._per_source[src] -= 1
            if self._per_source[src] <= 0:
                del self._per_source[src]
            if not writer.is_closing():
                writer.close()

    @staticmethod
    async def _pipe(src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
        try:
            while True:
                data = await src.read(65536)
                if not data:
                    break
                dst.write(data)
                await dst.drain()
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            try:
                dst.close()
            except Exception:      # already gone
                pass

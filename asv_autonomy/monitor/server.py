"""HTTP server of the monitor: static page + JSON + server-sent events, loopback only.

Routes:
  ``/``                 the page (static/index.html)
  ``/static/<file>``    app.js, style.css
  ``/api/state``        everything in full as one JSON object (state.snapshot(): debugging, tests)
  ``/api/part/<name>``  one part (``chart``, ``live``, ``status/<vessel>``, ``trail/<vessel>``,
                        ``plan/<vessel>``, ``risk/<vessel>``)
  ``/events``           SSE stream: event name = part kind, data = the part's JSON; ``?link=NAME``
                        picks a link profile (link.py)
  ``/api/session``      whether this monitor may send commands, and the session's CSRF token
  ``POST /api/command`` a signed goal / hold / resume (only with an operator key, commands.py)

Each SSE client gets the parts whose revision changed since it was last sent them, as often as
its link profile lets each kind go (link.py: periods, a byte budget, slowing down when writes
block); the trail as the points it lacks, a plan without the previous one when the client holds
that as its current plan, the risk map coarsened for a slow link; gzip-compressed (one stream,
flushed per write) when the browser accepts it, and an event at least every second, so a page
can tell a live link from a dead one.  Parts are prebuilt strings shared by all clients; a slow
browser simply skips the revisions it was too slow for (keep-latest, nothing queues).

Commands move the boat, so ``/api/command`` answers only a request that (1) names a loopback
Host (``127.0.0.1``, ``localhost``, ``::1``: a DNS-rebinding page names its own), (2) comes with
an Origin equal to that host (another site's page sends its own, and browsers always send Origin
on a POST), (3) is ``application/json`` and (4) carries this server's random CSRF token in
``X-CSRF-Token``, which only a page of this origin can read from ``/api/session`` (the same
Host check; no CORS headers, so a cross-site page cannot read it).  The page may not be framed.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging
import secrets
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from asv_autonomy.monitor.link import HEARTBEAT_S, GzipStream, LinkProfile, LinkShaper
from asv_autonomy.monitor.link import profile as link_profile

log = logging.getLogger(__name__)

_STATIC_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml", ".png": "image/png"}
_STATIC_FILES = ("index.html", "app.js", "style.css")
MAX_COMMAND_BYTES = 4096


def check_loopback(host: str) -> str:
    """The monitor serves loopback only (use an SSH tunnel to look from elsewhere)."""
    if host == "localhost":
        return "127.0.0.1"
    try:
        ok = ipaddress.ip_address(host).is_loopback
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"monitor host {host!r} is not a loopback address; it serves 127.0.0.1 only "
                         "(forward the port with ssh -L to look from another machine)")
    return host


def loopback_host_header(host: str | None) -> bool:
    """A Host header naming this machine's loopback (any port): not a DNS name an attacker controls."""
    if not host:
        return False
    name = host.strip()
    if name.startswith("["):
        name = name[1:name.find("]")] if "]" in name else ""
    else:
        name = name.rsplit(":", 1)[0] if name.count(":") == 1 else name
    if name.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def _static(name: str) -> bytes:
    return resources.files("asv_autonomy.monitor").joinpath("static", name).read_bytes()


class _Handler(BaseHTTPRequestHandler):
    server_version = "asv-monitor/1"
    protocol_version = "HTTP/1.1"

    def log_message(self, fmt, *args):   # route http.server's stderr chatter into logging
        log.debug("%s " + fmt, self.address_string(), *args)

    def _send(self, code: int, body: bytes, ctype: str, cache: bool = False) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "max-age=60" if cache else "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        if ctype.startswith("text/html"):      # no other site may frame the page (and its buttons)
            self.send_header("X-Frame-Options", "DENY")
            self.send_header("Content-Security-Policy", "frame-ancestors 'none'")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def do_HEAD(self):
        self.do_GET()

    def do_GET(self):
        path = self.path.split("?", 1)[0]
        state = self.server.state
        try:
            if path in ("/", "/index.html"):
                self._send(200, _static("index.html"), _STATIC_TYPES[".html"])
            elif path.startswith("/static/"):
                name = path[len("/static/"):]
                if name not in _STATIC_FILES:
                    self._send(404, b"not found\n", "text/plain")
                    return
                self._send(200, _static(name), _STATIC_TYPES["." + name.rsplit(".", 1)[-1]])
            elif path == "/api/state":
                self._send(200, json.dumps(state.snapshot(), separators=(",", ":")).encode(), "application/json")
            elif path.startswith("/api/part/"):
                name = path[len("/api/part/"):]
                if name.startswith("trail/"):
                    got = state.trail_delta(name[len("trail/"):], None)
                    hit = None if got is None else (0, got[1])
                else:
                    hit = state.part(name)
                if hit is None:
                    self._send(404, b"no such part\n", "text/plain")
                else:
                    self._send(200, hit[1].encode(), "application/json")
            elif path == "/api/session":
                self._session_info()
            elif path == "/events":
                self._events()
            elif path == "/favicon.ico":
                self._send(204, b"", "image/x-icon", cache=True)
            else:
                self._send(404, b"not found\n", "text/plain")
        except (BrokenPipeError, ConnectionResetError, socket.timeout):
            pass

    def _json(self, code: int, obj: dict) -> None:
        self._send(code, json.dumps(obj).encode(), "application/json")

    def _session_info(self) -> None:
        srv = self.server
        if not loopback_host_header(self.headers.get("Host")):
            self._json(403, {"error": "Host must be a loopback address"})
        elif srv.commander is None:
            self._json(200, {"commands": False})
        else:
            self._json(200, {"commands": True, "csrf_token": srv.csrf_token, "key_id": srv.commander.key_id})

    def _command_refusal(self) -> tuple[int, str] | None:
        """Why this POST may not command the boat (HTTP status, reason), or None."""
        srv, h = self.server, self.headers
        if srv.commander is None:
            return 403, "this monitor is read-only (start it with --operator-key FILE to send commands)"
        host = h.get("Host")
        if not loopback_host_header(host):
            return 403, "Host must be a loopback address"
        if h.get("Origin") != f"http://{host}":
            return 403, "Origin missing or not this monitor's"
        if h.get("Sec-Fetch-Site") not in (None, "same-origin"):
            return 403, "cross-site request"
        if (h.get("Content-Type") or "").split(";")[0].strip().lower() != "application/json":
            return 415, "expected Content-Type: application/json"
        if not hmac.compare_digest((h.get("X-CSRF-Token") or "").encode(), srv.csrf_token.encode()):
            return 403, "missing or wrong X-CSRF-Token (reload the page)"
        return None

    def do_POST(self):
        try:
            if self.path.split("?", 1)[0] != "/api/command":
                self.close_connection = True
                self._send(404, b"not found\n", "text/plain")
                return
            refusal = self._command_refusal()
            try:
                length = int(self.headers.get("Content-Length") or -1)
            except ValueError:
                length = -1
            if refusal is None and not 0 <= length <= MAX_COMMAND_BYTES:
                refusal = (413, f"a command is a JSON object of at most {MAX_COMMAND_BYTES} bytes")
            if refusal is not None:
                self.close_connection = True       # the body (if any) stays unread
                log.warning("monitor: command refused (%d %s) from %s", refusal[0], refusal[1], self.address_string())
                self._json(refusal[0], {"error": refusal[1]})
                return
            try:
                body = json.loads(self.rfile.read(length))
            except (UnicodeDecodeError, ValueError):
                self._json(400, {"error": "the body is not JSON"})
                return
            self._json(*self.server.commander.handle(body))
        except (BrokenPipeError, ConnectionResetError, socket.timeout):
            pass

    def _events(self) -> None:
        srv = self.server
        query = parse_qs(urlsplit(self.path).query)
        prof = srv.link_profile
        if query.get("link"):
            try:
                prof = link_profile(query["link"][0])
            except ValueError as exc:
                self._send(400, f"{exc}\n".encode(), "text/plain")
                return
        gz = prof.compress and "gzip" in (self.headers.get("Accept-Encoding") or "").lower()
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "keep-alive")
        self.send_header("X-Accel-Buffering", "no")        # a reverse proxy must not hold events back
        if gz:
            self.send_header("Content-Encoding", "gzip")
        self.end_headers()
        # a browser that stops reading must not hold a thread forever
        self.connection.settimeout(srv.write_timeout_s)
        self.close_connection = True
        stream = GzipStream() if gz else None
        shaper = LinkShaper(prof, time.monotonic())
        with srv.clients_lock:
            srv.clients += 1
            srv.shapers.add(shaper)
        try:
            self._stream(srv, shaper, stream, prof, gz)
        finally:
            with srv.clients_lock:
                srv.clients -= 1
                srv.shapers.discard(shaper)

    def _write(self, shaper: LinkShaper, stream, text: str, kinds, now: float) -> None:
        raw = text.encode()
        data = stream.chunk(raw) if stream is not None else raw
        t0 = time.monotonic()
        self.wfile.write(data)
        self.wfile.flush()
        shaper.sent(kinds, len(data), time.monotonic() - t0, now)
        with self.server.clients_lock:
            self.server.bytes_sent += len(data)
            self.server.bytes_raw += len(raw)

    def _stream(self, srv, shaper: LinkShaper, stream, prof, gz: bool) -> None:
        state = srv.state
        sent: dict[str, int] = {}            # part -> revision this client has
        trails: dict[str, tuple] = {}        # vessel -> (epoch, index) of the trail it has
        plans: dict[str, str | None] = {}    # vessel -> the plan it holds as its current one
        alarms_sent: frozenset = frozenset()  # the alarms and warnings in the last picture it got
        hello = {"profile": prof.view(), "compressed": gz, "server_utc_s": time.time(),
                 "heartbeat_s": HEARTBEAT_S}
        self._write(shaper, stream, "retry: 1000\n\nevent: hello\ndata: " + json.dumps(hello) + "\n\n", (),
                    time.monotonic())
        while not srv.closing.is_set():
            t0 = time.monotonic()
            revs = state.revisions()
            revs_seen = state.revision
            chunks, kinds, pending = [], [], False
            for name in sorted(revs, key=lambda n: _ORDER.get(n.split("/", 1)[0], 9)):
                rev = revs[name]
                kind, _, vid = name.partition("/")
                if sent.get(name) == rev:
                    continue
                if not shaper.due(kind, t0) and not (kind == "live" and state.live_alarms() - alarms_sent):
                    pending = True          # (a new alarm or warning does not wait for the period)
                    continue
                if kind == "trail":
                    got = state.trail_delta(vid, trails.get(vid))
                    if got is None:
                        continue
                    trails[vid], js = got
                elif kind == "plan":
                    cur, prev = state.plan_ids(vid)
                    got = state.part(name, prev is not None and prev != plans.get(vid))
                    if got is None:
                        continue
                    js = got[1]
                    plans[vid] = cur
                elif kind == "risk":
                    shape = state.risk_shape(vid)
                    got = state.part(name, shaper.risk_level(*shape) if shape else 0)
                    if got is None:
                        continue
                    js = got[1]
                else:
                    got = state.part(name)
                    if got is None:
                        continue
                    js = got[1]
                    if kind == "live":
                        alarms_sent = state.live_alarms()
                    if kind == "chart":          # a new view frame: plans and trails again in it
                        plans.clear()
                        trails.clear()
                sent[name] = rev
                kinds.append(kind)
                chunks.append(f"event: {kind}\ndata: {js}\n\n")
            if chunks:
                self._write(shaper, stream, "".join(chunks), kinds, t0)
            elif t0 - shaper.last_write_s >= HEARTBEAT_S:
                tick = {"server_utc_s": time.time(), "link": shaper.view(t0)}
                self._write(shaper, stream, f"event: tick\ndata: {json.dumps(tick)}\n\n", (), t0)
            # wait for the next change, or until a period that holds one back ends: a change may be
            # a new alarm, which goes at once
            timeout = (min(shaper.wait_s(time.monotonic()), state.alarm_recheck_s(), HEARTBEAT_S) if pending
                       else HEARTBEAT_S)
            state.wait(revs_seen, timeout)
            # coalesce bursts: at most one send per min_interval_s
            dt = srv.min_interval_s - (time.monotonic() - t0)
            if dt > 0:
                srv.closing.wait(dt)


_ORDER = {"chart": 0, "live": 1, "status": 2, "trail": 3, "plan": 4, "risk": 5}


class MonitorServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, state, host: str = "127.0.0.1", port: int = 0, *, min_interval_s: float = 0.1,
                 write_timeout_s: float = 10.0, commander=None, link: LinkProfile | str | None = None):
        self.state = state
        self.link_profile = link if isinstance(link, LinkProfile) else link_profile(link)
        self.shapers: set = set()
        self.bytes_sent = 0             # on the wire, to every client (after compression)
        self.bytes_raw = 0
        self.commander = commander                      # None: read-only
        self.csrf_token = secrets.token_urlsafe(32)     # one per server (monitor session)
        self.min_interval_s = float(min_interval_s)
        self.write_timeout_s = float(write_timeout_s)
        self.closing = threading.Event()
        self.clients = 0
        self.clients_lock = threading.Lock()
        super().__init__((check_loopback(host), int(port)), _Handler)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def start(self) -> "MonitorServer":
        self._thread = threading.Thread(target=self.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="monitor-http", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self.closing.set()
        self.state.notify()
        if self._thread is not None:
            self.shutdown()
            self._thread.join(timeout=2.0)
        self.server_close()

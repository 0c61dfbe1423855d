"""`asv-autonomy bridge nmea`: NMEA 0183 from AIS receivers and ARPA radars onto the node's keys.

Sources (any number, each on its own thread, reopened after it fails or ends)::

    udp://0.0.0.0:10110               a receiver's UDP broadcast (bind address and port)
    tcp://192.168.1.20:10110          a TCP server: AIS-catcher, gpsd (raw), OpenCPN, a transponder
    serial:///dev/ttyUSB0?baud=38400  a serial line (AIS: 38400 baud; GPS/radar: 4800)
    file://capture.nmea?timing=tag    a capture: at its tag-block c: times (speed=2: twice as fast),
    file://capture.nmea?rate=500      ... or at 500 lines/s, or ?timing=asap; &loop=1 plays it forever

What goes where: ``!AIVDM``/``!AIVDO`` lines are forwarded as they came (tag blocks and all) to
``asv/@v1/{vessel}/ais/nmea`` in batches (the node decodes and accounts for them, status
``nmea``); ``$--TTM``/``$--TLL`` with the stream's own-ship sentences (``OSD``, ``RMC``, ``GGA``,
``GNS``, ``HDT``, ``VTG``) become ``asv.radar_track/v1`` messages (:mod:`.arpa`); anything else
is counted as ignored.  The bridge's own status (``asv.feed_status/v1`` on
``asv/@v1/{vessel}/feeds/{name}/status``, every second) says lines, bytes, rejects and ignores
by reason, and each source's link and last error.

The core (:class:`NmeaBridge`) is synchronous and clock-injected; the sources and Zenoh are the
adapters around it.
"""

from __future__ import annotations

import argparse
import json
import logging
import socket
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable
from urllib.parse import parse_qs, urlsplit

from asv_autonomy.feeds.arpa import RADAR_SENTENCES, REFERENCE_SENTENCES, ArpaTracker, RadarReport
from asv_autonomy.feeds.nmea import MAX_LINE_CHARS, NmeaError, frame

log = logging.getLogger(__name__)

READ_CHUNK = 65536
RECONNECT_MIN_S = 0.5
RECONNECT_MAX_S = 10.0


# --------------------------------------------------------------------------- sources
@dataclass(frozen=True)
class SourceSpec:
    url: str
    kind: str                    # udp, tcp, serial, file
    host: str = ""
    port: int = 0
    path: str = ""               # serial device or file
    baud: int = 38400
    timing: str = "tag"          # file: tag | rate | asap
    rate: float = 0.0            # file: lines/s with timing = rate
    speed: float = 1.0           # file: tag timing speed-up
    loop: bool = False           # file: start again at the end


class SourceError(ValueError):
    """A source URL that cannot be used; the message says why."""


def parse_source(url: str) -> SourceSpec:
    u = urlsplit(url)
    q = {k: v[-1] for k, v in parse_qs(u.query).items()}
    kind = u.scheme
    try:
        if kind in ("udp", "tcp"):
            if not u.hostname or not u.port:
                raise SourceError(f"{url}: expected {kind}://HOST:PORT")
            return SourceSpec(url, kind, u.hostname, int(u.port))
        if kind == "serial":
            path = u.path or u.netloc
            if not path:
                raise SourceError(f"{url}: expected serial:///dev/ttyUSB0?baud=38400")
            baud = int(q.get("baud", 38400))
            if baud <= 0:
                raise SourceError(f"{url}: baud must be > 0")
            return SourceSpec(url, kind, path=path, baud=baud)
        if kind == "file":
            path = (u.netloc + u.path) if u.netloc else u.path
            if not path:
                raise SourceError(f"{url}: expected file://PATH")
            rate = float(q.get("rate", 0.0))
            timing = q.get("timing", "rate" if rate > 0 else "tag")
            if timing not in ("tag", "rate", "asap"):
                raise SourceError(f"{url}: timing must be tag, rate or asap")
            if timing == "rate" and not rate > 0:
                raise SourceError(f"{url}: timing=rate needs rate=LINES_PER_S > 0")
            speed = float(q.get("speed", 1.0))
            if not speed > 0:
                raise SourceError(f"{url}: speed must be > 0")
            return SourceSpec(url, kind, path=path, timing=timing, rate=rate, speed=speed,
                              loop=q.get("loop", "0") in ("1", "true", "yes"))
    except ValueError as exc:
        if isinstance(exc, SourceError):
            raise
        raise SourceError(f"{url}: {exc}") from None
    raise SourceError(f"{url}: unknown source; use udp://, tcp://, serial:// or file://")


@dataclass
class SourceState:
    spec: SourceSpec
    connected: bool = False
    lines: int = 0
    bytes: int = 0
    reconnects: int = 0
    opened: int = 0
    finished: bool = False       # a file source at its end (without loop)
    last_error: str | None = None
    last_error_mono: float | None = None

    def error(self, text: str) -> None:
        self.last_error = text[:500]
        self.last_error_mono = time.monotonic()

    def as_dict(self) -> dict:
        return {"url": self.spec.url[:256], "connected": self.connected, "lines": self.lines, "bytes": self.bytes,
                "reconnects": self.reconnects, "last_error": self.last_error,
                "last_error_age_s": None if self.last_error_mono is None
                else round(max(0.0, time.monotonic() - self.last_error_mono), 3)}


class LineSplitter:
    """Bytes in arbitrary chunks -> complete lines; an over-long line is cut (and then fails
    framing as too long) so a stream without newlines cannot grow memory."""

    def __init__(self, max_line: int = MAX_LINE_CHARS + 2):
        self.max_line = max_line
        self._buf = b""

    def feed(self, chunk: bytes) -> list[bytes]:
        data = self._buf + chunk
        parts = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n").split(b"\n")
        self._buf = parts.pop()
        if len(self._buf) > self.max_line:
            parts.append(self._buf[: self.max_line + 1])
            self._buf = b""
        return parts

    def flush(self) -> list[bytes]:
        rest, self._buf = self._buf, b""
        return [rest] if rest else []


class SourceRunner:
    """Reads one source on a thread and hands every line to ``on_line(raw_bytes)``; reopens it
    after an error or its end, with a back-off from 0.5 s to 10 s."""

    def __init__(self, spec: SourceSpec, on_line: Callable[[bytes], None], stop: threading.Event):
        self.spec = spec
        self.state = SourceState(spec)
        self.on_line = on_line
        self.stop = stop
        self.thread = threading.Thread(target=self._run, name=f"nmea-{spec.kind}", daemon=True)

    def start(self) -> "SourceRunner":
        self.thread.start()
        return self

    def _lines(self, chunk: bytes, splitter: LineSplitter | None) -> None:
        st = self.state
        st.bytes += len(chunk)
        parts = splitter.feed(chunk) if splitter is not None else chunk.splitlines()
        for ln in parts:
            st.lines += 1
            self.on_line(ln)

    def _run(self) -> None:
        backoff = RECONNECT_MIN_S
        while not self.stop.is_set():
            st = self.state
            try:
                if st.opened:
                    st.reconnects += 1
                st.opened += 1
                read = {"udp": self._udp, "tcp": self._tcp, "serial": self._serial, "file": self._file}[self.spec.kind]
                if read():
                    backoff = RECONNECT_MIN_S       # it ran a while: the next failure starts the back-off anew
            except Exception as exc:                # any source failure: counted, shown, and retried
                st.error(f"{type(exc).__name__}: {exc}")
                log.warning("source %s: %s; reopening in %.1f s", self.spec.url, st.last_error, backoff)
            finally:
                st.connected = False
            if st.finished:
                return
            self.stop.wait(backoff)
            backoff = min(RECONNECT_MAX_S, backoff * 2)

    # each reader returns True when it read something before it ended
    def _udp(self) -> bool:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((self.spec.host, self.spec.port))
            s.settimeout(0.5)
            self.state.connected = True
            got = False
            while not self.stop.is_set():
                try:
                    data = s.recv(READ_CHUNK)
                except socket.timeout:
                    continue
                got = True
                self._lines(data, None)          # a datagram ends its last line
            return got
        finally:
            s.close()

    def _tcp(self) -> bool:
        s = socket.create_connection((self.spec.host, self.spec.port), timeout=5.0)
        try:
            s.settimeout(0.5)
            self.state.connected = True
            splitter, got = LineSplitter(), False
            while not self.stop.is_set():
                try:
                    data = s.recv(READ_CHUNK)
                except socket.timeout:
                    continue
                if not data:
                    raise ConnectionError("closed by the server")
                got = True
                self._lines(data, splitter)
            return got
        finally:
            s.close()

    def _serial(self) -> bool:
        try:
            import serial          # pyserial
        except ImportError:
            raise RuntimeError("serial sources need pyserial (pip install pyserial)") from None
        port = serial.Serial(self.spec.path, self.spec.baud, timeout=0.5)
        try:
            self.state.connected = True
            splitter, got = LineSplitter(), False
            while not self.stop.is_set():
                data = port.read(port.in_waiting or 1)
                if data:
                    got = True
                    self._lines(data, splitter)
            return got
        finally:
            port.close()

    def _file(self) -> bool:
        sp = self.spec
        data = Path(sp.path).read_bytes()
        self.state.connected = True
        lines = data.splitlines()
        t0 = time.monotonic()
        c0 = None
        for i, ln in enumerate(lines):
            if self.stop.is_set():
                return True
            if sp.timing == "rate":
                due = t0 + i / sp.rate
                if due > time.monotonic():
                    self.stop.wait(due - time.monotonic())
            elif sp.timing == "tag":
                c = tag_time(ln)
                if c is not None:
                    if c0 is None:
                        c0 = c
                    due = t0 + (c - c0) / sp.speed
                    if due > time.monotonic():
                        self.stop.wait(min(due - time.monotonic(), 60.0))
            self.state.bytes += len(ln) + 1
            self.state.lines += 1
            self.on_line(ln)
        if not sp.loop:
            self.state.finished = True
        return True


def tag_time(raw: bytes) -> float | None:
    """The c: time of a line's tag block, if it has one (cheap: no checksum check)."""
    if not raw.startswith(b"\\"):
        return None
    end = raw.find(b"\\", 1)
    if end < 0:
        return None
    for part in raw[1:end].split(b"*")[0].split(b","):
        if part.startswith(b"c:"):
            try:
                v = float(part[2:])
            except ValueError:
                return None
            return v / 1000.0 if v > 1e11 else v
    return None


# --------------------------------------------------------------------------- the bridge core
@dataclass
class BridgeCounts:
    lines: int = 0
    ais_forwarded: int = 0
    radar_lines: int = 0
    radar_reports: int = 0
    rejected: Counter = field(default_factory=Counter)
    ignored: Counter = field(default_factory=Counter)


class NmeaBridge:
    """Judges each line: AIS lines are batched for the raw key, radar lines become reports,
    the rest is counted.  ``publish_ais(bytes)`` gets a batch (lines joined by ``\\n``),
    ``publish_radar(RadarReport)`` each report.  Thread-safe (one lock)."""

    def __init__(self, publish_ais: Callable[[bytes], None], publish_radar: Callable[[RadarReport], None],
                 clock: Callable[[], float] = time.time, radar_prefix: str = "arpa", batch_lines: int = 200):
        self.publish_ais = publish_ais
        self.publish_radar = publish_radar
        self.clock = clock
        self.batch_lines = batch_lines
        self.counts = BridgeCounts()
        self.arpa = ArpaTracker(radar_prefix)
        self._batch: list[bytes] = []
        self._lock = threading.Lock()

    def handle_line(self, raw: bytes) -> None:
        c = self.counts
        report = None
        out = None
        with self._lock:
            c.lines += 1
            try:
                text = raw.decode("ascii").strip()
            except UnicodeDecodeError:
                c.rejected["not_ascii"] += 1
                return
            if not text:
                c.ignored["blank"] += 1
                return
            if text[0] == "#":
                c.ignored["comment"] += 1
                return
            try:
                f = frame(text)
            except NmeaError as exc:
                c.rejected[exc.reason] += 1
                return
            if f.kind in ("VDM", "VDO"):
                c.ais_forwarded += 1
                self._batch.append(text.encode("ascii"))
                if len(self._batch) >= self.batch_lines:
                    out, self._batch = b"\n".join(self._batch), []
            elif f.kind in RADAR_SENTENCES or f.kind in REFERENCE_SENTENCES:
                try:
                    report = self.arpa.feed(f, self.clock())
                    c.radar_lines += 1
                except NmeaError as exc:
                    (c.ignored if exc.reason in ArpaTracker.IGNORED else c.rejected)[exc.reason] += 1
            else:
                c.ignored["unused_sentence"] += 1
        if out is not None:
            self.publish_ais(out)
        if report is not None:
            self.publish_radar(report)
            with self._lock:
                c.radar_reports += 1

    def flush(self) -> None:
        with self._lock:
            out, self._batch = (b"\n".join(self._batch), []) if self._batch else (None, self._batch)
        if out is not None:
            self.publish_ais(out)

    def snapshot(self) -> dict:
        c = self.counts
        with self._lock:
            return {"lines": c.lines, "ais_forwarded": c.ais_forwarded, "radar_lines": c.radar_lines,
                    "radar_reports": c.radar_reports, "rejected": dict(c.rejected), "ignored": dict(c.ignored)}


# --------------------------------------------------------------------------- Zenoh adapter
class ZenohBridge:
    """Sources -> :class:`NmeaBridge` -> Zenoh.  ``run(stop)`` until the event is set (or every
    file source has ended)."""

    def __init__(self, session, vessel_id: str, name: str, sources: list[SourceSpec], flush_s: float = 0.05,
                 status_s: float = 1.0):
        from asv_autonomy.interfaces import keys, wire
        import zenoh
        self.keys, self.wire = keys, wire
        self.session = session
        self.vid = vessel_id
        self.name = keys.check_id(name, "feed")
        self.flush_s = flush_s
        self.status_s = status_s
        self.started = time.monotonic()
        self._ais_pub = session.declare_publisher(keys.ais_nmea(vessel_id), encoding=zenoh.Encoding("text/plain"),
                                                  congestion_control=zenoh.CongestionControl.BLOCK)
        self._status_pub = session.declare_publisher(
            keys.feed_status(vessel_id, self.name),
            encoding=zenoh.Encoding(wire.zenoh_encoding("asv.feed_status/v1")))
        self._radar_enc = zenoh.Encoding(wire.zenoh_encoding("asv.radar_track/v1"))
        self.core = NmeaBridge(self._put_ais, self._put_radar, radar_prefix=self.name)
        self.stop = threading.Event()
        self.runners = [SourceRunner(s, self.core.handle_line, self.stop) for s in sources]

    def _put_ais(self, batch: bytes) -> None:
        self._ais_pub.put(batch)

    def _put_radar(self, r: RadarReport) -> None:
        w = self.wire
        try:
            b = w.encode_radar_track(w.RadarTrackMsg(self.vid, r.stamp_utc_s, r.track_id, round(r.lat_deg, 8),
                                                     round(r.lon_deg, 8), round(r.course_deg % 360.0, 3),
                                                     round(min(r.speed_mps, 100.0), 3)))
        except ValueError as exc:        # e.g. a track id the key cannot carry
            log.warning("radar report %s not published: %s", r.track_id, exc)
            return
        self.session.put(self.keys.radar_track(self.vid, r.track_id), b, encoding=self._radar_enc)

    def status(self) -> dict:
        snap = self.core.snapshot()
        srcs = [r.state.as_dict() for r in self.runners]
        return {"feed": self.name, "uptime_s": round(time.monotonic() - self.started, 3),
                "bytes": sum(s["bytes"] for s in srcs), "sources": srcs, **snap}

    def publish_status(self) -> dict:
        st = self.status()
        w = self.wire
        self._status_pub.put(w.encode_feed_status(w.FeedStatusMsg(self.vid, time.time(), **st)))
        return st

    def all_finished(self) -> bool:
        return all(r.state.finished for r in self.runners)

    def run(self, stop: threading.Event, on_status: Callable[[dict], None] | None = None,
            exit_at_end: bool = False) -> dict:
        """Until ``stop`` is set, or with ``exit_at_end`` until every (file) source has ended."""
        for r in self.runners:
            r.start()
        next_status = time.monotonic()
        try:
            while not stop.is_set():
                stop.wait(self.flush_s)
                self.core.flush()
                if time.monotonic() >= next_status:
                    st = self.publish_status()
                    if on_status is not None:
                        on_status(st)
                    next_status = time.monotonic() + self.status_s
                if exit_at_end and self.all_finished():
                    break
        finally:
            self.stop.set()
            for r in self.runners:
                r.thread.join(2.0)
            self.core.flush()
        return self.publish_status()


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class BridgeConfig:
    vessel_id: str = "asv1"
    name: str = "nmea"
    sources: tuple[str, ...] = ()
    zenoh_config: str | None = None              # a Zenoh JSON5 file (the boat: mutual TLS client)
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)


def load_bridge_config(path: str) -> BridgeConfig:
    """``[bridge]`` vessel_id, name, zenoh_config or connect, and ``[[source]] url = ...``."""
    import tomllib
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SourceError(f"{path}: {exc}") from None
    unknown = set(data) - {"bridge", "source"}
    if unknown:
        raise SourceError(f"{path}: unknown section {sorted(unknown)[0]!r} (allowed: bridge, source)")
    b = data.get("bridge", {})
    allowed = {"vessel_id", "name", "zenoh_config", "connect"}
    if set(b) - allowed:
        raise SourceError(f"{path}: bridge.{sorted(set(b) - allowed)[0]}: unknown field (allowed: {', '.join(sorted(allowed))})")
    srcs = data.get("source", [])
    if not isinstance(srcs, list) or not all(isinstance(s, dict) and isinstance(s.get("url"), str) for s in srcs):
        raise SourceError(f"{path}: [[source]] tables need url = \"...\"")
    d = BridgeConfig()
    cfg = BridgeConfig(str(b.get("vessel_id", d.vessel_id)), str(b.get("name", d.name)),
                       tuple(s["url"] for s in srcs), b.get("zenoh_config"), tuple(b.get("connect", d.connect)))
    for s in cfg.sources:
        parse_source(s)
    return cfg


def open_bridge_session(cfg: BridgeConfig):
    import zenoh
    from asv_autonomy.interfaces.zenoh_util import loopback_config, make_config
    if cfg.zenoh_config:
        return zenoh.open(zenoh.Config.from_file(cfg.zenoh_config))
    return zenoh.open(make_config(loopback_config("client", connect=list(cfg.connect))))


# --------------------------------------------------------------------------- CLI
EPILOG = """\
examples:
  asv-autonomy bridge nmea udp://0.0.0.0:10110                     # a receiver's UDP broadcast
  asv-autonomy bridge nmea tcp://127.0.0.1:10110                   # AIS-catcher / OpenCPN / gpsd raw port
  asv-autonomy bridge nmea serial:///dev/ttyUSB0?baud=38400 serial:///dev/ttyUSB1?baud=4800
  asv-autonomy bridge nmea 'file://capture.nmea?timing=tag&speed=4' # a capture at 4x its c: times
  asv-autonomy bridge nmea 'file://capture.nmea?rate=500' --exit-at-end
  asv-autonomy bridge nmea --config /etc/asv-autonomy/nmea-bridge.toml
"""


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = __doc__.split("\n\n")[0]
    parser.epilog = EPILOG
    parser.add_argument("what", choices=("nmea",), help="nmea: NMEA 0183 AIS and ARPA radar")
    parser.add_argument("sources", nargs="*", metavar="SOURCE",
                        help="udp://HOST:PORT, tcp://HOST:PORT, serial://DEVICE?baud=N, file://PATH?timing=tag|rate=N")
    parser.add_argument("--config", default=None, help="bridge TOML ([bridge], [[source]] url = ...)")
    parser.add_argument("--vessel-id", default=None, help="vessel id (key chunk; default asv1)")
    parser.add_argument("--name", default=None, help="feed name: the status key's chunk and radar track ids' prefix")
    parser.add_argument("--zenoh-connect", action="append", default=None, help="Zenoh endpoint (default tcp/127.0.0.1:7447)")
    parser.add_argument("--zenoh-config", default=None, help="Zenoh JSON5 client config (overrides --zenoh-connect)")
    parser.add_argument("--exit-at-end", action="store_true", help="stop when every file source has ended")


def config_from_args(args) -> BridgeConfig:
    from dataclasses import replace
    cfg = load_bridge_config(args.config) if args.config else BridgeConfig()
    if args.sources:
        cfg = replace(cfg, sources=tuple(args.sources))
    if args.vessel_id:
        cfg = replace(cfg, vessel_id=args.vessel_id)
    if args.name:
        cfg = replace(cfg, name=args.name)
    if args.zenoh_connect:
        cfg = replace(cfg, connect=tuple(args.zenoh_connect), zenoh_config=None)
    if args.zenoh_config:
        cfg = replace(cfg, zenoh_config=args.zenoh_config)
    if not cfg.sources:
        raise SourceError("no source given (e.g. udp://0.0.0.0:10110; see --help)")
    return cfg


def run(cfg: BridgeConfig, stop: threading.Event, *, exit_at_end: bool = False,
        on_status: Callable[[dict], None] | None = None, ready: Callable[[], None] | None = None) -> dict:
    from asv_autonomy.interfaces import keys
    specs = [parse_source(s) for s in cfg.sources]
    keys.check_id(cfg.vessel_id, "vessel_id")
    session = open_bridge_session(cfg)
    try:
        token = session.liveliness().declare_token(keys.alive(cfg.vessel_id, f"bridge-{cfg.name}"))
        zb = ZenohBridge(session, cfg.vessel_id, cfg.name, specs)
        if ready is not None:
            ready()
        st = zb.run(stop, on_status, exit_at_end=exit_at_end)
        token.undeclare()
        return st
    finally:
        session.close()


def main(args) -> int:
    try:
        cfg = config_from_args(args)
    except SourceError as exc:
        log.error("%s", exc)
        sys.stderr.write(f"error: {exc}\n")
        return 2
    stop = threading.Event()
    import signal
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())

    def show(st):
        log.info("feed %s: %d lines, %d AIS forwarded, %d radar reports, rejected %s, ignored %s", st["feed"],
                 st["lines"], st["ais_forwarded"], st["radar_reports"], st["rejected"], st["ignored"])
    try:
        st = run(cfg, stop, exit_at_end=args.exit_at_end, on_status=show)
    except Exception as exc:        # Zenoh could not open, a key chunk is invalid, ...
        sys.stderr.write(f"error: bridge failed: {exc}\n")
        return 1
    sys.stdout.write(json.dumps(st) + "\n")
    return 0

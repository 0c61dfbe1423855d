"""A supervised MAVLink 2 link to one autopilot over TCP.

* A reader thread parses the stream and hands messages to whoever waits for them
  (:meth:`MavlinkLink.inbox`) and to subscribers; the latest message of each type
  is kept for status.
* A supervisor thread sends our HEARTBEAT (an onboard controller) every second,
  notices when the autopilot's heartbeats stop (``heartbeat_timeout_s``) and
  reconnects a dropped socket.  Each time the autopilot (re)appears the
  ``epoch`` counter grows, so a user can re-send state after a restart.
* The target system/component are taken from the autopilot's HEARTBEAT.
* With a signing key every outgoing message is signed and unsigned or wrongly
  signed input is dropped and counted.  The replay memory (the newest timestamp seen per
  signing stream) outlives a connection: a frame captured earlier and played back on a new
  connection is refused, as ArduPilot does per channel.  Frames that fail the signature
  while no authentic heartbeat has come for ``signing_alarm_s`` raise :attr:`signing_alarm`
  (a key mismatch, or an autopilot that does not sign): in the status and the log, never silent.

Timeouts here are real (wall) time: they are about the network, not the vessel.
"""

from __future__ import annotations

import logging
import queue
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable

from asv_autonomy.mavlink.dialect import OWN_COMPONENT_ID, mavlink2
from asv_autonomy.mavlink.resync import parse_stream
from asv_autonomy.mavlink.signing import keep_timestamp_current, setup_signing, signing_counters

log = logging.getLogger(__name__)


class LinkDown(ConnectionError):
    """The link is not connected (or dropped while we were using it)."""


URL_KINDS = ("tcp", "udpout", "udpin", "udp")


def parse_url(url: str) -> tuple[str, str, int]:
    """``tcp:HOST:PORT`` (client), ``udpout:HOST:PORT`` (we send first, e.g. to
    mavlink-router), ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` (we listen; replies go
    to whoever spoke last) -> (kind, host, port)."""
    parts = str(url).split(":")
    if len(parts) != 3 or parts[0] not in URL_KINDS:
        raise ValueError(f"unsupported MAVLink url {url!r}: expected tcp:HOST:PORT, udpout:HOST:PORT or "
                         f"udpin:HOST:PORT (e.g. tcp:127.0.0.1:5760)")
    try:
        port = int(parts[2])
    except ValueError:
        raise ValueError(f"MAVLink url {url!r}: port {parts[2]!r} is not a number") from None
    if not 0 < port < 65536:
        raise ValueError(f"MAVLink url {url!r}: port out of range")
    return parts[0], parts[1], port


class _SocketFile:
    """The file-like object pymavlink writes to."""

    def __init__(self, sock: socket.socket):
        self.sock = sock

    def write(self, buf: bytes) -> None:
        self.sock.sendall(buf)


class _UdpFile:
    """Datagram sink: one MAVLink frame per datagram, to a fixed or the last-heard peer."""

    def __init__(self, sock: socket.socket, peer: tuple | None):
        self.sock = sock
        self.peer = peer

    def write(self, buf: bytes) -> None:
        if self.peer is None:
            raise OSError("no UDP peer heard yet")
        self.sock.sendto(buf, self.peer)


@dataclass
class _Waiter:
    types: frozenset[str] | None
    q: "queue.Queue"


class Inbox:
    """Messages of some types that arrive while the inbox is open, in order."""

    def __init__(self, link: "MavlinkLink", types: Iterable[str] | None):
        self._link = link
        self._w = _Waiter(frozenset(types) if types is not None else None, queue.Queue())

    def __enter__(self) -> "Inbox":
        self._link._add_waiter(self._w)
        return self

    def __exit__(self, *exc) -> None:
        self._link._remove_waiter(self._w)

    def get(self, timeout_s: float):
        """Next message, or None after ``timeout_s``.  Raises LinkDown if the
        socket dropped while waiting."""
        try:
            item = self._w.q.get(timeout=max(0.0, timeout_s))
        except queue.Empty:
            return None
        if item is _DOWN:
            raise LinkDown("MAVLink link dropped")
        return item


_DOWN = object()


class MavlinkLink:
    def __init__(self, url: str, *, source_system: int = 1, source_component: int = OWN_COMPONENT_ID,
                 signing_key: bytes | None = None, signing_link_id: int = 1,
                 heartbeat_period_s: float = 1.0, heartbeat_timeout_s: float = 3.0,
                 reconnect_period_s: float = 0.5, connect_timeout_s: float = 1.0,
                 send_heartbeat: bool = True, name: str = "mavlink",
                 message_rates_hz: dict[str, float] | None = None, signing_alarm_s: float = 3.0):
        self.url = url
        self.kind, self.host, self.port = parse_url(url)
        if self.kind == "udp":
            self.kind = "udpin"
        self.source_system = int(source_system)
        self.source_component = int(source_component)
        self.signing_key = signing_key
        self.signing_link_id = signing_link_id
        self.heartbeat_period_s = heartbeat_period_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.reconnect_period_s = reconnect_period_s
        self.connect_timeout_s = connect_timeout_s
        self.send_heartbeat = send_heartbeat
        self.name = name
        # Messages to ask the autopilot for, at these rates (its own clock), each time it appears:
        # ArduPilot streams little on a port nobody configured (SRn_* parameters), about 1 Hz.
        self.message_rates_hz = dict(message_rates_hz or {})
        self._rates_due = False

        self._lock = threading.RLock()        # guards socket + mav (send side)
        self._wlock = threading.Lock()        # guards the waiter list
        self._waiters: list[_Waiter] = []
        self._subscribers: list[Callable] = []
        self._sock: socket.socket | None = None
        self._mav = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._sign_ts = 0
        self._dropped_base = {"bad_signature": 0, "unsigned": 0}
        # (link id, system, component) -> newest signed timestamp accepted: shared by every
        # connection's parser, so replay protection does not start afresh on a reconnect
        self._stream_ts: dict = {}
        self.signing_alarm_s = signing_alarm_s
        self.signing_alarm: str | None = None
        self._connected_at = time.monotonic()
        self._dropped_at_connect = 0

        self.target_system: int | None = None
        self.target_component: int | None = None
        self.last: dict[str, object] = {}
        self.last_rx_s: dict[str, float] = {}
        self.epoch = 0                  # grows each time the autopilot (re)appears
        self.autopilot_alive = False
        self.connects = 0
        self.disconnects = 0
        self.heartbeat_losses = 0
        self.rx_count = 0
        self.tx_count = 0
        self.parse_errors = 0           # frames that failed to decode (bad CRC, length, signature ...)
        self.unknown_count = 0          # frames of message ids outside our dialect: counted, not dispatched

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "MavlinkLink":
        for fn, nm in ((self._reader_loop, "rx"), (self._supervisor_loop, "sup")):
            t = threading.Thread(target=fn, name=f"{self.name}-{nm}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def close(self) -> None:
        self._stop.set()
        self._drop_socket("closing")
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()

    def __enter__(self) -> "MavlinkLink":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        if self._sock is None:
            return False
        # A listening UDP link can only send once it has heard someone.
        return self.kind != "udpin" or getattr(self._mav.file, "peer", None) is not None

    def wait_autopilot(self, timeout_s: float) -> bool:
        """Block until the autopilot's heartbeat has been seen on the current connection."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not self._stop.is_set():
            if self.autopilot_alive and self.connected:
                return True
            time.sleep(0.02)
        return self.autopilot_alive and self.connected

    @property
    def dropped(self) -> dict[str, int]:
        with self._lock:
            cur = signing_counters(self._mav) if (self._mav is not None and self.signing_key) else {"bad_signature": 0, "unsigned": 0}
            return {k: self._dropped_base[k] + cur[k] for k in cur}

    # ------------------------------------------------------------------ sending
    @property
    def mav(self):
        """A MAVLink encoder (for *_encode); send with :meth:`send`."""
        with self._lock:
            if self._mav is None:
                raise LinkDown(f"{self.url}: not connected")
            return self._mav

    def send(self, msg) -> None:
        with self._lock:
            if self._mav is None:
                raise LinkDown(f"{self.url}: not connected")
            try:
                self._mav.send(msg)
                self.tx_count += 1
            except OSError as exc:
                if self.kind == "tcp":
                    self._drop_socket(f"send failed: {exc}")
                raise LinkDown(f"{self.url}: send failed: {exc}") from None

    def targets(self) -> tuple[int, int]:
        if self.target_system is None:
            raise LinkDown(f"{self.url}: no autopilot heartbeat yet")
        return self.target_system, self.target_component

    # ------------------------------------------------------------------ receiving
    def inbox(self, types: Iterable[str] | None = None) -> Inbox:
        return Inbox(self, types)

    def subscribe(self, callback: Callable) -> None:
        """``callback(msg)`` for every message, called on the reader thread: keep it short."""
        self._subscribers.append(callback)

    def _add_waiter(self, w: _Waiter) -> None:
        with self._wlock:
            self._waiters.append(w)

    def _remove_waiter(self, w: _Waiter) -> None:
        with self._wlock:
            if w in self._waiters:
                self._waiters.remove(w)

    def _dispatch(self, msg) -> None:
        t = msg.get_type()
        if t == "BAD_DATA":
            self.parse_errors += 1
            return
        if t.startswith("UNKNOWN_"):   # mostly line noise after a stray start marker
            self.unknown_count += 1
            return
        self.rx_count += 1
        now = time.monotonic()
        if t == "HEARTBEAT" and self._is_autopilot(msg):
            sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
            if self.target_system is None or not self.autopilot_alive:
                self.target_system, self.target_component = sysid, compid
            if sysid == self.target_system and compid == self.target_component:
                if not self.autopilot_alive:
                    self.autopilot_alive = True
                    self.epoch += 1
                    self._rates_due = bool(self.message_rates_hz)
                    log.info("%s: autopilot %d/%d is up (epoch %d)", self.name, sysid, compid, self.epoch)
                self.last_rx_s["HEARTBEAT"] = now
                self.last["HEARTBEAT"] = msg
        elif t != "HEARTBEAT":
            self.last[t] = msg
            self.last_rx_s[t] = now
        with self._wlock:
            waiters = list(self._waiters)
        for w in waiters:
            if w.types is None or t in w.types:
                w.q.put(msg)
        for cb in self._subscribers:
            try:
                cb(msg)
            except Exception:   # a subscriber bug must not kill the link
                log.exception("%s: subscriber failed on %s", self.name, t)

    @staticmethod
    def _is_autopilot(msg) -> bool:
        return (msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
                and msg.type not in (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER))

    # ------------------------------------------------------------------ threads
    def _open_socket(self):
        if self.kind == "tcp":
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return sock, _SocketFile(sock)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if self.kind == "udpin":
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.host, self.port))
            return sock, _UdpFile(sock, None)
        sock.bind(("127.0.0.1" if self.host in ("127.0.0.1", "localhost") else "", 0))
        return sock, _UdpFile(sock, (self.host, self.port))

    def _connect(self) -> bool:
        try:
            sock, f = self._open_socket()
        except OSError:
            return False
        sock.settimeout(0.2)
        mav = mavlink2.MAVLink(f, srcSystem=self.source_system, srcComponent=self.source_component)
        mav.robust_parsing = True
        if self.signing_key:
            setup_signing(mav, self.signing_key, link_id=self.signing_link_id, timestamp=self._sign_ts)
            mav.signing.stream_timestamps = self._stream_ts
        with self._lock:
            self._sock, self._mav = sock, mav
            self.connects += 1
            self._connected_at = time.monotonic()
            self._dropped_at_connect = sum(self._dropped_base.values())
        log.info("%s: connected to %s", self.name, self.url)
        if self.send_heartbeat:
            self._send_heartbeat()
        return True

    def _drop_socket(self, why: str) -> None:
        with self._lock:
            sock, mav = self._sock, self._mav
            if sock is None:
                return
            if mav is not None:
                if self.signing_key:
                    for k, v in signing_counters(mav).items():
                        self._dropped_base[k] += v
                    self._sign_ts = max(self._sign_ts, mav.signing.timestamp)
            self._sock, self._mav = None, None
            self.disconnects += 1
            was_alive = self.autopilot_alive
            self.autopilot_alive = False
        try:
            sock.close()
        except OSError:
            pass
        if not self._stop.is_set():
            log.warning("%s: link to %s dropped (%s)", self.name, self.url, why)
        if was_alive:
            self.heartbeat_losses += 1
        with self._wlock:
            for w in self._waiters:
                w.q.put(_DOWN)

    def _reader_loop(self) -> None:
        while not self._stop.is_set():
            sock, mav = self._sock, self._mav
            if sock is None:
                if not self._connect():
                    self._stop.wait(self.reconnect_period_s)
                continue
            try:
                if self.kind == "tcp":
                    data = sock.recv(65536)
                else:
                    data, addr = sock.recvfrom(65536)
                    if self.kind == "udpin":
                        mav.file.peer = addr
            except socket.timeout:
                continue
            except ConnectionRefusedError:
                if self.kind != "tcp":      # ICMP unreachable: nobody listens there yet; keep trying
                    self._stop.wait(0.1)
                    continue
                self._drop_socket("connection refused")
                continue
            except OSError as exc:
                self._drop_socket(f"recv failed: {exc}")
                continue
            if not data:
                if self.kind == "tcp":
                    self._drop_socket("peer closed")
                continue
            try:
                # Under the send lock: parsing a signed message moves the signing
                # timestamp, which the sender increments; unguarded, a send could reuse one.
                with self._lock:
                    msgs = parse_stream(mav, data)
            except Exception as exc:   # pymavlink raises on some malformed frames
                self.parse_errors += 1
                log.debug("%s: parse error %s", self.name, exc)
                continue
            for m in msgs:
                self._dispatch(m)

    def _send_heartbeat(self) -> None:
        try:
            # the link can drop between the caller's "connected" and here: that is not an error
            keep_timestamp_current(self.mav)    # once a second is plenty: a peer allows a minute of skew
            self.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID,
                                                0, 0, mavlink2.MAV_STATE_ACTIVE))
        except LinkDown:
            pass

    def _supervisor_loop(self) -> None:
        next_hb = time.monotonic()
        while not self._stop.wait(0.05):
            try:
                next_hb = self._supervise_once(next_hb)
            except Exception:     # the supervisor must outlive any one bad turn: it is the link's watchdog
                log.exception("%s: supervisor step failed", self.name)

    def _supervise_once(self, next_hb: float) -> float:
        """One turn of the supervisor: own heartbeat when due, autopilot heartbeat-loss check.
        Returns when the next own heartbeat is due."""
        now = time.monotonic()
        if self.send_heartbeat and self.connected and now >= next_hb:
            self._send_heartbeat()
            next_hb = now + self.heartbeat_period_s
        if self._rates_due and self.autopilot_alive and self.connected:
            self._rates_due = False
            self._request_rates()
        if self.autopilot_alive:
            last = self.last_rx_s.get("HEARTBEAT", now)
            if now - last > self.heartbeat_timeout_s:
                self.autopilot_alive = False
                self.heartbeat_losses += 1
                log.warning("%s: autopilot heartbeat lost (%.1f s silent)", self.name, now - last)
        self._check_signing(now)
        return next_hb

    def _request_rates(self) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for each of ``message_rates_hz`` (not waited for: an
        autopilot that refuses keeps its own rates, and the link works with those)."""
        ts, tc = self.targets()
        for name, hz in self.message_rates_hz.items():
            msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}", None)
            if msg_id is None or not hz > 0:
                continue
            try:
                self.send(self.mav.command_long_encode(ts, tc, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(msg_id),
                                                       1e6 / float(hz), 0, 0, 0, 0, 0))
            except LinkDown:
                self._rates_due = True
                return

    def _check_signing(self, now: float) -> None:
        """Frames refused by signing and no authentic heartbeat for signing_alarm_s: an alarm."""
        if not self.signing_key:
            return
        if self.autopilot_alive:
            if self.signing_alarm is not None:
                log.warning("%s: signing alarm cleared: authentic heartbeats from the autopilot again", self.name)
                self.signing_alarm = None
            return
        if not self.connected or now - self._connected_at < self.signing_alarm_s:
            return
        last_hb = self.last_rx_s.get("HEARTBEAT")
        if last_hb is not None and now - last_hb < self.signing_alarm_s:
            return
        d = self.dropped
        if sum(d.values()) - self._dropped_at_connect <= 0 or self.signing_alarm is not None:
            return
        if d["bad_signature"] >= d["unsigned"]:
            why = (f"signing key mismatch: {d['bad_signature']} frames failed the signature check and no authentic "
                   f"heartbeat came for {self.signing_alarm_s:g} s - the autopilot has another key")
        else:
            why = (f"autopilot does not sign: {d['unsigned']} unsigned frames refused and no signed heartbeat for "
                   f"{self.signing_alarm_s:g} s - set up signing on the autopilot (deploy/README.md)")
        self.signing_alarm = why
        log.error("%s: %s (%s)", self.name, why, self.url)

    # ------------------------------------------------------------------ status
    def status(self) -> dict:
        hb = self.last.get("HEARTBEAT")
        age = None
        if "HEARTBEAT" in self.last_rx_s:
            age = round(time.monotonic() - self.last_rx_s["HEARTBEAT"], 3)
        return {
            "url": self.url, "connected": self.connected, "autopilot_alive": self.autopilot_alive,
            "target": [self.target_system, self.target_component], "epoch": self.epoch,
            "heartbeat_age_s": age, "custom_mode": getattr(hb, "custom_mode", None),
            "armed": bool(getattr(hb, "base_mode", 0) & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED) if hb else None,
            "connects": self.connects, "disconnects": self.disconnects, "heartbeat_losses": self.heartbeat_losses,
            "signed": bool(self.signing_key), "dropped": self.dropped, "rx": self.rx_count, "tx": self.tx_count,
            "signing_alarm": self.signing_alarm,
            "parse_errors": self.parse_errors, "unknown": self.unknown_count,
        }

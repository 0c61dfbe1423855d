"""A SITL-style boat autopilot that speaks MAVLink 2 like ArduPilot Rover (boat
frame) for the subset this project uses.  Behaviour copied from ArduPilot Rover
4.7.0-dev SITL ``--model motorboat`` as observed (see sim_bridge/README.md):

* HEARTBEAT sysid 1 / compid 1, MAV_TYPE_SURFACE_BOAT, MAV_AUTOPILOT_ARDUPILOTMEGA;
  boots in INITIALISING (16), then MANUAL (0).  The EKF becomes ready
  ``ekf_delay_s`` after the first client connects; arming before that is refused.
  Home is set then, where the boat has drifted to (so HOME_POSITION differs from
  the start by a little): clients must read it.
* Mission upload: after MISSION_COUNT it requests items with the deprecated
  MISSION_REQUEST (id 40), accepts MISSION_ITEM_INT (and MISSION_ITEM), ACKs at
  the end.  Items are written as they arrive (not atomic).  Item 0 is home, its
  contents are ignored.  Read-back returns GLOBAL_RELATIVE_ALT (3) for nav items,
  and, as Rover does, keeps only param1 (integer seconds) of NAV_WAYPOINT.
* MISSION_CURRENT.total = items - 1; mission_state 2 not started, 3 active, 5 complete.
* A new mission uploaded while driving in AUTO is accepted and the boat steers at
  once to the item with the *same current seq*; if the new mission is shorter than
  that seq it says "failed to restart command" and keeps driving to the old,
  deleted target.  After "Mission Complete" the boat stays in AUTO and loiters; an
  upload then does not move it until the mode goes HOLD -> AUTO.
* MISSION_CLEAR_ALL while in AUTO -> MISSION_ACK ERROR and the mission carries on.
* WP_SPEED (default 5 m/s; DO_CHANGE_SPEED overrides, as a mission item or a COMMAND_LONG
  until the next speed item), WP_RADIUS (default 3 m),
  slowing in turns; HOLD stops and keeps position; LOITER keeps position;
  GUIDED follows SET_POSITION_TARGET_GLOBAL_INT.

All sockets are 127.0.0.1.  Several clients may connect to one port at once (real
SITL has one client per serial port: 5760, 5762, 5763); we are more lenient.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from typing import Callable
from dataclasses import dataclass, field, replace

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.dialect import ROVER_MODES, mavlink2
from asv_autonomy.mavlink.mission import MAV_CMD_DO_CHANGE_SPEED, NAV_COMMANDS, MissionItem
from asv_autonomy.mavlink.resync import parse_stream
from asv_autonomy.mavlink.signing import setup_signing, signing_counters

from sim_bridge.clock import SimClock
from sim_bridge.vessel import GuidanceParams, VesselParams, VesselState, lookahead_heading, step, turn_speed_factor

log = logging.getLogger(__name__)

MODE_MANUAL, MODE_HOLD, MODE_LOITER, MODE_AUTO, MODE_GUIDED, MODE_INIT = (
    ROVER_MODES["MANUAL"], ROVER_MODES["HOLD"], ROVER_MODES["LOITER"], ROVER_MODES["AUTO"],
    ROVER_MODES["GUIDED"], ROVER_MODES["INITIALISING"])
SETTABLE_MODES = {MODE_MANUAL, MODE_HOLD, MODE_LOITER, MODE_AUTO, MODE_GUIDED}

MS_NO_MISSION, MS_NOT_STARTED, MS_ACTIVE, MS_COMPLETE = 1, 2, 3, 5


@dataclass(frozen=True)
class AutopilotConfig:
    sysid: int = 1
    compid: int = 1
    wp_speed_mps: float = 5.0             # WP_SPEED
    wp_radius_m: float = 3.0              # WP_RADIUS
    loiter_radius_m: float = 2.0          # LOIT_RADIUS
    boot_s: float = 1.0                   # INITIALISING before MANUAL (sim seconds)
    ekf_delay_s: float = 40.0             # after the first client connects (sim seconds)
    pre_home_drift_mps: tuple[float, float] = (0.05, 0.02)   # boat drifts before home is set
    telemetry_hz: float = 10.0            # GLOBAL_POSITION_INT / ATTITUDE / VFR_HUD
    slow_hz: float = 1.0                  # HEARTBEAT, SYS_STATUS, SYSTEM_TIME, MISSION_CURRENT
    upload_rerequest_s: float = 0.5       # wall seconds before re-requesting a missing item
    upload_timeout_s: float = 8.0         # wall seconds before an upload is abandoned
    dt_s: float = 0.05                    # physics step (sim seconds)
    request_int: bool = False             # True: MISSION_REQUEST_INT like PX4 (ArduPilot: MISSION_REQUEST)
    # MAV_CMD ids answered MAV_RESULT_UNSUPPORTED, as firmware without them answers (tests of the
    # fallbacks: e.g. MAV_CMD_DO_SET_MISSION_CURRENT, for which MISSION_SET_CURRENT serves)
    unsupported_commands: tuple[int, ...] = ()
    guided_timeout_s: float = 3.0         # GUIDED heading/speed target held this long (sim seconds)
    # A waypoint leg (re)started before its destination was reached begins from the stopping
    # point at rest (AR_WPNav::set_desired_location): the commanded speed ramps up from 0 at this
    # rate (m/s^2): a mission replaced every second never gets the boat going.
    leg_restart_accel_mps2: float = 0.25
    # Test hook: ignore every heading/speed or position setpoint (an autopilot that does not follow)
    ignore_setpoints: bool = False


@dataclass
class _Client:
    sock: socket.socket
    mav: object
    addr: tuple
    port: int
    send_lock: threading.Lock = field(default_factory=threading.Lock)
    alive: bool = True
    udp: bool = False                 # shares the port's datagram socket: never close it per client
    last_rx_wall: float = 0.0


@dataclass
class _Upload:
    client: _Client
    count: int
    mission_type: int
    expected: int = 0
    last_item_wall: float = 0.0
    last_request_wall: float = 0.0


class _File:
    def __init__(self, sock: socket.socket):
        self.sock = sock

    def write(self, buf: bytes) -> None:
        self.sock.sendall(buf)


class _UdpOut:
    def __init__(self, sock: socket.socket, addr: tuple):
        self.sock, self.addr = sock, addr

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.addr)


class SimAutopilot:
    def __init__(self, clock: SimClock, datum: Datum, start: VesselState, *,
                 vessel: VesselParams = VesselParams(), guidance: GuidanceParams = GuidanceParams(),
                 config: AutopilotConfig = AutopilotConfig(), ports: tuple[int, ...] = (0,),
                 udp_ports: tuple[int, ...] = (), signing_key: bytes | None = None, host: str = "127.0.0.1"):
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError("the simulator binds loopback only")
        self.clock = clock
        self.datum = datum
        self.vp = vessel
        self.gp = guidance
        self.cfg = config
        self.signing_key = signing_key
        self.host = host
        self._want_ports = tuple(ports)
        self._want_udp = tuple(udp_ports)
        self.ports: list[int] = []
        self.udp_ports: list[int] = []
        self._udp_socks: list[socket.socket] = []

        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._listeners: list[socket.socket] = []
        self._clients: list[_Client] = []
        self._refuse_until_wall = 0.0

        # vehicle state (all under _lock)
        self.state = start
        self.boot_sim_t: float | None = None
        self.sim_t = 0.0
        self.mode = MODE_INIT
        self.armed = False
        self.first_client_sim_t: float | None = None
        self.ekf_ready = False
        self.home_enu: tuple[float, float] | None = None
        self.items: list[MissionItem] = []
        self.mission_state = MS_NO_MISSION
        self.current_seq = 0
        self.resume_seq: int | None = None
        self.nav_target: tuple[float, float] | None = None    # cached: survives deleted items
        self.nav_seq: int | None = None
        self.nav_radius_m = config.wp_radius_m
        self.leg_origin: tuple[float, float] | None = None
        self.speed_cmd_mps = config.wp_speed_mps
        self.hold_point: tuple[float, float] | None = None
        self.guided_target: tuple[float, float] | None = None
        self.guided_heading: tuple[float, float, float] | None = None   # (heading rad, speed m/s, sim_t sent)
        self.leg_restart_sim_t: float | None = None
        self.reached: list[int] = []
        self.statustexts: list[str] = []
        self.upload: _Upload | None = None
        self.uploads_completed = 0
        self.dropped = {"bad_signature": 0, "unsigned": 0}
        # replay memory per signing stream, shared by every connection (ArduPilot keeps it per
        # channel): a signed frame captured earlier is refused on a new connection too
        self._stream_ts: dict = {}
        self._sign_ts = 0
        self.rx_counts: dict[str, int] = {}
        self.good_signatures = 0
        # Test hook: called (under the lock) with each mission item seq received during an upload.
        self.on_upload_item = None
        self._next_due: list[float] | None = None      # sim_t when fast / slow telemetry and home are next due

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "SimAutopilot":
        for p in self._want_ports:
            ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            ls.bind((self.host, int(p)))
            ls.listen(8)
            ls.settimeout(0.2)
            self._listeners.append(ls)
            self.ports.append(ls.getsockname()[1])
        for p in self._want_udp:
            us = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            us.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            us.bind((self.host, int(p)))
            us.settimeout(0.2)
            self._udp_socks.append(us)
            self.udp_ports.append(us.getsockname()[1])
        self.boot_sim_t = self.clock.now_s()
        self.sim_t = self.boot_sim_t
        for ls, port in zip(self._listeners, self.ports):
            self._spawn(self._accept_loop, f"sim-accept-{port}", ls, port)
        for us, port in zip(self._udp_socks, self.udp_ports):
            self._spawn(self._udp_loop, f"sim-udp-{port}", us, port)
        self._spawn(self._sim_loop, "sim-physics")
        log.info("sim autopilot listening on %s", ", ".join(f"tcp:{self.host}:{p}" for p in self.ports))
        return self

    def _spawn(self, fn, name, *args):
        t = threading.Thread(target=fn, args=args, name=name, daemon=True)
        t.start()
        self._threads.append(t)

    def stop(self) -> None:
        self._stop.set()
        for ls in self._listeners + self._udp_socks:
            try:
                ls.close()
            except OSError:
                pass
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            self._drop(c)
        for t in self._threads:
            t.join(timeout=2.0)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def url(self, index: int = 0) -> str:
        return f"tcp:{self.host}:{self.ports[index]}"

    def cut_links(self, duration_s: float) -> None:
        """Test hook: drop every client and refuse connections for ``duration_s`` wall seconds."""
        self._refuse_until_wall = time.monotonic() + duration_s
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            self._drop(c)

    # ------------------------------------------------------------------ sockets
    def _accept_loop(self, ls: socket.socket, port: int) -> None:
        while not self._stop.is_set():
            try:
                sock, addr = ls.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            if time.monotonic() < self._refuse_until_wall:
                sock.close()
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(0.2)
            mav = mavlink2.MAVLink(_File(sock), srcSystem=self.cfg.sysid, srcComponent=self.cfg.compid)
            mav.robust_parsing = True
            if self.signing_key:
                self._setup_signing(mav)
            c = _Client(sock, mav, addr, port)
            with self._lock:
                self._clients.append(c)
                if self.first_client_sim_t is None:
                    self.first_client_sim_t = self.clock.now_s()
            self._spawn(self._client_loop, f"sim-client-{addr[1]}", c)

    def _udp_loop(self, us: socket.socket, port: int) -> None:
        """One datagram socket serves every peer; a peer is a client from its first
        datagram until it goes quiet (5 s) or the links are cut."""
        clients: dict[tuple, _Client] = {}
        while not self._stop.is_set():
            now = time.monotonic()
            for addr, c in list(clients.items()):
                if not c.alive or now - c.last_rx_wall > 5.0:
                    self._drop(c)
                    del clients[addr]
            try:
                data, addr = us.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            if now < self._refuse_until_wall:
                continue
            c = clients.get(addr)
            if c is None:
                mav = mavlink2.MAVLink(_UdpOut(us, addr), srcSystem=self.cfg.sysid, srcComponent=self.cfg.compid)
                mav.robust_parsing = True
                if self.signing_key:
                    self._setup_signing(mav)
                c = _Client(us, mav, addr, port, udp=True)
                clients[addr] = c
                with self._lock:
                    self._clients.append(c)
                    if self.first_client_sim_t is None:
                        self.first_client_sim_t = self.clock.now_s()
            c.last_rx_wall = now
            try:
                with c.send_lock:
                    msgs = parse_stream(c.mav, data)
            except Exception:
                continue
            for m in msgs:
                if m.get_type() != "BAD_DATA":
                    try:
                        self._handle(c, m)
                    except Exception:
                        log.exception("sim: handling %s failed", m.get_type())

    def _setup_signing(self, mav) -> None:
        setup_signing(mav, self.signing_key, link_id=0, timestamp=self._sign_ts)
        mav.signing.stream_timestamps = self._stream_ts

    def _drop(self, c: _Client) -> None:
        with self._lock:
            if not c.alive:
                return
            c.alive = False
            if c in self._clients:
                self._clients.remove(c)
            if self.signing_key:
                for k, v in signing_counters(c.mav).items():
                    self.dropped[k] += v
                self.good_signatures += c.mav.signing.goodsig_count
                self._sign_ts = max(self._sign_ts, int(c.mav.signing.timestamp))
            if self.upload is not None and self.upload.client is c:
                self.upload = None
        if c.udp:
            return
        try:
            c.sock.close()
        except OSError:
            pass

    def _client_loop(self, c: _Client) -> None:
        while not self._stop.is_set() and c.alive:
            try:
                data = c.sock.recv(65536)
            except socket.timeout:
                continue
            except OSError:
                break
            if not data:
                break
            try:
                with c.send_lock:     # signing timestamps are shared by parse and send
                    msgs = parse_stream(c.mav, data)
            except Exception:
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    continue
                try:
                    self._handle(c, m)
                except Exception:
                    log.exception("sim: handling %s failed", m.get_type())
        self._drop(c)

    def _send(self, c: _Client, msg) -> None:
        if not c.alive:
            return
        try:
            with c.send_lock:
                c.mav.send(msg)
        except OSError:
            self._drop(c)

    def _broadcast(self, make) -> None:
        """``make(mav)`` builds the message with each client's encoder (own seq/signing)."""
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            self._send(c, make(c.mav))

    @property
    def dropped_total(self) -> dict[str, int]:
        with self._lock:
            out = dict(self.dropped)
            if self.signing_key:
                for c in self._clients:
                    for k, v in signing_counters(c.mav).items():
                        out[k] += v
            return out

    # ------------------------------------------------------------------ helpers
    def _text(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        self.statustexts.append(text)
        log.info("sim: %s", text)
        self._broadcast(lambda mav: mav.statustext_encode(severity, text.encode()[:50]))

    def _boot_ms(self) -> int:
        return int(max(0.0, self.sim_t - (self.boot_sim_t or 0.0)) * 1000) & 0xFFFFFFFF

    def _item_enu(self, it: MissionItem) -> tuple[float, float]:
        return self.datum.to_enu(it.x * 1e-7, it.y * 1e-7)

    def _pos(self) -> tuple[float, float]:
        return self.state.east_m, self.state.north_m

    def _stopping_point(self) -> tuple[float, float]:
        """Where the boat comes to rest if it brakes now: holding there avoids turning back."""
        s = self.state
        d = max(s.surge_mps, 0.0) ** 2 / (2.0 * self.vp.max_decel_mps2)
        return s.east_m + d * math.sin(s.heading_rad), s.north_m + d * math.cos(s.heading_rad)

    def _ack(self, c: _Client, command: int, result: int) -> None:
        self._send(c, c.mav.command_ack_encode(command, result, 0, 0, 0, 0))

    # ------------------------------------------------------------------ message handling
    def _handle(self, c: _Client, m) -> None:
        t = m.get_type()
        self.rx_counts[t] = self.rx_counts.get(t, 0) + 1
        if hasattr(m, "target_system") and m.target_system not in (0, self.cfg.sysid):
            return
        with self._lock:
            if t == "COMMAND_LONG":
                self._handle_command(c, m.command, [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7])
            elif t == "COMMAND_INT":
                self._handle_command(c, m.command, [m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z])
            elif t == "SET_MODE":
                self._set_mode(int(m.custom_mode))
            elif t == "MISSION_COUNT":
                self._start_upload(c, int(m.count), int(getattr(m, "mission_type", 0)))
            elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
                self._upload_item(c, m)
            elif t == "MISSION_REQUEST_LIST":
                self._send(c, c.mav.mission_count_encode(m.get_srcSystem(), m.get_srcComponent(), len(self.items),
                                                         int(getattr(m, "mission_type", 0))))
            elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                self._send_item(c, m, int_frame=(t == "MISSION_REQUEST_INT"))
            elif t == "MISSION_CLEAR_ALL":
                ok = self.mode != MODE_AUTO
                if ok:
                    self.items = []
                    self._mission_changed()
                self._send(c, c.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                       mavlink2.MAV_MISSION_ACCEPTED if ok else mavlink2.MAV_MISSION_ERROR,
                                                       int(getattr(m, "mission_type", 0))))
            elif t == "MISSION_SET_CURRENT":
                if self._set_current(int(m.seq)):
                    self._send_mission_current(c)
            elif t in ("SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED"):
                self._setpoint(m)

    def _setpoint(self, m) -> None:
        """GUIDED targets as Rover takes them (GCS_MAVLINK_Rover::handle_set_position_target_*):
        a position; or a velocity (its length the speed, capped at WP_SPEED) with the yaw field
        as the heading, or the velocity's direction without it.  Acceleration must be masked."""
        M = mavlink2
        if self.mode != MODE_GUIDED or self.cfg.ignore_setpoints:
            return
        mask = int(m.type_mask)
        pos_ignore = bool(mask & (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE))
        vel_ignore = bool(mask & (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE))
        acc_ignore = bool(mask & (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE))
        yaw_ignore = bool(mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        if not acc_ignore:
            self._text(f"Ignoring {m.get_type()}; set ACC_IGNORE in mask")
            return
        if not pos_ignore:
            if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
                self.guided_target = self.datum.to_enu(m.lat_int * 1e-7, m.lon_int * 1e-7)
            else:     # LOCAL_NED: metres north, east of the EKF origin (home here)
                he, hn = self.home_enu or (0.0, 0.0)
                self.guided_target = (he + float(m.y), hn + float(m.x))
            self.guided_heading = None
            return
        if vel_ignore:
            return
        speed = min(math.hypot(m.vx, m.vy), self.cfg.wp_speed_mps)
        if not yaw_ignore:
            heading = float(m.yaw)
            if m.vx < 0:
                speed = 0.0      # Rover would reverse; a boat here does not
        else:
            heading = math.atan2(m.vy, m.vx)
        self.guided_heading = (heading % (2 * math.pi), speed, self.sim_t)
        self.guided_target = None

    def _handle_command(self, c: _Client, cmd: int, p: list[float]) -> None:
        M = mavlink2
        if cmd in self.cfg.unsupported_commands:
            self._ack(c, cmd, M.MAV_RESULT_UNSUPPORTED)
        elif cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if not self.ekf_ready:
                    self._text("PreArm: EKF not ready / waiting for home", M.MAV_SEVERITY_CRITICAL)
                    self._ack(c, cmd, M.MAV_RESULT_FAILED)
                    return
                self.armed = True
                self._text("Arming motors")
            else:
                self.armed = False
                self._text("Disarming motors")
            self._ack(c, cmd, M.MAV_RESULT_ACCEPTED)
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            ok = self._set_mode(int(p[1]))
            self._ack(c, cmd, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED)
        elif cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            ok = self._set_current(int(p[0]))
            self._ack(c, cmd, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED)
            if ok:
                self._send_mission_current(c)
        elif cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_GET_HOME_POSITION):
            msg_id = int(p[0]) if cmd == M.MAV_CMD_REQUEST_MESSAGE else M.MAVLINK_MSG_ID_HOME_POSITION
            if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
                if self.home_enu is None:
                    self._ack(c, cmd, M.MAV_RESULT_FAILED)
                    return
                self._ack(c, cmd, M.MAV_RESULT_ACCEPTED)
                self._send_home(c)
            elif msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
                self._ack(c, cmd, M.MAV_RESULT_ACCEPTED)
                self._send_mission_current(c)
            else:
                self._ack(c, cmd, M.MAV_RESULT_UNSUPPORTED)
        elif cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            # as Rover: param2 the new target speed (m/s) until the next mission speed item;
            # a negative speed means "no change"
            if math.isfinite(p[1]) and p[1] > 0.0:
                self.speed_cmd_mps = float(p[1])
                self._ack(c, cmd, M.MAV_RESULT_ACCEPTED)
            elif math.isfinite(p[1]) and p[1] < 0.0:
                self._ack(c, cmd, M.MAV_RESULT_ACCEPTED)
            else:
                self._ack(c, cmd, M.MAV_RESULT_DENIED)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(c, cmd, M.MAV_RESULT_ACCEPTED)
        else:
            self._ack(c, cmd, M.MAV_RESULT_UNSUPPORTED)

    def _set_mode(self, mode: int) -> bool:
        if mode not in SETTABLE_MODES or self.mode == MODE_INIT:
            return False
        if mode == MODE_AUTO and len(self.items) <= 1:
            self._text("No Mission. Can't set AUTO.", mavlink2.MAV_SEVERITY_WARNING)
            return False
        prev = self.mode
        self.mode = mode
        if mode in (MODE_HOLD, MODE_LOITER, MODE_GUIDED):
            self.hold_point = self._stopping_point()
            self.guided_target = None
            self.guided_heading = None
        if mode == MODE_AUTO and prev != MODE_AUTO:
            self._enter_auto()
        return True

    def _enter_auto(self) -> None:
        self._restart_leg()
        if self.mission_state in (MS_NOT_STARTED, MS_COMPLETE, MS_NO_MISSION):
            start = self.resume_seq if self.resume_seq is not None else 1
            self.resume_seq = None
            self._advance_from(start)
        else:
            # Resume: restart the current command from where the boat is now.
            self._advance_from(self.current_seq)

    def _restart_leg(self) -> None:
        """The current leg starts again from where the boat is, at rest (module docstring)."""
        self.leg_origin = self._pos()
        self.leg_restart_sim_t = self.sim_t

    def _set_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.items) or len(self.items) <= 1:
            return False
        seq = max(seq, 1)
        if self.mode == MODE_AUTO and self.mission_state == MS_ACTIVE:
            self._restart_leg()
            self._advance_from(seq)
        else:
            self.current_seq = seq
            self.resume_seq = seq
        return True

    def _advance_from(self, idx: int) -> None:
        """AP_Mission-like: run DO items from ``idx`` up to the next nav item and make it active."""
        i = idx
        while i < len(self.items):
            it = self.items[i]
            if it.command in NAV_COMMANDS:
                self.current_seq = i
                self.nav_seq = i
                self.nav_target = self._item_enu(it)
                self.nav_radius_m = self.cfg.wp_radius_m
                self.mission_state = MS_ACTIVE
                return
            if it.command == MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
                self.speed_cmd_mps = float(it.param2)
            i += 1
        # Ran off the end: mission complete; stay in AUTO and loiter (MIS_DONE_BEHAVE 1).
        self.mission_state = MS_COMPLETE
        self.nav_target = None
        self.nav_seq = None
        self.hold_point = self._stopping_point()
        self._text("Mission Complete")

    # ------------------------------------------------------------------ mission upload / download
    def _start_upload(self, c: _Client, count: int, mission_type: int) -> None:
        if mission_type != 0:
            self._send(c, c.mav.mission_ack_encode(0, 0, mavlink2.MAV_MISSION_UNSUPPORTED, mission_type))
            return
        if count > 700:
            self._send(c, c.mav.mission_ack_encode(0, 0, mavlink2.MAV_MISSION_NO_SPACE, mission_type))
            return
        # ArduPilot truncates at once: the stored mission is mixed until the upload ends.
        if count < len(self.items):
            self.items = self.items[:count]
        now = time.monotonic()
        self.upload = _Upload(c, count, mission_type, 0, now, now)
        if count == 0:
            self.upload = None
            self._mission_changed()
            self._send(c, c.mav.mission_ack_encode(0, 0, mavlink2.MAV_MISSION_ACCEPTED, 0))
            return
        self._request_next()

    def _request_next(self) -> None:
        u = self.upload
        # Deprecated MISSION_REQUEST, as ArduPilot sends it even on MAVLink 2.
        enc = u.client.mav.mission_request_int_encode if self.cfg.request_int else u.client.mav.mission_request_encode
        self._send(u.client, enc(0, 0, u.expected, u.mission_type))

    def _upload_item(self, c: _Client, m) -> None:
        u = self.upload
        if u is None or u.client is not c:
            return
        seq = int(m.seq)
        if seq != u.expected:
            self._request_next()
            return
        if m.get_type() == "MISSION_ITEM":
            x, y = int(round(m.x * 1e7)), int(round(m.y * 1e7))
        else:
            x, y = int(m.x), int(m.y)
        cmd = int(m.command)
        frame = int(m.frame)
        p1, p2, p3, p4 = float(m.param1), float(m.param2), float(m.param3), float(m.param4)
        if cmd == mavlink2.MAV_CMD_NAV_WAYPOINT:
            # Rover keeps only the delay, as whole seconds; radius/pass-by are dropped.
            p1, p2, p3, p4 = float(int(max(0.0, min(p1, 65535)))), 0.0, 0.0, 0.0
        item = MissionItem(seq, cmd, frame, p1, p2, p3, p4, x, y, float(m.z), 0, int(m.autocontinue))
        if seq == 0 and self.home_enu is not None:
            # Item 0's contents are ignored: home stays where the autopilot put it.
            item = self._home_item()
        if seq < len(self.items):
            self.items[seq] = item
        else:
            self.items.append(item)
        if self.on_upload_item is not None:
            self.on_upload_item(seq)
            if self.upload is not u:      # the hook cut the link
                return
        u.expected += 1
        u.last_item_wall = u.last_request_wall = time.monotonic()
        if u.expected >= u.count:
            self.items = self.items[:u.count]
            self.upload = None
            self.uploads_completed += 1
            self._send(c, c.mav.mission_ack_encode(0, 0, mavlink2.MAV_MISSION_ACCEPTED, 0))
            self._mission_changed()
        else:
            self._request_next()

    def _home_item(self) -> MissionItem:
        lat, lon = self.datum.to_wgs84(*self.home_enu) if self.home_enu else (0.0, 0.0)
        return MissionItem(0, mavlink2.MAV_CMD_NAV_WAYPOINT, mavlink2.MAV_FRAME_GLOBAL, x=int(round(lat * 1e7)),
                           y=int(round(lon * 1e7)), z=0.0)

    def _mission_changed(self) -> None:
        n = len(self.items)
        if self.mode == MODE_AUTO and self.mission_state == MS_ACTIVE:
            if self.current_seq < n:
                self._restart_leg()
                self._advance_from(self.current_seq)
            else:
                # Observed on ArduPilot: keeps driving to the old, deleted target.
                self._text("Mission: failed to restart command", mavlink2.MAV_SEVERITY_WARNING)
        elif self.mission_state == MS_COMPLETE and self.mode == MODE_AUTO:
            pass    # stays complete (loitering) until HOLD -> AUTO
        else:
            self.mission_state = MS_NOT_STARTED if n > 1 else MS_NO_MISSION
            if n <= 1:
                self.current_seq = 0

    def _send_item(self, c: _Client, m, int_frame: bool) -> None:
        seq = int(m.seq)
        mt = int(getattr(m, "mission_type", 0))
        if not 0 <= seq < len(self.items):
            self._send(c, c.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                   mavlink2.MAV_MISSION_INVALID_SEQUENCE, mt))
            return
        it = self._home_item() if (seq == 0 and self.home_enu is not None) else self.items[seq]
        if it.command in NAV_COMMANDS:
            frame = {mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                     mavlink2.MAV_FRAME_GLOBAL_INT: mavlink2.MAV_FRAME_GLOBAL}.get(it.frame, it.frame)
        else:
            frame = mavlink2.MAV_FRAME_GLOBAL
        cur = 1 if seq == self.current_seq else 0
        if int_frame:
            msg = c.mav.mission_item_int_encode(m.get_srcSystem(), m.get_srcComponent(), seq, frame, it.command, cur,
                                                it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                                it.x, it.y, it.z, mt)
        else:
            msg = c.mav.mission_item_encode(m.get_srcSystem(), m.get_srcComponent(), seq, frame, it.command, cur,
                                            it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                            it.x * 1e-7, it.y * 1e-7, it.z, mt)
        self._send(c, msg)

    # ------------------------------------------------------------------ telemetry
    def _send_home(self, c: _Client | None = None) -> None:
        if self.home_enu is None:
            return
        lat, lon = self.datum.to_wgs84(*self.home_enu)
        make = lambda mav: mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)), 0, 0.0, 0.0, 0.0,
                                                    [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self.sim_t * 1e6))
        if c is None:
            self._broadcast(make)
        else:
            self._send(c, make(c.mav))

    def _mission_current_args(self) -> tuple[int, int, int, int]:
        total = max(0, len(self.items) - 1)
        return self.current_seq, total, self.mission_state, 1 if self.mode == MODE_AUTO else 0

    def _send_mission_current(self, c: _Client | None = None) -> None:
        args = self._mission_current_args()
        if c is None:
            self._broadcast(lambda mav: mav.mission_current_encode(*args))
        else:
            self._send(c, c.mav.mission_current_encode(*args))

    def _send_fast(self) -> None:
        s, vp = self.state, self.vp
        tb = self._boot_ms()
        if self.ekf_ready:
            lat, lon = self.datum.to_wgs84(s.east_m, s.north_m)
            lat_i, lon_i = int(round(lat * 1e7)), int(round(lon * 1e7))
        else:
            lat_i = lon_i = 0       # no position before the EKF has one, as on ArduPilot
        ve, vn = s.ground_velocity(vp)
        hdg_deg = math.degrees(s.heading_rad) % 360.0
        sog = math.hypot(ve, vn)
        yaw = (s.heading_rad + math.pi) % (2 * math.pi) - math.pi
        self._broadcast(lambda mav: mav.global_position_int_encode(tb, lat_i, lon_i, 0, 0, int(round(vn * 100)),
                                                                   int(round(ve * 100)), 0,
                                                                   int(round(hdg_deg * 100)) % 36000))
        self._broadcast(lambda mav: mav.attitude_encode(tb, 0.0, 0.0, yaw, 0.0, 0.0, s.yaw_rate_rad_s))
        thr = int(round(100 * s.surge_mps / max(vp.max_speed_mps, 1e-6)))
        self._broadcast(lambda mav: mav.vfr_hud_encode(max(0.0, s.surge_mps), sog, int(round(hdg_deg)) % 360,
                                                       max(0, min(100, thr)), 0.0, 0.0))

    def _send_slow(self) -> None:
        M = mavlink2
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode in (MODE_AUTO, MODE_GUIDED):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_AUTO_ENABLED
        status = M.MAV_STATE_ACTIVE if self.armed else (M.MAV_STATE_BOOT if self.mode == MODE_INIT else M.MAV_STATE_STANDBY)
        mode = self.mode
        self._broadcast(lambda mav: mav.heartbeat_encode(M.MAV_TYPE_SURFACE_BOAT, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                         base, mode, status, 3))
        sensors = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_3D_GYRO
        health = sensors if self.ekf_ready else M.MAV_SYS_STATUS_SENSOR_3D_GYRO
        self._broadcast(lambda mav: mav.sys_status_encode(sensors, sensors, health, 100, 12600, 150, 90,
                                                          0, 0, 0, 0, 0, 0))
        # EKF_STATUS_REPORT flags as ArduPilot's: attitude only (constant position mode) before GPS
        flags = 0x33F if self.ekf_ready else (M.EKF_ATTITUDE | M.EKF_CONST_POS_MODE)
        self._broadcast(lambda mav: mav.ekf_status_report_encode(flags, 0.1, 0.1, 0.1, 0.1, 0.0))
        utc_us = int(self.clock.epoch_utc_s * 1e6 + self.sim_t * 1e6)
        tb = self._boot_ms()
        self._broadcast(lambda mav: mav.system_time_encode(utc_us, tb))
        self._send_mission_current()

    # ------------------------------------------------------------------ physics + guidance
    def _guidance(self) -> tuple[float, float | None]:
        """(speed command, heading command) for the current mode."""
        s = self.state
        e, n = s.east_m, s.north_m
        if not self.armed or self.mode in (MODE_MANUAL, MODE_INIT):
            return 0.0, None
        if self.mode == MODE_AUTO and self.mission_state == MS_ACTIVE and self.nav_target is not None:
            return self._follow_leg()
        if self.mode == MODE_GUIDED and self.guided_heading is not None:
            heading, speed, sent = self.guided_heading
            if self.sim_t - sent <= self.cfg.guided_timeout_s:
                return speed, heading
            self._text("target not received last 3secs, stopping", mavlink2.MAV_SEVERITY_WARNING)
            self.guided_heading = None
            self.hold_point = self._stopping_point()
        if self.mode == MODE_GUIDED and self.guided_target is not None:
            tgt = self.guided_target
            d = math.hypot(tgt[0] - e, tgt[1] - n)
            if d > self.cfg.wp_radius_m:
                hd, _, _ = lookahead_heading(e, n, (e, n), tgt, self.gp.lookahead_min_m)
                v = min(self.speed_cmd_mps, math.sqrt(2 * self.vp.max_decel_mps2 * 0.5 * d))
                return v, hd
            self.hold_point = tgt
        # HOLD / LOITER / AUTO complete / GUIDED arrived: keep position.
        hp = self.hold_point or (e, n)
        radius = self.cfg.loiter_radius_m if self.mode == MODE_LOITER else self.gp.hold_radius_m
        d = math.hypot(hp[0] - e, hp[1] - n)
        if d <= radius:
            return 0.0, None
        hd = math.atan2(hp[0] - e, hp[1] - n) % (2 * math.pi)
        return min(self.gp.hold_speed_mps, 0.3 * d), hd

    def _follow_leg(self) -> tuple[float, float | None]:
        s = self.state
        e, n = s.east_m, s.north_m
        tgt = self.nav_target
        origin = self.leg_origin or (e, n)
        L = max(self.gp.lookahead_min_m, s.surge_mps * self.gp.lookahead_time_s)
        hd, remaining, _ = lookahead_heading(e, n, origin, tgt, L)
        dist = math.hypot(tgt[0] - e, tgt[1] - n)
        leg_len = math.hypot(tgt[0] - origin[0], tgt[1] - origin[1])
        if dist <= self.nav_radius_m or (remaining <= 0.0 and leg_len > 1e-6):
            self._reached(self.nav_seq)
            if self.mission_state != MS_ACTIVE or self.nav_target is None:
                return 0.0, None
            return self._follow_leg()
        nxt = self._next_nav_enu(self.nav_seq)
        v = self.speed_cmd_mps
        if self.leg_restart_sim_t is not None:
            v = min(v, self.cfg.leg_restart_accel_mps2 * (self.sim_t - self.leg_restart_sim_t))
        if dist < self.gp.turn_slowdown_dist_m and nxt is not None:
            v *= turn_speed_factor(origin, tgt, nxt, self.gp)
        if nxt is None:
            # Final waypoint: brake so we stop near it.
            v = min(v, math.sqrt(2.0 * self.vp.max_decel_mps2 * 0.6 * max(dist - 0.5, 0.0)) + 0.3)
        return v, hd

    def _next_nav_enu(self, seq: int | None) -> tuple[float, float] | None:
        if seq is None:
            return None
        for it in self.items[seq + 1:]:
            if it.command in NAV_COMMANDS:
                return self._item_enu(it)
        return None

    def _reached(self, seq: int | None) -> None:
        if seq is None:
            return
        self.leg_restart_sim_t = None       # the next leg is joined under way (a "fast waypoint")
        self.reached.append(seq)
        self._broadcast(lambda mav: mav.mission_item_reached_encode(seq))
        self.leg_origin = self.nav_target
        self._advance_from(seq + 1)
        self._send_mission_current()

    def _physics(self, dt: float) -> None:
        if self.mode == MODE_INIT and self.sim_t - (self.boot_sim_t or 0.0) >= self.cfg.boot_s:
            self.mode = MODE_MANUAL
        if not self.ekf_ready:
            if self.first_client_sim_t is not None and self.sim_t - self.first_client_sim_t >= self.cfg.ekf_delay_s:
                self.ekf_ready = True
                self.home_enu = self._pos()
                self._text("EKF3 IMU0 is using GPS")
                self._send_home()
            else:
                de, dn = self.cfg.pre_home_drift_mps
                self.state = replace(self.state, east_m=self.state.east_m + de * dt, north_m=self.state.north_m + dn * dt)
                return
        v, hd = self._guidance()
        self.state = step(self.state, self.vp, v, hd, dt)

    def advance(self, dt: float) -> None:
        """One physics step of ``dt`` simulated seconds and the telemetry due by then (the physics
        thread's step; the lock-step loop calls it directly, with no thread and no socket)."""
        with self._lock:
            if self._next_due is None:
                self._next_due = [self.sim_t] * 3          # fast telemetry, slow telemetry, home
            due = self._next_due
            self.sim_t += dt
            self._physics(dt)
            if self.sim_t >= due[0]:
                self._send_fast()
                due[0] = self.sim_t + 1.0 / self.cfg.telemetry_hz
            if self.sim_t >= due[1]:
                self._send_slow()
                due[1] = self.sim_t + 1.0 / self.cfg.slow_hz
            if self.sim_t >= due[2] and self.home_enu is not None:
                self._send_home()
                due[2] = self.sim_t + 5.0
            self._service_upload()

    def connect_inprocess(self, deliver) -> Callable[[object], None]:
        """A client in this process (the lock-step loop): every message the autopilot sends goes to
        ``deliver(msg)`` as a decoded pymavlink message; returns ``handle(msg)``, which hands the
        autopilot a message as if it had arrived on a link.  Counts as a connecting client."""
        mav = mavlink2.MAVLink(None, srcSystem=self.cfg.sysid, srcComponent=self.cfg.compid)
        mav.send = lambda msg, force_mavlink1=False: deliver(msg)      # no bytes: the message itself
        c = _Client(None, mav, ("in-process", 0), 0)
        with self._lock:
            self._clients.append(c)
            if self.first_client_sim_t is None:
                self.first_client_sim_t = self.clock.now_s()
        return lambda msg: self._handle(c, msg)

    def _sim_loop(self) -> None:
        dt = self.cfg.dt_s
        while not self._stop.is_set():
            target = self.clock.now_s()
            steps = 0
            # Catch up with the shared clock; cap the burst so I/O still gets a turn.
            while self.sim_t + dt <= target and steps < 200:
                self.advance(dt)
                steps += 1
            if steps == 0:
                with self._lock:
                    self._service_upload()
            time.sleep(min(0.01, self.clock.wall_delay_s(dt)))

    def _service_upload(self) -> None:
        u = self.upload
        if u is None:
            return
        now = time.monotonic()
        if now - u.last_item_wall > self.cfg.upload_timeout_s:
            self.upload = None
            self._send(u.client, u.client.mav.mission_ack_encode(0, 0, mavlink2.MAV_MISSION_OPERATION_CANCELLED, 0))
            self._text("Mission upload timeout", mavlink2.MAV_SEVERITY_WARNING)
            return
        if now - u.last_request_wall > self.cfg.upload_rerequest_s:
            u.last_request_wall = now
            self._request_next()

    # ------------------------------------------------------------------ inspection (tests, bridge)
    def snapshot(self) -> dict:
        with self._lock:
            return {"sim_t": self.sim_t, "mode": self.mode, "armed": self.armed, "ekf_ready": self.ekf_ready,
                    "east_m": self.state.east_m, "north_m": self.state.north_m,
                    "heading_rad": self.state.heading_rad, "speed_mps": self.state.speed_over_ground(self.vp),
                    "current_seq": self.current_seq, "mission_state": self.mission_state,
                    "nav_target": self.nav_target, "items": len(self.items), "reached": list(self.reached),
                    "uploads": self.uploads_completed, "speed_cmd_mps": self.speed_cmd_mps,
                    "home_enu": self.home_enu}

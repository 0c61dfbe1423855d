"""`asv-autonomy demo [SCENARIO]`: the closed loop on loopback, in one command.

    simulator (own process)            node (this process)                  monitor (this process)
    autopilot  --MAVLink 2 tcp-->      MAVLink commander <- replanner       Zenoh client: own ship,
    traffic    --Zenoh (client)-->     Zenoh hub (peer, listening)  -->     tracks, plans, status
    bridge     --Zenoh (client)-->

All on 127.0.0.1, Zenoh multicast scouting and gossip off.  The node follows the
simulated clock through the own-ship stamps (``time_source = "messages"``), so
``--speedup K`` speeds up the whole stack.  The simulator arms the boat only when
the commander asks, which the demo allows (``allow_arm``/``allow_auto``).

At the end a report: arrival, time, path length, minimum distance to each target
and to land, CPA per encounter, replans and uploads, collisions (ground truth
from the simulator).  Exit status 0 when the boat arrived without a collision.

``--sitl [PATH]`` runs the loop against ArduPilot Rover SITL instead of our simulator: the
demo starts SITL itself at the scene's start (home, heading, WP_SPEED / WP_RADIUS for the scene,
``--speedup`` passed on), waits for its EKF, and stops it at the end.  The commander drives
SERIAL1 (signing enforced there once set up), the telemetry bridge reads SERIAL0 (which starts
SITL's clock); the simulator process then runs only the traffic, on SITL's clock.
``--autopilot URL`` drives an autopilot someone else started (the bridge on ``--telemetry``).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable

log = logging.getLogger(__name__)


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default="harbour", help="shipped scene name or scenario TOML (default harbour)")
    parser.add_argument("--speedup", type=float, default=1.0, help="run the simulation K times faster than real time")
    parser.add_argument("--timeout-s", type=float, default=300.0, help="give up after this much simulated time")
    parser.add_argument("--no-monitor", action="store_true", help="do not serve the live web monitor (CI)")
    parser.add_argument("--monitor-port", type=int, default=8765, help="web monitor HTTP port on 127.0.0.1 (0 = any free)")
    parser.add_argument("--headless", action="store_true", help="plain progress lines instead of a live status line")
    parser.add_argument("--autopilot", default=None, metavar="URL",
                        help="drive this autopilot (ArduPilot Rover SITL: tcp:127.0.0.1:5760) instead of the simulator")
    parser.add_argument("--sitl", nargs="?", const="", default=None, metavar="PATH",
                        help="run against ArduPilot Rover SITL, started and stopped by the demo: PATH is an "
                             "ardurover binary or a start script taking start-sitl.sh's options (default "
                             "$ASV_ARDUPILOT_SITL, then ../shared/sitl/start-sitl.sh)")
    parser.add_argument("--sitl-instance", type=int, default=None, metavar="I",
                        help="with --sitl: SITL instance (ports 5760+10*I, +2, +3; default the first free one)")
    parser.add_argument("--sitl-param", action="append", default=[], metavar="NAME=VALUE",
                        help="with --sitl: set an ArduPilot parameter (repeatable), e.g. --sitl-param "
                             "FS_GCS_ENABLE=1; WP_SPEED and WP_RADIUS default to what the scene needs")
    parser.add_argument("--sim-option", action="append", default=[], metavar="ARG",
                        help="pass ARG to our simulator (repeatable; see 'asv-autonomy sim --help'), e.g. "
                             "--sim-option=--current=0.3,0 or --sim-option=--ignore-setpoints")
    parser.add_argument("--telemetry", default=None, metavar="URL",
                        help="with --autopilot: where the telemetry bridge connects (default: same host, port + 2)")
    parser.add_argument("--signing-key", default=None, metavar="FILE",
                        help="MAVLink 2 signing key file (both the commander and the simulated autopilot use it)")
    parser.add_argument("--vessel-id", default="asv1")
    parser.add_argument("--alpha", type=float, default=None, help="planner alpha (default: the scenario's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ekf-delay-s", type=float, default=3.0,
                        help="seconds into the scene at which the autopilot can sail: our simulator's EKF delay; "
                             "with --sitl the scene (the traffic) starts this long before SITL's EKF is ready")
    parser.add_argument("--out", default=None, help="write the report JSON here")
    parser.add_argument("--keep-logs", default=None, metavar="DIR", help="keep the simulator log here")
    parser.add_argument("--record", default=None, metavar="FILE",
                        help="record every Zenoh sample of the run (JSON lines, .gz ok); replay it with "
                             "'asv-autonomy monitor --replay FILE' or render it with 'asv-autonomy plot'")
    parser.add_argument("--set", action="append", default=[], dest="node_set", metavar="SECTION.KEY=VALUE",
                        help="change one of the node's planner, replan, ingest or mavlink settings (repeatable; "
                             "VALUE as in TOML), e.g. --set mavlink.command=mission to drive AUTO missions, --set "
                             "replan.executor=process to plan in a child process, --set planner.deadline_s=0.75, "
                             "--set ingest.track_filter=false to take each target's newest report unfiltered")
    parser.add_argument("--lockstep", action="store_true",
                        help="run the loop in lock-step in this process (simulator, traffic, the node's ingest and "
                             "replanner, the GUIDED commander: experiments/lockstep.py): simulated time advances "
                             "only when each has done its step, the planner on iteration budgets with its latency "
                             "charged to simulated time; the same result at any speed and load, as fast as the CPU "
                             "allows (--speedup K: no faster than K times real time).  No monitor, no recording")
    parser.add_argument("--latency", default=None, metavar="MODEL",
                        help="with --lockstep: the planner's latency model (affine:A,B, fixed:A, measured[:SCALE]; "
                             "see 'asv-autonomy bench safety --help')")
    parser.add_argument("--sensor", action="append", default=[], metavar="KEY=VALUE",
                        help="with --lockstep: a traffic sensor setting (sim_bridge.traffic.SensorConfig's fields, "
                             "e.g. radar_position_sigma_m=2, radar_dropout=0.3; detect_after_s=10: no report of any "
                             "target before 10 s)")
    parser.add_argument("--node-log", default=None, metavar="FILE",
                        help="write the node's log at INFO level here (.gz ok), each line stamped with the "
                             "simulated time (t=...) and the wall-clock UTC (utc=..., as in a recording): "
                             "why plans were discarded, held, slowed")


# --------------------------------------------------------------------------- terminal progress
class Monitor:
    """Terminal progress view: a Zenoh subscriber that watches the vessel through
    the wire contract only (the web monitor, asv_autonomy.monitor, runs beside it)."""

    def __init__(self, session, vessel_id: str, datum, goal, targets_radius: dict | None = None):
        from asv_autonomy.interfaces import keys, wire
        self.datum = datum
        self.goal = goal
        self.lock = threading.Lock()
        self.own = None
        self.own_enu = None
        self.status = None
        self.plans = 0
        self.last_plan_id = None
        self.ais: dict[int, object] = {}
        self.min_target_m: dict[str, float] = {}
        self._subs = [
            session.declare_subscriber(keys.ownship_state(vessel_id), self._cb(wire.decode_ownship_state, self._on_own)),
            session.declare_subscriber(keys.status(vessel_id), self._cb(wire.decode_status, self._on_status)),
            session.declare_subscriber(keys.plan(vessel_id), self._cb(wire.decode_plan, self._on_plan)),
            session.declare_subscriber(keys.ais_tracks_all(vessel_id), self._cb(wire.decode_ais_track, self._on_ais)),
        ]

    @staticmethod
    def _cb(decode, handler):
        def cb(sample):
            try:
                handler(decode(bytes(sample.payload.to_bytes())))
            except Exception:      # a bad sample must not stop the monitor
                log.debug("monitor: undecodable sample", exc_info=True)
        return cb

    def _on_own(self, m) -> None:
        e, n = self.datum.to_enu(m.lat_deg, m.lon_deg)
        with self.lock:
            self.own, self.own_enu = m, (e, n)
            for a in self.ais.values():
                ae, an = self.datum.to_enu(a.lat_deg, a.lon_deg)
                # Predict the target to the own-ship stamp (constant velocity, as AIS users do).
                dt = m.stamp_utc_s - a.stamp_utc_s
                c = math.radians(a.course_deg)
                ae += a.speed_mps * math.sin(c) * dt
                an += a.speed_mps * math.cos(c) * dt
                key = a.name or str(a.mmsi)
                self.min_target_m[key] = min(self.min_target_m.get(key, math.inf), math.hypot(ae - e, an - n))

    def _on_status(self, m) -> None:
        with self.lock:
            self.status = m

    def _on_plan(self, m) -> None:
        with self.lock:
            self.plans += 1
            self.last_plan_id = m.plan_id

    def _on_ais(self, m) -> None:
        with self.lock:
            self.ais[m.mmsi] = m

    def line(self, sim_t: float) -> str:
        with self.lock:
            own, st, enu = self.own, self.status, self.own_enu
            mins = dict(self.min_target_m)
            plans = self.plans
        if own is None:
            return f"t={sim_t:6.1f}s  waiting for own-ship state (autopilot EKF / bridge)"
        dgoal = math.hypot(enu[0] - self.goal.east_m, enu[1] - self.goal.north_m)
        veh = (st.vehicle if st is not None else {}) or {}
        tgt = " ".join(f"{k}:{v:.1f}m" for k, v in sorted(mins.items())) or "-"
        state = st.state if st is not None else "?"
        return (f"t={sim_t:6.1f}s  pos=({enu[0]:6.1f},{enu[1]:6.1f})  v={own.speed_mps:4.2f}m/s  goal {dgoal:6.1f}m  "
                f"node={state:<12} mode={veh.get('mode') or '-':<6} plans={plans:<4} uploads={veh.get('uploads', 0):<4} "
                f"min target {tgt}")

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)


# --------------------------------------------------------------------------- running
def _node_config(args, sc, zport: int, mav_url: str, keys_file: Path | None = None):
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.planning.settings import parse_section_overrides
    overrides = parse_section_overrides(getattr(args, "node_set", None), ("planner", "replan", "ingest", "mavlink"))
    planner = {**sc.planner, **overrides["planner"]}
    if args.alpha is not None:
        planner["alpha"] = float(args.alpha)
    planner.setdefault("time_budget_s", 0.15)
    # Freshness limits are in simulated seconds; a wall-clock hiccup (a loaded machine,
    # a GC pause) grows K-fold in simulated time, so they grow with the speed-up.
    stretch = max(1.0, float(args.speedup) / 2.0)
    # The planner's caps for a search that finds nothing are wall-clock seconds: at speed-up K
    # a 2 s search would be 2K simulated seconds of sailing on a plan that just failed.  Shrink
    # them with the speed-up (down to a floor that still leaves a few thousand iterations).
    planner.setdefault("max_time_s", max(0.4, 2.0 / stretch))
    planner.setdefault("slow_max_time_s", max(0.25, 0.5 / stretch))
    data = {
        "node": {"vessel_id": args.vessel_id, "scenario": str(args.scenario), "time_source": "messages",
                 "time_rate": float(args.speedup)},
        "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{zport}"], "connect": [], "lease_ms": 2000},
        "replan": {"seed": int(args.seed), "max_result_age_s": 1.5 * stretch, **overrides["replan"]},
        "ingest": {"ownship_timeout_s": 5.0 * stretch, "stamp_jitter_s": 2.0 * stretch, **overrides["ingest"]},
        "publish": {"risk_map": True, "risk_map_period_s": 2.0},
        "planner": planner,
        "mavlink": {"url": mav_url, "allow_arm": True, "allow_auto": True,
                    **({"signing_key_file": str(args.signing_key)} if args.signing_key else {}), **overrides["mavlink"]},
        **({"command": {"keys_file": str(keys_file)}} if keys_file is not None else {}),
    }
    return parse_config(data, "demo")


def _start_sim(args, tmp: Path, zport: int, mport: int | None, epoch: float | None,
               goal_radius_m: float) -> tuple[subprocess.Popen, Path, Path]:
    from sim_bridge.process import start_sim_process

    ready, report = tmp / "sim_ready.json", tmp / "sim_report.json"
    cmd = [str(args.scenario), "--vessel-id", args.vessel_id,
           "--speedup", repr(float(args.speedup)), "--zenoh-mode", "client",
           "--zenoh-connect", f"tcp/127.0.0.1:{zport}", "--report-out", str(report),
           "--ekf-delay-s", repr(float(args.ekf_delay_s)), "--seed", str(args.seed), "--exit-with-parent"]
    if epoch is not None:
        cmd += ["--clock-epoch", repr(epoch)]
    cmd += [str(x) for x in getattr(args, "sim_option", None) or []]
    if args.signing_key:
        cmd += ["--signing-key", str(args.signing_key)]
    if mport is not None:
        # WP_RADIUS well inside the goal radius, or the boat may stop on its edge.
        cmd += ["--port", str(mport), "--wp-radius", repr(min(3.0, 0.5 * goal_radius_m))]
    else:
        cmd += ["--autopilot", args.telemetry]
    log_path = (Path(args.keep_logs) if args.keep_logs else tmp) / "sim.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    proc = start_sim_process(cmd, ready, log_path)
    return proc, ready, report


def _record_meta(args, clock_epoch_utc_s: float | None = None) -> dict:
    """What a recording's header says about the run: the scenario as `load_scenario` takes it, the
    demo's settings the node's configuration follows from, and the simulated clock's epoch (a
    message stamped ``u`` UTC is ``u - epoch`` simulated seconds into the run, the node log's t)."""
    from asv_autonomy.scenario import SHIPPED_SCENES
    ref = str(args.scenario)
    if ref not in SHIPPED_SCENES:
        ref = str(Path(ref).resolve())
    # speed-up, alpha and seed: what `plan RECORDING --at T` needs to plan as the node did
    meta = {"scenario": ref, "vessel_id": args.vessel_id, "speedup": float(args.speedup),
            "alpha": None if args.alpha is None else float(args.alpha), "seed": int(args.seed)}
    if getattr(args, "node_set", None):
        meta["node_set"] = [str(x) for x in args.node_set]     # --set: the replay's node runs with them too
    if clock_epoch_utc_s is not None:
        meta["clock_epoch_utc_s"] = float(clock_epoch_utc_s)
    return meta


def _start_web_monitor(session, args, sc, epoch: float | None = None, operator_key: Path | None = None):
    """The web monitor in this process, sharing the demo's Zenoh session; a busy
    port falls back to any free one.  A monitor failure never stops the demo."""
    try:
        from asv_autonomy.monitor import start_monitor
    except ImportError:
        log.warning("web monitor not available in this build")
        return None
    for port in dict.fromkeys((int(args.monitor_port), 0)):
        try:
            return start_monitor(None, [args.vessel_id], "127.0.0.1", port, sc, session=session,
                                 record_path=getattr(args, "record", None), record_meta=_record_meta(args, epoch),
                                 operator_key=operator_key, sim_epoch_utc_s=epoch)
        except OSError as exc:
            log.warning("web monitor on port %d: %s", port, exc)
        except Exception:
            log.exception("web monitor failed to start")
            return None
    return None


def _new_operator_key(directory: Path) -> Path:
    """A fresh operator key file (0600) in the demo's temporary directory."""
    from asv_autonomy.interfaces.command_auth import write_new_keyring
    path = directory / "operator.key"
    write_new_keyring(path, "demo-operator")
    return path


def stacks_path(node_log: str | Path) -> Path:
    """Where a node stall's thread stacks go: ``X.log.gz`` -> ``X.stacks.txt``."""
    p = Path(node_log)
    name = p.name
    for suffix in (".gz", ".log"):
        name = name[: -len(suffix)] if name.endswith(suffix) else name
    return p.with_name(name + ".stacks.txt")


class capture_log:
    """Copy the package's log records at INFO and above into ``path`` (gzip if it ends in .gz),
    each stamped with the simulated time ``now_s()``, without changing what reaches the console:
    records below the level the console had keep off it.  ``close()`` undoes it."""

    def __init__(self, path, now_s: Callable[[], float], logger_name: str = "asv_autonomy"):
        import gzip
        self.logger = logging.getLogger(logger_name)
        stream = gzip.open(path, "wt", encoding="utf-8") if str(path).endswith(".gz") else \
            open(path, "w", encoding="utf-8")
        self.file = logging.StreamHandler(stream)
        self.file.setLevel(logging.INFO)
        self.file.setFormatter(_SimTimeFormatter(now_s))
        self.console_level = self.logger.getEffectiveLevel()
        self.old_level, self.old_propagate = self.logger.level, self.logger.propagate
        self.to_console = _Forward(self.console_level)
        self.logger.addHandler(self.file)
        self.logger.addHandler(self.to_console)
        self.logger.setLevel(min(self.console_level, logging.INFO))
        self.logger.propagate = False      # the console gets what it got before, through _Forward

    def close(self) -> None:
        self.logger.removeHandler(self.file)
        self.logger.removeHandler(self.to_console)
        self.logger.setLevel(self.old_level)
        self.logger.propagate = self.old_propagate
        self.file.close()
        self.file.stream.close()


class _SimTimeFormatter(logging.Formatter):
    def __init__(self, now_s):
        # simulated seconds (the node's and the simulator's time) and wall-clock UTC (a recording's "utc")
        super().__init__("t=%(sim_t).2f utc=%(created).3f %(levelname)s %(name)s: %(message)s")
        self.now_s = now_s

    def format(self, record):
        record.sim_t = self.now_s()
        return super().format(record)


class _Forward(logging.Handler):
    """Hands records at ``level`` and above to the root logger's handlers (or Python's last
    resort), as propagation would have."""

    def emit(self, record):
        if record.levelno < self.level:
            return
        handlers = logging.getLogger().handlers or ([logging.lastResort] if logging.lastResort else [])
        for h in handlers:
            if record.levelno >= h.level:
                h.handle(record)


def run_demo(args, out=sys.stdout) -> dict:
    from asv_autonomy.scenario import load_scenario
    from asv_autonomy.interfaces.zenoh_util import free_port

    if not args.speedup > 0:
        raise ValueError("--speedup must be > 0")
    sc = load_scenario(args.scenario)
    if getattr(args, "lockstep", False):
        return _run_lockstep(args, sc)
    if getattr(args, "latency", None) or getattr(args, "sensor", None):
        raise ValueError("--latency and --sensor are the lock-step loop's: add --lockstep")
    zport = free_port()
    sitl = None
    if getattr(args, "sitl", None) is not None:
        if args.autopilot:
            raise ValueError("--sitl starts its own autopilot: leave out --autopilot")
        sitl = _start_sitl(args, sc)
        args.autopilot, args.telemetry = sitl.url(1), sitl.url(0)
    try:
        return _run_demo(args, sc, zport, sitl, out)
    finally:
        if sitl is not None:
            sitl.stop()          # (with --keep-logs its log is already there)


def _run_lockstep(args, sc) -> dict:
    """The demo's loop in lock-step (experiments/lockstep.py): its report, in the demo's keys."""
    from sim_bridge.traffic import SensorConfig
    from asv_autonomy_tools.experiments import lockstep
    incompatible = [name for name, on in (("--sitl", getattr(args, "sitl", None) is not None),
                                          ("--autopilot", bool(args.autopilot)), ("--record", bool(args.record)),
                                          ("--signing-key", bool(args.signing_key)),
                                          ("--sim-option", bool(getattr(args, "sim_option", None))),
                                          ("--node-log", bool(getattr(args, "node_log", None))))
                    if on]
    if incompatible:
        raise ValueError(f"--lockstep runs our simulator in this process: {', '.join(incompatible)} "
                         "need the wall-clock loop")
    known = set(SensorConfig.__dataclass_fields__) | {"detect_after_s"}
    sensors = {}
    for item in getattr(args, "sensor", None) or ():
        key, eq, val = str(item).partition("=")
        if not eq or key not in known:
            raise ValueError(f"--sensor {item!r}: expected KEY=VALUE with KEY one of {', '.join(sorted(known))}")
        try:
            sensors[key] = float(val)
        except ValueError:
            raise ValueError(f"--sensor {item!r}: the value must be a number") from None
    latency = lockstep.LatencyModel.parse(args.latency) if args.latency else lockstep.DEFAULT_LATENCY
    pace = float(args.speedup) if args.speedup != 1.0 else None     # (the default 1: as fast as it goes)
    r = lockstep.run_lockstep(sc, alpha=args.alpha, seed=int(args.seed), node_set=list(args.node_set or ()),
                              latency=latency, timeout_s=float(args.timeout_s), pace=pace, sensors=sensors,
                              vessel_id=args.vessel_id)
    r["speedup"] = pace
    r.pop("plans_log", None)
    return r


SITL_BOOT_SPEEDUP = 10.0


def _start_sitl(args, sc):
    """ArduPilot SITL at the scene's start, with the parameters the scene needs."""
    from sim_bridge.ardupilot_sitl import (SitlError, find_sitl, free_instance, scene_parameters, sitl_skip_reason,
                                           start_sitl)
    path = find_sitl(args.sitl or None)
    if path is None:
        raise RuntimeError(sitl_skip_reason())
    lat, lon = sc.datum.to_wgs84(sc.start.east_m, sc.start.north_m)
    home = (lat, lon, 0.0, math.degrees(sc.start.heading_rad) % 360.0)
    log_path = Path(args.keep_logs) / "sitl.log" if getattr(args, "keep_logs", None) else None
    if log_path is not None:
        log_path.parent.mkdir(parents=True, exist_ok=True)
    params = scene_parameters(sc)
    for item in getattr(args, "sitl_param", None) or []:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            params[name.strip().upper()] = float(value)
        except ValueError:
            raise ValueError(f"--sitl-param {item!r}: expected NAME=NUMBER, e.g. WP_SPEED=2") from None
    # SITL boots (EKF, GPS: ~40 simulated s) at a brisk speed-up and runs the scene at --speedup: the
    # demo sets SIM_SPEEDUP once the EKF is ready (_run_demo)
    boot = max(float(args.speedup), SITL_BOOT_SPEEDUP)
    last = None
    for attempt in range(3):     # two runs side by side may pick the same free instance
        inst = getattr(args, "sitl_instance", None)
        try:
            return start_sitl(path, home=home, instance=inst if inst is not None else free_instance(attempt * 3),
                              speedup=boot, parameters=params, log_path=log_path)
        except SitlError as exc:
            last = exc
            if inst is not None:
                break
    raise last


def _run_demo(args, sc, zport: int, sitl, out) -> dict:
    from asv_autonomy.mavlink.mission import chart_segment_checker
    from sim_bridge.clock import AutopilotClock, SimClock
    from sim_bridge.process import stop_process
    from asv_autonomy.node.app import Node
    from asv_autonomy.node.mavlink_commander import create
    from asv_autonomy.interfaces.zenoh_util import free_port, loopback_config, open_session

    if args.autopilot:
        mport = None
        mav_url = args.autopilot
        if args.telemetry is None:
            kind, host, port = mav_url.split(":")
            args.telemetry = f"{kind}:{host}:{int(port) + 2}"
    else:
        mport = free_port()
        mav_url = f"tcp:127.0.0.1:{mport}"
    # a fresh operator key for this run only: the node's keyring and what signs the monitor's commands
    tmpdir = tempfile.TemporaryDirectory(prefix="asv-demo-")
    operator_key = _new_operator_key(Path(tmpdir.name))
    cfg = _node_config(args, sc, zport, mav_url, keys_file=operator_key)
    # Mission segments must keep clear of land, and of the targets at the times the
    # plan passes (from the snapshot the plan was made from); land only as a fallback.
    land_only = chart_segment_checker(sc.chart, sc.limits.land_clearance_m)
    vehicle = create(cfg.mavlink, sc.datum, segment_ok=land_only)
    try:
        node = Node(cfg, scenario=sc, vehicle=vehicle)
    except Exception:
        vehicle.close()
        tmpdir.cleanup()
        raise

    # (the node installs the plan-specific segment check on the vehicle itself)
    # Plan once before the clock starts: compiling the planner kernels on a cold
    # cache takes wall seconds that would otherwise be simulated minutes at --speedup.
    t0 = time.monotonic()
    try:
        node.core.planner(sc.snapshot(0.0), "warm-up", 0)
    except Exception as exc:       # the real run reports planning problems itself
        log.info("demo: warm-up plan failed: %s", exc)
    log.info("demo: planner warm-up %.1f s", time.monotonic() - t0)
    epoch = time.time()
    if mport is None:
        # an external autopilot's clock is the time base (sim_bridge.clock.AutopilotClock); the
        # commander's link sees the same clock and EKF state the simulator's traffic starts on
        clock = AutopilotClock(rate=float(args.speedup), lead_s=float(args.ekf_delay_s))
        vehicle.link.subscribe(clock.observe)
        epoch = None
    else:
        clock = SimClock(epoch, float(args.speedup))
    scene_now_s = lambda: clock.now_s() or 0.0
    t_wall0 = time.monotonic()
    node_log = capture_log(args.node_log, scene_now_s) if getattr(args, "node_log", None) else None
    # a node stall's thread stacks (publish.stall_report_s) beside the node's log
    stacks = open(stacks_path(args.node_log), "w") if node_log is not None else None
    node.stall_dump = stacks
    sim = monitor = msession = web = recorder = None
    result: dict = {}
    with tmpdir as td:
        tmp = Path(td)
        try:
            node.start()
            sim, _, report_path = _start_sim(args, tmp, zport, mport, epoch, sc.goal.radius_m)
            msession = open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{zport}"]))
            monitor = Monitor(msession, args.vessel_id, sc.datum, sc.goal)
            if not args.no_monitor:
                web = _start_web_monitor(msession, args, sc, epoch, operator_key)
                if web is not None:
                    out.write(f"monitor: {web.url}\n")
            out.write(f"operator key: {operator_key} (this run only), e.g. asv-autonomy command hold --key "
                      f"{operator_key} --connect tcp/127.0.0.1:{zport} --vessel-id {args.vessel_id}\n")
            if getattr(args, "record", None) and web is None:
                from asv_autonomy.monitor.record import start_recorder

                recorder = start_recorder(None, args.record, [args.vessel_id], session=msession,
                                          meta=_record_meta(args, epoch))
            if getattr(args, "record", None):
                out.write(f"recording to {args.record}\n")
            tty = hasattr(out, "isatty") and out.isatty() and not args.headless
            next_line = next_wait_line = 0.0
            arrived_at = departure = None      # (departure: scene time engaged, the plan's duration then)
            sitl_speed_set = False
            while True:
                t = clock.now_s()
                if t is not None and sitl is not None and not sitl_speed_set:
                    sitl_speed_set = _set_sitl_speedup(vehicle, float(args.speedup))
                if t is None:       # the external autopilot is not ready to sail yet (SITL: its EKF)
                    if sitl is not None and not sitl.alive():
                        raise RuntimeError(f"SITL exited early:\n{sitl.log_tail()}")
                    if sim.poll() is not None:
                        raise RuntimeError("the simulator exited early")
                    if time.monotonic() - t_wall0 > max(120.0, 3.0 * 60.0 / float(args.speedup)):
                        raise RuntimeError("the autopilot's EKF did not become ready (no EKF_STATUS_REPORT "
                                           "with an absolute position)")
                    if time.monotonic() >= next_wait_line:
                        out.write("waiting for the autopilot's EKF (ArduPilot SITL: about 40 s simulated)\n")
                        out.flush()
                        next_wait_line = time.monotonic() + 5.0
                    time.sleep(0.1)
                    continue
                state = node.replanner.state
                if state == "goal_reached" and arrived_at is None:
                    arrived_at = t
                if arrived_at is not None and t - arrived_at > 3.0:     # let it come to rest
                    break
                if departure is None:
                    departure = _departure(node, vehicle, t)
                if t > args.timeout_s:
                    log.warning("demo: timeout after %.0f s simulated", t)
                    break
                if sim.poll() is not None:
                    raise RuntimeError("the simulator exited early")
                if monitor is not None and t >= next_line:
                    line = monitor.line(t)
                    if tty:
                        width = max(20, shutil.get_terminal_size((120, 24)).columns - 1)
                        out.write("\r" + line[:width].ljust(width))
                    else:
                        out.write(line + "\n")
                    out.flush()
                    next_line = t + (0.5 if tty else 5.0)
                time.sleep(0.05)
            if tty:
                out.write("\n")
            vstatus = vehicle.status()
            nstatus = node.status_msg()
            replans = dict(node.replanner.replans)
            pstats = node.replanner.planner_stats()
            stalls = node.stalls
            mon_min = dict(monitor.min_target_m) if monitor is not None else {}
        finally:
            for closable, what in ((web, "web monitor"), (recorder, "recorder")):
                if closable is not None:
                    try:
                        closable.close()
                    except Exception:
                        log.exception("%s close failed", what)
            if monitor is not None:
                monitor.close()
            if msession is not None:
                msession.close()
            node.stop()           # first, so the commander does not report the simulator leaving
            if sim is not None:
                stop_process(sim)
            if node_log is not None:
                node_log.close()
            if stacks is not None:
                stacks.close()
        truth = json.loads(report_path.read_text()) if report_path.exists() else {}
    result = {
        "scenario": sc.name, "speedup": float(args.speedup), "wall_time_s": round(time.monotonic() - t_wall0, 2),
        **truth_fields(truth, sc),
        "wall_clock_steps": truth.get("wall_clock_steps"),
        # from engaging the autopilot to the node's goal_reached, against the plan set off on
        "sailed_s": None if departure is None or arrived_at is None else round(arrived_at - departure[0], 2),
        "planned_s": None if departure is None else round(departure[1], 2),
        "stops": truth.get("stops"),
        "replans": sum(replans.values()), "replans_by_trigger": replans,
        "command": vstatus.get("command"), "mode_changes": vstatus.get("mode_changes"),
        "vehicle_holds": vstatus.get("holds"), "setpoints": vstatus.get("setpoints"),
        "plans_followed": vstatus.get("plans_followed"),
        "rejected": dict(nstatus.rejected), "received": dict(nstatus.received), "clocks": nstatus.clocks,
        "uploads": vstatus.get("uploads"), "upload_failures": vstatus.get("upload_failures"),
        "uploads_skipped": vstatus.get("uploads_skipped"),
        # the commander's join check (mavlink.join): slowed onto a leg / held, the boat unable to join
        "join_slow": vstatus.get("join_slow"), "join_holds": vstatus.get("join_holds"),
        "planner": pstats, "node_stalls": stalls,
        "check_disagreements": dict(node.core.check_disagreements), "monitor_min_distance_target_m": {k: round(v, 3) for k, v in mon_min.items()},
        "autopilot": truth.get("autopilot"), "traffic": truth.get("traffic"),
    }
    return result


def truth_fields(truth: dict, sc) -> dict:
    """The report's ground-truth fields from the simulator's truth report (sim_bridge.truth)."""
    return {
        "arrived": bool(truth.get("arrived")), "arrival_time_s": truth.get("arrival_time_s"),
        "path_length_m": truth.get("path_length_m"),
        "min_distance_target_m": truth.get("min_distance_target_m", {}),
        "min_hull_margin_m": truth.get("min_hull_margin_m", {}),
        "min_distance_land_m": truth.get("min_distance_land_m"), "min_clearance_m": truth.get("min_clearance_m"),
        "encounters": truth.get("encounters", []), "collisions": truth.get("collisions"),
        "groundings": truth.get("groundings"), "safety_radius_m": sc.limits.safety_radius_m,
    }


def _set_sitl_speedup(vehicle, speedup: float) -> bool:
    """SIM_SPEEDUP to the run's speed-up (SITL booted faster).  True once sent."""
    from asv_autonomy.mavlink.dialect import mavlink2
    from asv_autonomy.mavlink.link import LinkDown
    try:
        ts, tc = vehicle.link.targets()
        vehicle.link.send(vehicle.link.mav.param_set_encode(ts, tc, b"SIM_SPEEDUP", float(speedup),
                                                            mavlink2.MAV_PARAM_TYPE_REAL32))
    except LinkDown:
        return False
    log.info("demo: SITL ready; SIM_SPEEDUP %g for the run", speedup)
    return True


def _departure(node, vehicle, t: float) -> tuple[float, float] | None:
    """Once the boat is engaged on a plan to the goal: (scene time, how long that plan takes from now)."""
    served = node.replanner.served
    st = vehicle.status()
    if served is None or st.get("mode") not in ("GUIDED", "AUTO") or not st.get("armed"):
        return None
    tr = served.plan.trajectory
    if len(tr) == 0 or "escape" in served.plan.fallbacks:
        return None
    return t, max(0.0, float(tr.t_s[-1]) - node.clock.now_s())


def _count(x) -> str:
    return "-" if x is None else str(x)


def format_report(r: dict) -> str:
    f = lambda x, u="": "-" if x is None else (f"{x:.1f}{u}" if isinstance(x, (int, float)) else str(x))
    lines = [
        (f"== demo report: {r['scenario']} (lock-step, planner latency {r.get('latency_model')}, "
         f"wall {r['wall_time_s']:.1f} s for {r.get('sim_time_s', 0):.0f} s simulated) ==" if r.get("lockstep") else
         f"== demo report: {r['scenario']} (speedup {r['speedup']:g}, wall {r['wall_time_s']:.1f} s) =="),
        f"arrived:              {'yes' if r['arrived'] else 'NO'}" + (f" after {f(r['arrival_time_s'], ' s')}" if r['arrived'] else "")
        + (f"; {f(r['sailed_s'], ' s')} from engaging, the plan it set off on took {f(r['planned_s'], ' s')}"
           if r.get("sailed_s") else ""),
        f"stops under way:      {len(r.get('stops') or [])}" + (f" {r['stops']}" if r.get("stops") else ""),
        f"path length:          {f(r['path_length_m'], ' m')}",
        f"min distance to land: {f(r['min_distance_land_m'], ' m')} (non-navigable water: {f(r['min_clearance_m'], ' m')})",
    ]
    for k, v in sorted((r.get("min_distance_target_m") or {}).items()):
        lines.append(f"min distance {k}: {f(v, ' m')} centre to centre, hull margin "
                     f"{f((r.get('min_hull_margin_m') or {}).get(k), ' m')} (safety radius {r['safety_radius_m']:g} m)")
    for e in r.get("encounters") or []:
        lines.append(f"encounter {e['target']}: CPA {f(e['cpa_m'], ' m')} at t={f(e['cpa_time_s'], ' s')}")
    pl = r.get("planner") or {}
    lines += [
        f"replans:              {r['replans']} {r.get('replans_by_trigger') or ''}",
        f"HOLD commands:        {pl.get('holds', '-')}   plans slowed for traffic: {pl.get('slow_plans', '-')}   "
        f"adopted late: {pl.get('late_plans', '-')}   discarded: {pl.get('discarded', '-')}   "
        f"followed plan invalid while planning: {pl.get('invalid_while_planning', '-')}",
        "plans found only by relaxing a rule (or escapes): " + (", ".join(f"{k} {v}" for k, v in (pl.get("fallback_plans") or {}).items())
                                                   or "none"),
    ] + ([
        f"mission uploads:      {r.get('uploads')} (failures {r.get('upload_failures')}, "
        f"{r.get('uploads_skipped')} plans matched the mission on board; joined slowly "
        f"{_count(r.get('join_slow'))}, held unable to join {_count(r.get('join_holds'))})",
    ] if r.get("command") == "mission" else []) + [
        f"autopilot:            {r.get('command') or '-'}: {_count(r.get('mode_changes'))} mode changes, "
        f"{_count(r.get('vehicle_holds'))} HOLD" + (f", {r['plans_followed']} plans followed with {r['setpoints']} "
                                                    "setpoints" if r.get("command") == "guided" else ""),
        f"messages rejected:    {sum((r.get('rejected') or {}).values())} of "
        f"{sum((r.get('received') or {}).values()) + sum((r.get('rejected') or {}).values())}"
        + (f" {r['rejected']}" if r.get("rejected") else ""),
        f"collisions:           {r.get('collisions')}   groundings: {r.get('groundings')}",
    ]
    return "\n".join(lines)


def main(args) -> int:
    from asv_autonomy.scenario import ScenarioError
    try:
        r = run_demo(args)
    except (ScenarioError, ValueError, RuntimeError, OSError) as exc:
        log.error("demo: %s", exc)
        return 2
    sys.stdout.write(format_report(r) + "\n")     # CLI output
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(r, indent=2) + "\n")
    ok = r["arrived"] and r.get("collisions") == 0
    return 0 if ok else 1

"""`asv-autonomy sim [SCENARIO]`: the SITL-style boat autopilot (MAVLink 2 on
tcp 127.0.0.1:PORT), the scenario's traffic on Zenoh, and the telemetry bridge.

    asv-autonomy sim harbour --port 5760 --zenoh-connect tcp/127.0.0.1:7447
    asv-autonomy sim harbour --autopilot tcp:127.0.0.1:5760     # traffic + bridge for ArduPilot SITL

``--speedup K`` runs K times faster than real time; ``--clock-epoch T`` shares the
simulated clock with other processes (sim time = (now - T) * K).
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import logging
import os
import signal
import threading
import time

log = logging.getLogger(__name__)


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected EAST,NORTH in m/s, got {text!r}") from None
    return a, b


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default="harbour", help="shipped scene name or scenario TOML (default harbour)")
    parser.add_argument("--vessel-id", default="asv1")
    parser.add_argument("--port", type=int, action="append", default=None,
                        help="autopilot MAVLink TCP port on 127.0.0.1 (repeatable; default 5760; 0 = any free)")
    parser.add_argument("--udp-port", type=int, action="append", default=None,
                        help="also serve MAVLink over UDP on 127.0.0.1:PORT (repeatable; clients use udpout:)")
    parser.add_argument("--autopilot", default=None, metavar="URL",
                        help="do not simulate the autopilot; bridge telemetry from this one (e.g. ArduPilot SITL tcp:127.0.0.1:5762)")
    parser.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per real second")
    parser.add_argument("--clock-epoch", type=float, default=None, help="UTC start of the shared simulated clock (default: now)")
    parser.add_argument("--duration-s", type=float, default=0.0, help="stop after this much simulated time (0: run until signalled)")
    parser.add_argument("--ekf-delay-s", type=float, default=5.0,
                        help="simulated seconds until the EKF is ready and arming is allowed (ArduPilot SITL: ~40)")
    parser.add_argument("--wp-speed", type=float, default=None, help="WP_SPEED m/s (default: the scenario's cruise speed)")
    parser.add_argument("--wp-radius", type=float, default=3.0, help="WP_RADIUS m")
    parser.add_argument("--current", type=_pair, default=(0.0, 0.0), metavar="E,N", help="water current m/s")
    parser.add_argument("--wind-drift", type=_pair, default=(0.0, 0.0), metavar="E,N", help="leeway from wind m/s")
    parser.add_argument("--signing-key", default=None, metavar="FILE", help="MAVLink 2 signing key file")
    parser.add_argument("--ignore-setpoints", action="store_true",
                        help="fault: the autopilot takes no GUIDED setpoints (how the node notices a vehicle "
                             "that does not follow its plans)")
    parser.add_argument("--zenoh-connect", action="append", default=None, metavar="ENDPOINT",
                        help="zenoh endpoint to connect to (default tcp/127.0.0.1:7447, the node)")
    parser.add_argument("--zenoh-listen", action="append", default=None, metavar="ENDPOINT")
    parser.add_argument("--zenoh-mode", default="client", choices=("client", "peer"))
    parser.add_argument("--zenoh-wait-s", type=float, default=10.0,
                        help="client mode: keep trying to reach the hub (the node) this long at start")
    parser.add_argument("--no-zenoh", action="store_true", help="autopilot only (no traffic, no bridge)")
    parser.add_argument("--no-traffic", action="store_true")
    parser.add_argument("--no-bridge", action="store_true")
    parser.add_argument("--no-nmea", action="store_true", help="do not publish raw !AIVDM sentences")
    parser.add_argument("--no-radar", action="store_true")
    parser.add_argument("--ais-period-s", type=float, default=2.0)
    parser.add_argument("--radar-period-s", type=float, default=1.0)
    parser.add_argument("--radar-range-m", type=float, default=1000.0)
    parser.add_argument("--radar-noise-m", type=float, default=1.0)
    parser.add_argument("--radar-dropout", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ready-file", default=None, help="write {ports, clock} JSON here once listening")
    parser.add_argument("--report-out", default=None, help="write the ground-truth outcome JSON here at exit")
    parser.add_argument("--exit-with-parent", action="store_true",
                        help="stop when the process that started us goes away (used by the demo)")


def build(args):
    from asv_autonomy.mavlink.signing import load_key
    from asv_autonomy.interfaces.zenoh_util import loopback_config
    from asv_autonomy.scenario import load_scenario

    from sim_bridge.autopilot import AutopilotConfig
    from sim_bridge.clock import SimClock
    from sim_bridge.runner import SimOptions, SimRunner, vessel_params_for
    from sim_bridge.traffic import SensorConfig

    if not args.speedup > 0:
        raise ValueError("--speedup must be > 0")
    sc = load_scenario(args.scenario)
    clock = SimClock(args.clock_epoch if args.clock_epoch is not None else time.time(), args.speedup)
    zen = None
    if not args.no_zenoh:
        zen = loopback_config(args.zenoh_mode, listen=args.zenoh_listen or [],
                              connect=args.zenoh_connect if args.zenoh_connect is not None else ["tcp/127.0.0.1:7447"],
                              lease_ms=2000,
                              extra={"connect/timeout_ms": int(max(0.0, args.zenoh_wait_s) * 1000)}
                              if args.zenoh_mode == "client" else None)
    sensors = SensorConfig(ais_period_s=args.ais_period_s, nmea=not args.no_nmea, radar=not args.no_radar,
                           radar_period_s=args.radar_period_s, radar_range_m=args.radar_range_m,
                           radar_position_sigma_m=args.radar_noise_m, radar_dropout=args.radar_dropout)
    ap = AutopilotConfig(wp_speed_mps=args.wp_speed or sc.limits.cruise_speed_mps, wp_radius_m=args.wp_radius,
                         ekf_delay_s=args.ekf_delay_s, ignore_setpoints=args.ignore_setpoints)
    opts = SimOptions(vessel_id=args.vessel_id, ports=tuple(args.port or [5760]), udp_ports=tuple(args.udp_port or []),
                      autopilot_url=args.autopilot,
                      zenoh=zen, traffic=not args.no_traffic, bridge=not args.no_bridge, sensors=sensors,
                      autopilot=ap, vessel=vessel_params_for(sc.limits, args.current, args.wind_drift),
                      signing_key=load_key(args.signing_key) if args.signing_key else None, seed=args.seed)
    return SimRunner(sc, clock, opts)


def main(args) -> int:
    from asv_autonomy.scenario import ScenarioError
    try:
        runner = build(args)
    except (ScenarioError, ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    stop = threading.Event()
    # stop_process sends SIGUSR1 to a simulator that did not end on SIGTERM: every thread's stack to the log
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        runner.start()
    except Exception as exc:     # OSError (port in use) or zenoh.ZError (hub unreachable)
        log.error("cannot start the simulator: %s", str(exc).split(" at /")[0])
        if "connect" in str(exc).lower() and args.zenoh_mode == "client":
            log.error("is the node running (asv-autonomy run)?  Or use --zenoh-mode peer --zenoh-listen ENDPOINT, "
                      "or --no-zenoh for the autopilot alone")
        runner.stop()
        return 2
    try:
        if args.ready_file:
            tmp = args.ready_file + ".tmp"
            with open(tmp, "w") as f:
                json.dump({"ports": runner.ports, "udp_ports": runner.udp_ports, "clock_epoch": runner.clock.epoch_utc_s,
                           "speedup": runner.clock.speedup, "pid": os.getpid()}, f)
            os.replace(tmp, args.ready_file)
        log.warning("sim up: autopilot %s, speedup %g", runner.ports or args.autopilot, args.speedup)
        parent = os.getppid()
        while not stop.wait(0.1):
            if args.duration_s > 0 and (runner.clock.now_s() or 0.0) >= args.duration_s:
                break
            if args.exit_with_parent and os.getppid() != parent:
                log.warning("sim: parent process gone, stopping")
                break
    finally:
        if args.report_out:
            try:
                runner.write_report(args.report_out)
            except Exception:      # the run's ground truth: say loudly why it is missing
                log.exception("cannot write the report %s", args.report_out)
        runner.stop()
    return 0

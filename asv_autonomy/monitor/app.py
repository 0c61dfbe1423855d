"""`asv-autonomy monitor`: serve the live web monitor (or replay a recording into it)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vessel", action="append", metavar="ID", dest="vessels",
                   help="vessel id to show (repeat for several; default: every vessel seen)")
    p.add_argument("--scenario", metavar="NAME|FILE",
                   help="scenario for the chart (land, shallow water) and datum, e.g. harbour")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to (repeatable; default tcp/127.0.0.1:7447, the node)")
    p.add_argument("--mode", choices=("client", "peer"), default="client", help="Zenoh mode (default client)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="Zenoh endpoint to listen on (peer mode)")
    p.add_argument("--host", default="127.0.0.1", help="HTTP address, loopback only (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP port (default {DEFAULT_PORT}; 0 = any free)")
    p.add_argument("--record", metavar="FILE", help="also record every sample to FILE (JSON lines; .gz compresses)")
    p.add_argument("--replay", metavar="FILE", help="no Zenoh: replay a recording into the monitor")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed factor (default 1)")
    p.add_argument("--loop", action="store_true", help="replay in a loop")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--zenoh-config", metavar="FILE",
                   help="Zenoh client config (JSON5) instead of --connect/--mode/--listen, e.g. mutual TLS with the "
                        "asv-monitor or asv-operator certificate (deploy/etc/asv-autonomy/zenoh-client-operator.json5)")
    p.add_argument("--operator-key", metavar="FILE",
                   help="operator key (KEY_ID HEX, 0600; asv-autonomy command new-key): the page may then set a "
                        "goal or a route, hold and resume, each request signed with it. Without it the monitor is "
                        "read-only")
    p.add_argument("--key-id", metavar="ID", help="which key of --operator-key (default: its first)")
    g = p.add_argument_group("alarms (CPA/TCPA limits as on an ECDIS)")
    g.add_argument("--cpa-m", type=float, metavar="M",
                   help="a target whose closest approach is nearer than M metres within --tcpa-s is dangerous "
                        "(default: each target's safety domain, its hull radius + the own ship's safety radius)")
    g.add_argument("--tcpa-s", type=float, default=360.0, metavar="S",
                   help="only approaches within S seconds count (default 360: 6 minutes)")
    g.add_argument("--cpa-warn-factor", type=float, default=2.0, metavar="K",
                   help="a target nearer than K times the CPA limit is a close target, a warning (default 2)")
    g = p.add_argument_group("the link to the browser (a shore link over 4G or a radio modem)")
    g.add_argument("--link", choices=("lan", "default", "radio"), default="default",
                   help="what each page is sent how often: lan (5 Hz picture, full risk map), default (2 Hz, "
                        "risk map every 4 s, about 2 kB/s in the open_water demo), radio (1 Hz, risk map every "
                        "20 s at 2500 cells, 2 kB/s budget); a page may ask for another with ?link=NAME")
    g.add_argument("--link-budget-kBps", type=float, metavar="KB",
                   help="a byte budget per page in kB/s (after compression): the risk map, plans and status wait, "
                        "the picture and its alarms do not")
    p.epilog = ("examples:\n  asv-autonomy monitor --vessel asv1 --scenario harbour\n"
                "  asv-autonomy monitor --vessel asv1 --scenario harbour --cpa-m 50 --tcpa-s 180 --link radio\n"
                "  asv-autonomy monitor --replay out/run.jsonl.gz --scenario harbour --speed 4\n"
                "  asv-autonomy monitor --vessel asv1 --scenario harbour --operator-key ~/.asv/operator.key \\\n"
                "      --zenoh-config /etc/asv-autonomy/zenoh-client-operator.json5\n")
    p.formatter_class = argparse.RawDescriptionHelpFormatter


def zenoh_inserts(args) -> dict:
    inserts = {"mode": args.mode,
               "connect/endpoints": list(args.connect or ["tcp/127.0.0.1:7447"]),
               "listen/endpoints": list(args.listen or []),
               "scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
    return inserts


def main(args) -> int:
    from asv_autonomy.monitor import start_monitor
    from asv_autonomy.interfaces.command_auth import KeyFileError
    from asv_autonomy.scenario import ScenarioError

    if args.record and args.replay:
        sys.stderr.write("monitor: --record and --replay exclude each other\n")
        return 2
    from asv_autonomy.monitor.alarms import AlarmLimits
    from asv_autonomy.monitor.link import profile
    try:
        limits = AlarmLimits(cpa_m=args.cpa_m, tcpa_s=args.tcpa_s, warn_factor=args.cpa_warn_factor)
        link = profile(args.link, budget_Bps=None if args.link_budget_kBps is None else 1000.0 * args.link_budget_kBps)
        if args.replay:
            zconf = None
        elif args.zenoh_config:
            import zenoh
            zconf = zenoh.Config.from_file(args.zenoh_config)
        else:
            zconf = zenoh_inserts(args)
        handle = start_monitor(zconf, args.vessels, args.host, args.port,
                               args.scenario, record_path=args.record, replay_path=args.replay,
                               replay_speed=args.speed, replay_loop=args.loop, operator_key=args.operator_key,
                               operator_key_id=args.key_id, link=link, limits=limits)
    except (ScenarioError, KeyFileError, ValueError, OSError) as exc:
        sys.stderr.write(f"monitor: {exc}\n")
        return 2
    except Exception as exc:    # zenoh.ZError: e.g. nothing listening on the --connect endpoint
        sys.stderr.write(f"monitor: cannot open the Zenoh session: {exc}\n")
        return 2
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    old = signal.signal(signal.SIGTERM, on_signal)
    try:
        sys.stdout.write(f"monitor: {handle.url}\n")
        if handle.server.commander is not None:
            sys.stdout.write(f"operator commands on (goal, route, hold, resume), signed with key "
                             f"{handle.server.commander.key_id}\n")
        sys.stdout.flush()
        # short waits, so Ctrl-C (KeyboardInterrupt) is handled promptly
        end = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set() and (end is None or time.monotonic() < end):
            stop.wait(0.5 if end is None else max(0.0, min(0.5, end - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        handle.close()
    return 0

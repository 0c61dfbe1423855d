"""`asv-autonomy` command line.

Each sub-command lives in its own module, imported only when used, so that
``asv-autonomy --help`` is instant and pgmpy/zenoh are loaded only where needed.
A module provides ``configure_parser(parser)`` and ``main(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys
import threading

# name -> (module, one-line help): the product's own commands, what a boat runs.  The
# `asv-autonomy` program (asv_autonomy_tools.cli) adds the tools: demo, plan, sim, plot, bench.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("asv_autonomy.node.app", "run the online autonomy node (Zenoh in/out, MAVLink out)"),
    "monitor": ("asv_autonomy.monitor.app", "serve the live web monitor for one or more vessels"),
    "command": ("asv_autonomy.node.command_cli", "an operator's signed goal / route / hold / resume request to a node"),
    "bridge": ("asv_autonomy.feeds.bridge", "sensor feeds onto the node's keys: nmea (AIS receivers, ARPA radar; UDP, TCP, serial, file)"),
    "service": ("asv_autonomy.service", "systemd entry points on a boat: node | router | bridge (deploy/README.md)"),
}

EPILOG = """\
examples:
  asv-autonomy plan harbour --alpha 0.5 --seed 1 --out out/harbour
  asv-autonomy bench paper --trials 50 --out out/paper
  asv-autonomy demo harbour --speedup 4
  asv-autonomy <command> --help     more on one command
"""


def build_parser(only: str | None = None, commands: dict | None = None) -> argparse.ArgumentParser:
    commands = COMMANDS if commands is None else commands
    parser = argparse.ArgumentParser(
        prog="asv-autonomy",
        description="Risk-aware obstacle avoidance for autonomous surface vessels (BBN risk map + RA-RRT*).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in commands.items():
        p = sub.add_parser(name, help=help_text, description=help_text,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(_module=module_name)
        if only == name:
            importlib.import_module(module_name).configure_parser(p)
    return parser


def main(argv: list[str] | None = None, commands: dict | None = None) -> int:
    commands = COMMANDS if commands is None else commands
    argv = list(sys.argv[1:] if argv is None else argv)
    # Find the sub-command first so only its module is imported.
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only=chosen if chosen in commands else None, commands=commands)
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not args.command:
        parser.print_help()
        return 2
    module = importlib.import_module(args._module)
    restore = _stop_like_ctrl_c()
    try:
        return int(module.main(args) or 0)
    except KeyboardInterrupt:
        return 130
    finally:
        restore()


def _interrupt(signum, frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _stop_like_ctrl_c():
    """SIGTERM (kill, timeout, systemd) and SIGINT stop a command like Ctrl-C: its ``finally``
    blocks stop the simulator and close the Zenoh sessions.  SIGINT too, because a shell starts a
    background job with SIGINT ignored and Python keeps it so: ``kill -INT`` would do nothing.
    Commands with their own handlers (``run``, the services) install them over these."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    old = {s: signal.signal(s, _interrupt) for s in (signal.SIGTERM, signal.SIGINT)}
    return lambda: [signal.signal(s, h) for s, h in old.items()]


if __name__ == "__main__":
    sys.exit(main())

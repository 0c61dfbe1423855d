"""`asv-autonomy command`: an operator's signed goal, route, clear, hold and resume requests.

    asv-autonomy command new-key --key-id op-laptop-1 --out ~/.asv/operator.key
    asv-autonomy command goal 63.4410 10.4021 --key ~/.asv/operator.key
    asv-autonomy command route 63.4410,10.4021 63.4420,10.4040 --radius 5 --key FILE
    asv-autonomy command hold --reason "swimmer ahead" --key FILE
    asv-autonomy command resume --key FILE

Each request is signed (HMAC-SHA256, a fresh nonce, valid ``--validity-s`` seconds; see
interfaces/commands.md) and sent as a Zenoh query; the node's reply is printed and the exit
status is 0 only when it was accepted.  Add the key's line (``new-key`` prints it) to the
node's ``[command] keys_file``.  ``--zenoh-config FILE`` takes a JSON5 client config (mutual TLS
with the operator certificate, as deploy/etc/asv-autonomy/zenoh-client-operator.json5).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

log = logging.getLogger(__name__)

ACTIONS = ("goal", "route", "clear", "hold", "resume", "new-key")


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.description = __doc__.split("\n\n")[0]
    p.epilog = __doc__.split("\n\n", 1)[1]
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("action", choices=ACTIONS, help="what to ask the node (new-key: write a fresh operator key)")
    p.add_argument("points", nargs="*", help="goal: LAT LON; route: LAT,LON LAT,LON ... (WGS84 degrees)")
    p.add_argument("--key", help="operator key file (KEY_ID HEX, mode 0600)")
    p.add_argument("--key-id", help="which key of --key (default: its first); new-key: the id to give it")
    p.add_argument("--out", help="new-key: where to write the key (refuses an existing file)")
    p.add_argument("--vessel-id", default="asv1")
    p.add_argument("--connect", action="append", help="Zenoh endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--zenoh-config", help="Zenoh client config file (JSON5), e.g. with the operator's TLS certificate")
    p.add_argument("--radius", type=float, default=None, help="acceptance radius per waypoint, m")
    p.add_argument("--reason", default=None, help="hold: why (shown in the node's status)")
    p.add_argument("--id", default=None, help="request id (default: the action and the time)")
    p.add_argument("--validity-s", type=float, default=10.0, help="how long the signed request stays valid (default 10)")
    p.add_argument("--timeout-s", type=float, default=5.0, help="how long to wait for the node's reply")


def _points(args) -> list[tuple[float, float]]:
    if args.action == "goal":
        if len(args.points) != 2:
            raise ValueError("goal needs LAT LON")
        return [(float(args.points[0]), float(args.points[1]))]
    if not args.points:
        raise ValueError("route needs LAT,LON points")
    out = []
    for pt in args.points:
        lat, sep, lon = pt.partition(",")
        if not sep:
            raise ValueError(f"route point {pt!r}: expected LAT,LON")
        out.append((float(lat), float(lon)))
    return out


def make_request(action: str, vessel_id: str, now_utc_s: float, points=(), *, radius_m: float | None = None,
                 reason: str | None = None, request_id: str | None = None) -> tuple[str, object]:
    """(key expression, typed inner request) for one operator action (goal, route, clear, hold, resume)."""
    from asv_autonomy.interfaces import keys, wire
    rid = request_id or f"{action}-{int(now_utc_s * 1000)}"
    if action in ("hold", "resume"):
        return keys.hold_set(vessel_id), wire.HoldRequestMsg(vessel_id, now_utc_s, rid, action, reason)
    wps = () if action == "clear" else tuple(wire.Waypoint(a, b) for a, b in points)
    return keys.goal_set(vessel_id), wire.GoalRequestMsg(vessel_id, now_utc_s, rid, wps,
                                                         "clear" if action == "clear" else "set", radius_m)


def build_request(args, now_utc_s: float) -> tuple[str, object]:
    """(key expression, typed inner request) for the command line's action."""
    points = () if args.action in ("hold", "resume", "clear") else _points(args)
    return make_request(args.action, args.vessel_id, now_utc_s, points, radius_m=args.radius, reason=args.reason,
                        request_id=args.id)


def ask_node(session, key: str, payload: bytes, timeout_s: float):
    """Send a signed request as a query; the node's ``asv.goal_reply/v1``, or None without one in time."""
    from asv_autonomy.interfaces import wire
    for r in session.get(key, payload=payload, timeout=timeout_s):
        if r.ok is None:
            continue
        try:
            return wire.decode_goal_reply(r.ok.payload.to_bytes())
        except wire.WireError as exc:
            log.warning("unreadable reply on %s: %s", key, exc)
    return None


def main(args) -> int:
    from asv_autonomy.interfaces.command_auth import KeyFileError, load_operator_key, sign_message, write_new_keyring
    try:
        if args.action == "new-key":
            if not (args.key_id and args.out):
                raise ValueError("new-key needs --key-id and --out")
            try:
                ring = write_new_keyring(args.out, args.key_id)
            except FileExistsError:
                raise ValueError(f"{args.out} exists; refusing to replace a key (move it away first)") from None
            except OSError as exc:
                raise ValueError(f"{args.out}: {exc.strerror}") from None
            sys.stdout.write(f"wrote {args.out} (0600). Add this line to the node's [command] keys_file:\n"
                             f"{args.key_id} {ring[args.key_id].hex()}\n")
            return 0
        if not args.key:
            raise ValueError("--key FILE is required (asv-autonomy command new-key makes one)")
        key_id, secret = load_operator_key(args.key, args.key_id)
        now = time.time()
        key, msg = build_request(args, now)
        payload = sign_message(msg, key_id, secret, validity_s=args.validity_s, now_utc_s=now)
    except (KeyFileError, ValueError) as exc:
        sys.stderr.write(f"command: {exc}\n")
        return 2
    import zenoh
    from asv_autonomy.interfaces.zenoh_util import loopback_config, make_config
    try:
        if args.zenoh_config:
            conf = zenoh.Config.from_file(args.zenoh_config)
        else:
            conf = make_config(loopback_config("client", connect=args.connect or ["tcp/127.0.0.1:7447"]))
        session = zenoh.open(conf)
    except Exception as exc:      # zenoh.ZError: nothing listening, TLS refused
        sys.stderr.write(f"command: cannot open the Zenoh session: {exc}\n")
        return 2
    try:
        rep = ask_node(session, key, payload, args.timeout_s)
    finally:
        session.close()
    if rep is None:
        sys.stderr.write(f"command: no reply from {key} within {args.timeout_s:g} s (is the node up, and may this "
                         "identity query it?)\n")
        return 1
    sys.stdout.write(f"{'accepted' if rep.accepted else 'refused'}: {rep.goal_id}: {rep.reason}\n")
    return 0 if rep.accepted else 1

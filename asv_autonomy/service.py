"""`asv-autonomy service`: systemd entry points for the companion computer (deploy/README.md).

    asv-autonomy service node   --config /etc/asv-autonomy/node.toml
    asv-autonomy service router --config /etc/asv-autonomy/zenoh-router.json5
    asv-autonomy service bridge --config /etc/asv-autonomy/zenoh-client-telemetry.json5 --mavlink udpout:127.0.0.1:14552 --signing-key FILE
    asv-autonomy service nmea-bridge --config /etc/asv-autonomy/nmea-bridge.toml

Both speak the sd_notify protocol themselves (no python-systemd dependency):
READY=1 once up, STATUS=... lines, and WATCHDOG=1 every WatchdogSec/3 -- the node
only while its replanner and publisher threads are alive, so a wedged node is
restarted by systemd.  Without $NOTIFY_SOCKET (run by hand) notifications are
no-ops.

Before anything is opened the node's config is validated and every TLS file the
Zenoh section names must exist and be readable: a boat config that enables TLS but
lacks its certificates refuses to start (exit 2) instead of falling back or
retrying forever.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
import threading
from pathlib import Path

log = logging.getLogger("asv_autonomy.service")

# Zenoh 1.x TLS settings that name files (transport/link/tls/...).
TLS_FILE_KEYS = ("root_ca_certificate", "listen_certificate", "listen_private_key",
                 "connect_certificate", "connect_private_key")


# --------------------------------------------------------------------------- sd_notify
def sd_notify(state: str) -> bool:
    """Send one notification to systemd; False when not run under systemd."""
    addr = os.environ.get("NOTIFY_SOCKET")
    if not addr:
        return False
    if addr.startswith("@"):            # abstract namespace
        addr = "\0" + addr[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
            s.connect(addr)
            s.sendall(state.encode())
        return True
    except OSError as exc:
        log.warning("sd_notify failed: %s", exc)
        return False


def watchdog_period_s() -> float | None:
    """A third of WatchdogSec (systemd passes it as WATCHDOG_USEC), so two pings may be lost."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and int(pid) != os.getpid()):
        return None
    return max(0.1, int(usec) / 1e6 / 3.0)


def stop_on_signals() -> threading.Event:
    """An event set by SIGTERM (systemd stop) or SIGINT: each service's main loop waits on it."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    return stop


# --------------------------------------------------------------------------- TLS checks
def _endpoints(items: dict, which: str) -> list[str]:
    v = items.get(f"{which}/endpoints") or []
    if isinstance(v, dict):       # per-mode form {router: [...], peer: [...]}
        return [e for eps in v.values() for e in (eps or [])]
    return list(v)


def tls_problems(zenoh_items: dict) -> list[str]:
    """Missing/unreadable TLS files named in a Zenoh path->value dict (the node's
    ``zenoh_json5()``), and TLS endpoints without the files to serve them."""
    problems = []
    tls = {k.rsplit("/", 1)[-1]: v for k, v in zenoh_items.items() if k.startswith("transport/link/tls/")}
    eps = _endpoints(zenoh_items, "listen") + _endpoints(zenoh_items, "connect")
    uses_tls = any(str(e).startswith(("tls/", "quic/")) for e in eps) or bool(tls)
    if not uses_tls:
        return problems
    for key in TLS_FILE_KEYS:
        path = tls.get(key)
        if path is None:
            continue
        p = Path(str(path))
        if not p.is_file():
            problems.append(f"zenoh TLS {key}: {p} does not exist")
        elif not os.access(p, os.R_OK):
            problems.append(f"zenoh TLS {key}: {p} is not readable by uid {os.getuid()}")
    if any(str(e).startswith("tls/") for e in eps) and "root_ca_certificate" not in tls:
        problems.append("zenoh TLS endpoint configured but transport/link/tls/root_ca_certificate is not set")
    if tls.get("enable_mtls"):
        if any(str(e).startswith("tls/") for e in _endpoints(zenoh_items, "connect")):
            for key in ("connect_certificate", "connect_private_key"):
                if key not in tls:
                    problems.append(f"zenoh mutual TLS: transport/link/tls/{key} is not set")
        if any(str(e).startswith("tls/") for e in _endpoints(zenoh_items, "listen")):
            for key in ("listen_certificate", "listen_private_key"):
                if key not in tls:
                    problems.append(f"zenoh mutual TLS: transport/link/tls/{key} is not set")
    return problems


def zenoh_items(conf) -> dict:
    """The path -> value pairs :func:`tls_problems` needs, read back from a zenoh.Config."""
    import json
    items = {"mode": json.loads(conf.get_json("mode")),
             "listen/endpoints": json.loads(conf.get_json("listen/endpoints")),
             "connect/endpoints": json.loads(conf.get_json("connect/endpoints"))}
    for k, v in json.loads(conf.get_json("transport/link/tls")).items():
        if v is not None:
            items[f"transport/link/tls/{k}"] = v
    return items


# --------------------------------------------------------------------------- node
def run_node(args) -> int:
    from asv_autonomy.mavlink.signing import mavlink_key_problem
    from asv_autonomy.node.app import Node
    from asv_autonomy.node.config import ConfigError, load_config, validate_planner_section
    from asv_autonomy.scenario import ScenarioError
    try:
        cfg = load_config(args.config)
        validate_planner_section(cfg)
    except (ConfigError, ScenarioError, ValueError) as exc:
        log.error("%s", exc)
        return 2
    problems = tls_problems(cfg.zenoh_json5())
    key_problem = mavlink_key_problem(cfg.mavlink)
    if key_problem:
        problems.append(key_problem)
    if cfg.command.keys_file:
        from asv_autonomy.interfaces.command_auth import key_file_problem
        why = key_file_problem(cfg.command.keys_file)
        if why:
            problems.append(f"command.keys_file: {why}")
    if cfg.mavlink is not None and not cfg.mavlink.get("signing_key_file") and not args.allow_unsigned:
        problems.append("mavlink.signing_key_file is not set: MAVLink 2 signing is required on a boat "
                        "(--allow-unsigned to override, e.g. on a bench)")
    if problems:
        for p in problems:
            log.error("%s: %s", cfg.source, p)
        sd_notify("STATUS=refusing to start: " + problems[0][:200])
        return 2
    try:
        datum = None
        if cfg.datum.source == "ownship":
            from asv_autonomy.node.app import wait_for_ownship_datum
            sd_notify("STATUS=waiting for the first own-ship fix (datum.source = ownship)")
            datum = wait_for_ownship_datum(cfg)
        node = Node(cfg, datum=datum)
    except (ScenarioError, ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    except TimeoutError as exc:
        log.error("%s", exc)
        return 1
    stop = stop_on_signals()
    try:
        node.start()
    except Exception as exc:
        log.error("node failed to start: %s", exc)
        node.stop()
        return 1
    sd_notify(f"READY=1\nSTATUS=node {cfg.vessel_id} up")
    period = watchdog_period_s() or 1.0
    try:
        while not stop.wait(period):
            if node.healthy():
                sd_notify(f"WATCHDOG=1\nSTATUS=node {cfg.vessel_id}: {node.replanner.state}")
            else:
                log.error("a node thread died; withholding the watchdog so systemd restarts the node")
    finally:
        sd_notify("STOPPING=1")
        node.stop()
    return 0


# --------------------------------------------------------------------------- router
# what a peer may cost the router at most, before and after authentication (docs/decisions/001)
ROUTER_LIMITS = {
    "transport/link/rx/max_message_size": 1 << 20,
    "transport/unicast/max_sessions": 256,
    "transport/unicast/accept_pending": 1024,
    "transport/unicast/accept_timeout": 5000,
}
MAX_HANDSHAKE_TIMEOUT_MS = 5000
# sessions the accept guard never forwards into: the boat's own processes on the loopback listener
# (node, bridges, a local monitor) rejoin even when the network side has taken all it may
LOCAL_SESSION_RESERVE = 16


def endpoint_host(endpoint: str) -> tuple[str, str, str, dict]:
    """``proto/HOST:PORT#k=v;...`` -> (proto, host, port, params); IPv6 hosts in brackets."""
    ep, _, meta = str(endpoint).partition("#")
    proto, _, addr = ep.partition("/")
    host, _, port = addr.rpartition(":")
    params = dict(kv.partition("=")[::2] for kv in meta.split(";") if kv)
    return proto, host.strip("[]"), port, params


def explicit_address_problem(endpoint: str) -> str | None:
    """An endpoint must name one interface by IP address: not a wildcard (0.0.0.0, ::, "0", "")
    nor a host name (which may resolve to one)."""
    import ipaddress
    from asv_autonomy.interfaces.zenoh_util import is_wildcard_host
    _, host, port, _ = endpoint_host(endpoint)
    if is_wildcard_host(host):
        return f"endpoint {endpoint}: refusing a wildcard address; give an explicit interface"
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return f"endpoint {endpoint}: {host!r} is not an IP address; give an explicit interface address"
    if not port.isdigit():
        return f"endpoint {endpoint}: port {port!r} is not a number"
    return None


def pinned_certificate_problems(bundle_path: str, acl_names: set[str]) -> list[str]:
    """The router's client trust file must hold only pinned end-entity certificates (no CA: a CA
    could issue any identity), each for an identity the access control knows."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID
    try:
        certs = x509.load_pem_x509_certificates(Path(bundle_path).read_bytes())
    except (OSError, ValueError) as exc:
        return [f"{bundle_path}: cannot read the pinned client certificates: {exc}"]
    problems = []
    for c in certs:
        cns = [a.value for a in c.subject.get_attributes_for_oid(NameOID.COMMON_NAME)]
        cn = cns[0] if cns else ""
        try:
            is_ca = c.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        except x509.ExtensionNotFound:
            is_ca = False
        if is_ca:
            problems.append(f"{bundle_path}: {cn!r} is a CA certificate; the router pins client certificates, "
                            "it must not trust an issuer (asv-provision-keys.sh tls)")
        elif cn not in acl_names:
            problems.append(f"{bundle_path}: pinned certificate CN {cn!r} has no access-control subject; "
                            "revoke it (asv-provision-keys.sh revoke) or add the identity")
    return problems


def router_config_problems(items: dict, conf_json: dict | None = None) -> list[str]:
    """Why a router config must not start on a boat (empty: fine).  Checked before any socket
    opens.  ``conf_json``: the whole config as JSON (access control, limits)."""
    if items.get("mode") != "router":
        return ['mode must be "router"']
    problems = tls_problems(items)
    listen = _endpoints(items, "listen")
    if not listen:
        problems.append("no listen endpoint")
    for e in listen + _endpoints(items, "connect"):
        why = explicit_address_problem(e)
        if why:
            problems.append(why)
        proto, _, _, params = endpoint_host(e)
        if proto != "tls":
            problems.append(f"endpoint {e}: only tls/ endpoints (mutual TLS) are allowed on a boat router")
        elif int(params.get("tls_handshake_timeout_ms", 10_000) or 10_000) > MAX_HANDSHAKE_TIMEOUT_MS:
            problems.append(f"endpoint {e}: add #tls_handshake_timeout_ms=2000 (default 10 s lets stalled "
                            f"handshakes hold the listener; at most {MAX_HANDSHAKE_TIMEOUT_MS} ms)")
    conf_json = conf_json or {}
    tls = (((conf_json.get("transport") or {}).get("link") or {}).get("tls") or {})
    if not tls.get("enable_mtls"):
        problems.append("transport/link/tls/enable_mtls must be true: clients prove their identity")
    acl = conf_json.get("access_control") or {}
    if not acl.get("enabled") or acl.get("default_permission", "deny") != "deny":
        problems.append("access_control must be enabled with default_permission deny")
    for path, most in ROUTER_LIMITS.items():
        node = conf_json
        for part in path.split("/"):
            node = (node or {}).get(part) if isinstance(node, dict) else None
        if not isinstance(node, int) or node > most:
            problems.append(f"{path} is {node}; set it (at most {most}) so a peer cannot cost the router more")
    shm = ((conf_json.get("transport") or {}).get("shared_memory") or {})
    if shm.get("enabled", True):
        problems.append("transport/shared_memory/enabled must be false (a local peer's buffers would bypass "
                        "the message-size limit)")
    if tls.get("root_ca_certificate") and Path(str(tls["root_ca_certificate"])).is_file():
        names = {n for s in acl.get("subjects") or [] for n in s.get("cert_common_names") or []}
        problems += pinned_certificate_problems(str(tls["root_ca_certificate"]), names)
    return problems


def parse_guard(spec: str, router_listen: list[str]) -> tuple[tuple[str, int], tuple[str, int]]:
    """``LISTEN_IP:PORT=127.0.0.1:PORT``: the guard's network address and the router's loopback TLS
    listener it forwards to."""
    import ipaddress
    outside, sep, inside = spec.partition("=")
    if not sep:
        raise ValueError(f"--guard {spec!r}: expected LISTEN_IP:PORT=127.0.0.1:PORT")
    why = explicit_address_problem(f"tcp/{outside}")
    if why:
        raise ValueError(f"--guard {spec!r}: {why}")
    host, _, port = inside.rpartition(":")
    if not ipaddress.ip_address(host.strip("[]") or "0.0.0.0").is_loopback or not port.isdigit():
        raise ValueError(f"--guard {spec!r}: the target must be a loopback address and port")
    targets = {(h, p) for pr, h, p, _ in map(endpoint_host, router_listen) if pr == "tls"}
    if (host.strip("[]"), port) not in targets:
        raise ValueError(f"--guard {spec!r}: {inside} is not one of the router's tls listen endpoints")
    oh, _, op = outside.rpartition(":")
    return (oh.strip("[]"), int(op)), (host.strip("[]"), int(port))


def guard_limits(conf_json: dict):
    """The accept guard's limits for this router: it forwards at most max_sessions - LOCAL_SESSION_RESERVE."""
    from asv_autonomy.accept_guard import GuardLimits
    most = (((conf_json.get("transport") or {}).get("unicast") or {}).get("max_sessions")
            or ROUTER_LIMITS["transport/unicast/max_sessions"])
    return GuardLimits(max_forwarded=max(1, int(most) - LOCAL_SESSION_RESERVE))


def _load_router(path: str):
    import json
    import zenoh
    conf = zenoh.Config.from_file(path)
    whole = {k: json.loads(conf.get_json(k)) for k in ("transport", "access_control")}
    return conf, zenoh_items(conf), whole


def run_router(args) -> int:
    import zenoh
    from asv_autonomy.accept_guard import AcceptGuard

    def checked():
        try:
            conf, items, whole = _load_router(args.config)
        except Exception as exc:
            return None, [f"{exc}"], [], None
        problems = router_config_problems(items, whole)
        guards = []
        for spec in args.guard or []:
            try:
                guards.append(parse_guard(spec, _endpoints(items, "listen")))
            except ValueError as exc:
                problems.append(str(exc))
        limits = guard_limits(whole)
        if guards and limits.max_forwarded < 8:
            problems.append(f"transport/unicast/max_sessions leaves the accept guard {limits.max_forwarded} sessions "
                            f"after the {LOCAL_SESSION_RESERVE} kept for the boat's own processes; raise it")
        return conf, problems, guards, limits

    conf, problems, guards, limits = checked()
    if problems:
        for p in problems:
            log.error("%s: %s", args.config, p)
        sd_notify("STATUS=refusing to start: " + problems[0][:200])
        return 2
    stop = stop_on_signals()
    reload = threading.Event()
    signal.signal(signal.SIGHUP, lambda *a: reload.set())
    try:
        session = zenoh.open(conf)
    except Exception as exc:
        log.error("zenoh router failed to start: %s", exc)
        return 1
    fronts = []
    try:
        for outside, inside in guards:
            fronts.append(AcceptGuard(outside, inside, limits).start())
            log.info("accept guard on %s:%d -> %s:%d (forwards at most %d sessions)", *outside, *inside,
                     limits.max_forwarded)
        sd_notify(f"READY=1\nSTATUS=zenoh router {session.zid()} listening")
        period = watchdog_period_s() or 1.0
        while not stop.wait(period):
            sd_notify("WATCHDOG=1")
            if reload.is_set():
                # revocation at once: a new session with the file's pins; every link is re-admitted
                reload.clear()
                new_conf, problems, _, _ = checked()
                if problems:
                    for p in problems:
                        log.error("reload refused, keeping the running router: %s: %s", args.config, p)
                    continue
                sd_notify("RELOADING=1")
                session.close()
                session = zenoh.open(new_conf)
                log.info("router reloaded %s (pinned certificates re-read)", args.config)
                sd_notify("READY=1")
    finally:
        sd_notify("STOPPING=1")
        for f in fronts:
            f.close()
        session.close()
    return 0


# --------------------------------------------------------------------------- telemetry bridge
def run_bridge(args) -> int:
    """Own-ship state from the autopilot's MAVLink telemetry to Zenoh (asv_autonomy.feeds.telemetry),
    with the Zenoh session from a JSON5 file (TLS client certificate CN asv-telemetry)."""
    import zenoh
    from asv_autonomy.mavlink.link import MavlinkLink, parse_url
    from asv_autonomy.mavlink.signing import load_key, mavlink_key_problem
    from asv_autonomy.feeds.telemetry import BRIDGE_RATES_HZ, TelemetryBridge
    try:
        conf = zenoh.Config.from_file(args.config)
        parse_url(args.mavlink)
    except Exception as exc:
        log.error("%s", exc)
        return 2
    problems = tls_problems(zenoh_items(conf))
    if args.signing_key:
        kp = mavlink_key_problem({"signing_key_file": args.signing_key})
        if kp:
            problems.append(kp)
    elif not args.allow_unsigned:
        problems.append("--signing-key is required (MAVLink 2 signing; --allow-unsigned on a bench)")
    if problems:
        for p in problems:
            log.error("%s", p)
        return 2
    key = load_key(args.signing_key) if args.signing_key else None
    stop = stop_on_signals()
    try:
        session = zenoh.open(conf)
    except Exception as exc:
        log.error("zenoh session failed: %s", exc)
        return 1
    # a second companion component beside the node (191), on its own signing link id
    link = MavlinkLink(args.mavlink, source_component=192, signing_key=key, signing_link_id=2, name="bridge",
                       message_rates_hz=BRIDGE_RATES_HZ)
    try:
        link.start()
        bridge = TelemetryBridge(link, session, args.vessel_id)
        sd_notify(f"READY=1\nSTATUS=telemetry bridge {args.vessel_id} on {args.mavlink}")
        period = watchdog_period_s() or 1.0
        while not stop.wait(period):
            sd_notify(f"WATCHDOG=1\nSTATUS=published {bridge.published}, no fix {bridge.skipped_no_fix}")
    finally:
        sd_notify("STOPPING=1")
        link.close()
        session.close()
    return 0


# --------------------------------------------------------------------------- NMEA feed bridge
def run_nmea_bridge(args) -> int:
    """AIS receivers and ARPA radars onto Zenoh (asv_autonomy.feeds.bridge), from a bridge TOML;
    the watchdog is fed while every source thread lives (a dead one is a bug: systemd restarts)."""
    from asv_autonomy.feeds import bridge as br
    try:
        cfg = br.load_bridge_config(args.config)
        if not cfg.sources:
            raise br.SourceError(f"{args.config}: no [[source]]")
    except br.SourceError as exc:
        log.error("%s", exc)
        return 2
    problems = []
    if cfg.zenoh_config:
        import zenoh
        try:
            problems = tls_problems(zenoh_items(zenoh.Config.from_file(cfg.zenoh_config)))
        except Exception as exc:
            problems = [f"{cfg.zenoh_config}: {exc}"]
    if problems:
        for p in problems:
            log.error("%s", p)
        sd_notify("STATUS=refusing to start: " + problems[0][:200])
        return 2
    stop = stop_on_signals()
    period = watchdog_period_s() or 1.0
    last = [0.0]

    def on_status(st):
        import time
        now = time.monotonic()
        if now - last[0] >= period:
            last[0] = now
            errs = [s["last_error"] for s in st["sources"] if s["last_error"] and not s["connected"]]
            sd_notify(f"WATCHDOG=1\nSTATUS=feed {st['feed']}: {st['lines']} lines, {st['ais_forwarded']} AIS, "
                      f"{st['radar_reports']} radar" + (f"; {errs[0][:80]}" if errs else ""))
    try:
        br.run(cfg, stop, on_status=on_status, ready=lambda: sd_notify(f"READY=1\nSTATUS=feed {cfg.name} up"))
    except Exception as exc:
        log.error("nmea bridge failed: %s", exc)
        return 1
    finally:
        sd_notify("STOPPING=1")
    return 0


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.description = (__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1]
                     + "\n\nIt refuses (exit 2) configs that are unsafe on a boat: TLS named but its files "
                     "missing, MAVLink without a 0600 signing key, a router on a wildcard address.")
    p.add_argument("what", choices=("node", "router", "bridge", "nmea-bridge"),
                   help="node: the autonomy node; router: a Zenoh router (a Python session in router mode); "
                        "bridge: autopilot MAVLink telemetry -> Zenoh own-ship state; nmea-bridge: AIS "
                        "receivers and ARPA radars -> Zenoh (asv-autonomy bridge nmea)")
    p.add_argument("--config", required=True, help="node TOML, Zenoh JSON5 for router / bridge, bridge TOML for nmea-bridge")
    p.add_argument("--allow-unsigned", action="store_true", help="allow MAVLink without signing (bench only)")
    p.add_argument("--mavlink", default="udpout:127.0.0.1:14552", help="bridge: autopilot MAVLink url")
    p.add_argument("--signing-key", default=None, help="bridge: MAVLink 2 signing key file")
    p.add_argument("--vessel-id", default="asv1", help="bridge: vessel id (key chunk)")
    p.add_argument("--guard", action="append", metavar="LISTEN_IP:PORT=127.0.0.1:PORT",
                   help="router: an accept guard on the boat network in front of a loopback TLS listener "
                        "(asv_autonomy/accept_guard.py); repeatable")


def main(args) -> int:
    # journald adds the time; keep lines short and greppable
    logging.basicConfig(level=os.environ.get("ASV_LOG_LEVEL", "INFO"), stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s", force=True)
    return {"node": run_node, "router": run_router, "bridge": run_bridge,
            "nmea-bridge": run_nmea_bridge}[args.what](args)

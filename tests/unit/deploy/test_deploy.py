"""deploy/: systemd units verify, every config parses and validates, the service
entry points speak sd_notify and refuse unsafe configs, key provisioning."""

from __future__ import annotations

import configparser
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from repo_paths import REPO

ROOT = REPO
DEPLOY = ROOT / "deploy"
PROVISION = DEPLOY / "bin" / "asv-provision-keys.sh"
NODE_TOMLS = sorted(p for p in (DEPLOY / "etc" / "asv-autonomy").glob("*.toml") if p.name != "nmea-bridge.toml")
JSON5S = sorted(DEPLOY.rglob("*.json5"))
UNITS = sorted((DEPLOY / "systemd").glob("*.service"))
README = DEPLOY / "README.md"

from asv_autonomy import service as asv_service  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_deploy_tree_has_what_an_integrator_needs():
    names = {p.name for p in DEPLOY.rglob("*") if p.is_file()}
    for n in ("README.md", "asv-autonomy-node.service", "asv-zenoh-router.service", "asv-mavlink-router.service",
              "node.toml", "node-sitl.toml", "zenoh-router.json5", "zenoh-client-operator.json5", "asv-autonomy.env",
              "main-serial.conf", "main-udp.conf", "asv-provision-keys.sh", "asv-nmea-bridge.service", "nmea-bridge.toml"):
        assert n in names, n
    assert NODE_TOMLS and JSON5S and len(UNITS) == 5


# --------------------------------------------------------------------------- systemd
@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_units_pass_systemd_analyze_verify(tmp_path):
    # Install paths (/opt/asv-autonomy) do not exist here: point them at this checkout.
    repl = {"/opt/asv-autonomy/venv/bin/python": sys.executable,
            "/opt/asv-autonomy/venv/bin/asv-autonomy": str(Path(sys.executable).with_name("asv-autonomy")),
            "/opt/asv-autonomy/src": str(ROOT), "/usr/bin/mavlink-routerd": shutil.which("true") or "/bin/true"}
    if not Path(repl["/opt/asv-autonomy/venv/bin/asv-autonomy"]).exists():
        pytest.skip("asv-autonomy entry point not installed in this environment")
    for u in UNITS:
        text = u.read_text()
        for a, b in repl.items():
            text = text.replace(a, b)
        (tmp_path / u.name).write_text(text)
    env = {**os.environ, "SYSTEMD_UNIT_PATH": f"{tmp_path}:"}
    r = subprocess.run(["systemd-analyze", "verify", *sorted(str(p) for p in tmp_path.glob("*.service"))],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    ours = [ln for ln in r.stderr.splitlines() if ".service" in ln and "asv-" in ln]
    assert not ours, r.stderr


def _unit(path: Path) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    cp.optionxform = str
    cp.read_string(path.read_text())
    return cp


def test_node_unit_restarts_watchdogs_limits_and_logs_to_journald():
    u = _unit(DEPLOY / "systemd" / "asv-autonomy-node.service")
    s = u["Service"]
    assert s["Type"] == "notify" and s["Restart"] == "on-failure"
    assert int(s["WatchdogSec"]) > 0
    for k in ("MemoryMax", "CPUQuota", "TasksMax", "LimitNOFILE"):
        assert s.get(k), k
    assert s["StandardOutput"] == "journal" and s["StandardError"] == "journal"
    assert s["User"] != "root" and "dialout" in s["SupplementaryGroups"]
    assert "--check-config" in s["ExecStartPre"] and "asv-autonomy service node" in s["ExecStart"]
    assert "asv-zenoh-router.service" in u["Unit"]["Requires"]
    for name, what in (("asv-zenoh-router.service", "router"), ("asv-telemetry-bridge.service", "bridge")):
        r = _unit(DEPLOY / "systemd" / name)["Service"]
        assert r["Type"] == "notify" and f"asv-autonomy service {what}" in r["ExecStart"] and int(r["WatchdogSec"]) > 0
        assert r["Restart"] == "on-failure" and r["StandardError"] == "journal" and r.get("MemoryMax")
    # every variable the units use is defined in the env file
    env = dict(ln.split("=", 1) for ln in (DEPLOY / "etc/asv-autonomy/asv-autonomy.env").read_text().splitlines()
               if ln and not ln.startswith("#"))
    import re
    used = {v for unit in UNITS for v in re.findall(r"\$\{?(\w+)", unit.read_text())} - {"MAINPID"}
    assert used >= {"ASV_NODE_CONFIG", "ASV_ROUTER_CONFIG", "ASV_MAVLINK_KEY", "ASV_ROUTER_ARGS"}
    assert used <= set(env), used - set(env)
    assert env["ASV_MAVLINK_KEY"] == tomllib.loads((DEPLOY / "etc/asv-autonomy/node.toml").read_text())[
        "mavlink"]["signing_key_file"]


def test_router_unit_reloads_on_sighup_and_puts_the_guard_on_the_lan():
    """`systemctl reload asv-zenoh-router` is how a revocation takes effect (service router re-reads
    its pins on SIGHUP); the guard in the env file is one `service router` accepts, in front of the
    router's second listener, on the address the operator station connects to."""
    import json
    import shlex
    import zenoh
    r = _unit(DEPLOY / "systemd" / "asv-zenoh-router.service")["Service"]
    assert r["ExecReload"] == "/bin/kill -HUP $MAINPID"
    assert r["ExecStart"].endswith(" $ASV_ROUTER_ARGS")        # unbraced: systemd splits it into words
    argv = shlex.split(env_file()["ASV_ROUTER_ARGS"])
    assert argv[0] == "--guard" and len(argv) == 2
    conf = zenoh.Config.from_file(str(DEPLOY / "etc/asv-autonomy/zenoh-router.json5"))
    outside, inside = asv_service.parse_guard(argv[1], json.loads(conf.get_json("listen/endpoints")))
    assert inside == ("127.0.0.1", 7448)
    op = zenoh.Config.from_file(str(DEPLOY / "etc/asv-autonomy/zenoh-client-operator.json5"))
    assert json.loads(op.get_json("connect/endpoints")) == [f"tls/{outside[0]}:{outside[1]}"]
    assert outside[0] in README.read_text().split("ROUTER_IPS=", 1)[1].split("\n", 1)[0]   # in the router's cert


# --------------------------------------------------------------------------- configs
@pytest.mark.parametrize("path", NODE_TOMLS, ids=lambda p: p.name)
def test_node_configs_validate_and_are_secure(path):
    from asv_autonomy.node.config import load_config, validate_planner_section
    from asv_autonomy.node.mavlink_commander import CommanderConfig
    cfg = load_config(path)
    validate_planner_section(cfg)
    mav = CommanderConfig.from_dict(cfg.mavlink)
    assert mav.signing_key_file, "MAVLink 2 signing must be on in every deploy config"
    assert mav.signing_key_file.startswith("/etc/asv-autonomy/keys/")
    z = cfg.zenoh_json5()
    assert z["scouting/multicast/enabled"] is False and z["scouting/gossip/enabled"] is False
    for ep in z["listen/endpoints"] + z["connect/endpoints"]:
        assert "0.0.0.0" not in ep and "[::]" not in ep
    if cfg.scenario != "/etc/asv-autonomy/area.toml":     # the boat's chart is the integrator's own file
        from asv_autonomy.scenario import load_scenario
        load_scenario(cfg.scenario)


def test_boat_node_takes_operator_requests_from_the_keyring_the_script_writes():
    from asv_autonomy.node.config import load_config
    cfg = load_config(DEPLOY / "etc/asv-autonomy/node.toml")
    assert cfg.command.keys_file == "/etc/asv-autonomy/keys/operator-keys"
    assert 'ring="$KEYDIR/operator-keys"' in PROVISION.read_text()


def test_boat_node_config_uses_mutual_tls_to_the_local_router():
    from asv_autonomy.node.config import load_config
    cfg = load_config(DEPLOY / "etc/asv-autonomy/node.toml")
    z = cfg.zenoh_json5()
    assert cfg.zenoh.mode == "client" and all(ep.startswith("tls/127.0.0.1:") for ep in z["connect/endpoints"])
    assert z["transport/link/tls/enable_mtls"] is True
    for k in ("root_ca_certificate", "connect_certificate", "connect_private_key"):
        assert z[f"transport/link/tls/{k}"].startswith("/etc/asv-autonomy/keys/tls/")
    # ... and it must refuse to start here, where those files do not exist
    problems = asv_service.tls_problems(z)
    assert len(problems) == 3 and all("does not exist" in p for p in problems)


@pytest.mark.parametrize("path", JSON5S, ids=lambda p: p.name)
def test_zenoh_json5_configs_parse(path):
    import json
    import zenoh
    conf = zenoh.Config.from_file(str(path))
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
    eps = json.loads(conf.get_json("listen/endpoints")) + json.loads(conf.get_json("connect/endpoints"))
    assert eps and all(e.startswith("tls/") and "0.0.0.0" not in e for e in eps)
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True and tls["root_ca_certificate"]


def test_router_config_denies_by_default_and_names_every_identity():
    import json
    import zenoh
    conf = zenoh.Config.from_file(str(DEPLOY / "etc/asv-autonomy/zenoh-router.json5"))
    assert json.loads(conf.get_json("mode")) == "router"
    acl = json.loads(conf.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    cns = {cn for s in acl["subjects"] for cn in s.get("cert_common_names", [])}
    assert cns == {"asv-node", "asv-sensors", "asv-telemetry", "asv-operator", "asv-monitor"}
    # the provisioning script issues a certificate for every one of them
    assert all(cn in PROVISION.read_text() for cn in cns)
    rules = {r["id"]: r for r in acl["rules"]}
    by_subject: dict[str, set] = {}
    for pol in acl["policies"]:
        for s in pol["subjects"]:
            by_subject.setdefault(s, set()).update(pol["rules"])
    plan_rules = {rid for rid, r in rules.items() if any(k.endswith("/plan") for k in r["key_exprs"])
                  and "ingress" in r["flows"] and "put" in r["messages"]}
    track_rules = {rid for rid, r in rules.items() if any("/tracks/" in k for k in r["key_exprs"])
                   and "ingress" in r["flows"] and "put" in r["messages"]}
    assert [s for s, rs in by_subject.items() if rs & plan_rules] == ["node"]
    assert [s for s, rs in by_subject.items() if rs & track_rules] == ["sensors"]


def test_mavlink_router_variants_serve_the_node_on_loopback_only():
    from asv_autonomy.mavlink.link import parse_url
    from asv_autonomy.node.config import load_config
    url = load_config(DEPLOY / "etc/asv-autonomy/node.toml").mavlink["url"]
    kind, host, port = parse_url(url)
    for name, fc_section in (("main-serial.conf", "UartEndpoint"), ("main-udp.conf", "UdpEndpoint")):
        cp = configparser.ConfigParser(inline_comment_prefixes=("#",))
        cp.read(DEPLOY / "etc/mavlink-router" / name)
        assert cp["General"]["TcpServerPort"] == "0"       # its TCP server would bind every interface
        node = cp["UdpEndpoint node"]
        assert (kind, node["Address"], int(node["Port"]), node["Mode"]) == ("udpout", host, port, "Server")
        bridge = cp["UdpEndpoint bridge"]
        assert f"udpout:{bridge['Address']}:{bridge['Port']}" == env_file()["ASV_BRIDGE_MAVLINK"]
        fc = cp[f"{fc_section} flightcontroller"]
        if fc_section == "UartEndpoint":
            assert fc["Device"].startswith("/dev/tty") and int(fc["Baud"]) >= 57600
        else:
            assert fc["Address"] not in ("0.0.0.0", "") and int(fc["Port"]) > 0


def env_file() -> dict:
    return dict(ln.split("=", 1) for ln in (DEPLOY / "etc/asv-autonomy/asv-autonomy.env").read_text().splitlines()
                if ln and not ln.startswith("#"))


# --------------------------------------------------------------------------- entry points
def _write_node_toml(tmp_path, port, *, tls=None, mavlink=None) -> Path:
    lines = ["[node]", 'vessel_id = "svc"', 'scenario = "harbour"', "[zenoh]",
             f'listen = ["{"tls" if tls else "tcp"}/127.0.0.1:{port}"]', "lease_ms = 1000"]
    if tls:
        lines.append("extra = { " + ", ".join(f'"transport/link/tls/{k}" = "{v}"' for k, v in tls.items()) + " }")
    lines += ["[publish]", "risk_map = false", "[planner]", "time_budget_s = 0.05"]
    if mavlink is not None:
        lines += ["[mavlink]"] + [f'{k} = "{v}"' for k, v in mavlink.items()]
    p = tmp_path / "node.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def _run_service(*argv, env=None, timeout=60):
    return subprocess.run([sys.executable, "-m", "asv_autonomy", "service", *argv], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})}, cwd=ROOT)


def test_node_refuses_tls_config_without_certificate_files(tmp_path):
    cfg = _write_node_toml(tmp_path, _free_port(), tls={"root_ca_certificate": tmp_path / "ca.pem",
                                                          "listen_certificate": tmp_path / "node.pem",
                                                          "listen_private_key": tmp_path / "node-key.pem"})
    r = _run_service("node", "--config", str(cfg))
    assert r.returncode == 2, r.stderr
    assert "ca.pem does not exist" in r.stderr and "node-key.pem does not exist" in r.stderr


def test_node_refuses_unsigned_or_world_readable_mavlink_key(tmp_path):
    port = _free_port()
    r = _run_service("node", "--config", str(_write_node_toml(tmp_path, port, mavlink={"url": "tcp:127.0.0.1:5760"})))
    assert r.returncode == 2 and "signing" in r.stderr
    key = tmp_path / "k.key"
    key.write_text("00" * 32 + "\n")
    key.chmod(0o644)
    r = _run_service("node", "--config", str(_write_node_toml(tmp_path, port, mavlink={
        "url": "tcp:127.0.0.1:5760", "signing_key_file": key})))
    assert r.returncode == 2 and "mode 644" in r.stderr


def test_tls_problems_is_quiet_without_tls_and_complete_with_it(tmp_path):
    assert asv_service.tls_problems({"listen/endpoints": ["tcp/127.0.0.1:7447"]}) == []
    (tmp_path / "ca.pem").write_text("x")
    p = asv_service.tls_problems({"connect/endpoints": ["tls/127.0.0.1:7447"],
                                  "transport/link/tls/root_ca_certificate": str(tmp_path / "ca.pem"),
                                  "transport/link/tls/enable_mtls": True})
    assert len(p) == 2 and all("mutual TLS" in x for x in p)


class _NotifySocket:
    def __init__(self, tmp_path):
        self.path = str(tmp_path / "notify.sock")
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.5)
        self.messages: list[str] = []

    def wait_for(self, text: str, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(text in m for m in self.messages):
                return True
            try:
                self.messages.append(self.sock.recv(4096).decode())
            except socket.timeout:
                pass
        return any(text in m for m in self.messages)

    def close(self):
        self.sock.close()


def _service_proc(tmp_path, *argv, notify):
    env = {**os.environ, "NOTIFY_SOCKET": notify.path, "WATCHDOG_USEC": "600000"}
    return subprocess.Popen([sys.executable, "-m", "asv_autonomy", "service", *argv], env=env, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=open(tmp_path / "svc.log", "w"))


def _stop(proc) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


@pytest.mark.integration
def test_router_service_notifies_ready_and_watchdog(tmp_path):
    from pki import client_config, need_openssl, provision, router_config_text
    need_openssl()
    kd = tmp_path / "keys"
    assert provision(kd, "tls", CLIENTS="asv-monitor").returncode == 0
    port = _free_port()
    conf = tmp_path / "router.json5"
    conf.write_text(router_config_text(kd, port, _free_port()))
    notify = _NotifySocket(tmp_path)
    proc = _service_proc(tmp_path, "router", "--config", str(conf), notify=notify)
    try:
        assert notify.wait_for("READY=1", 30), (tmp_path / "svc.log").read_text()
        assert notify.wait_for("WATCHDOG=1", 5)
        # it is a real router: a client with a pinned certificate can open a session through it
        import zenoh
        with zenoh.open(client_config(kd, "asv-monitor", f"tls/127.0.0.1:{port}")) as s:
            assert isinstance(s, zenoh.Session)
    finally:
        rc = _stop(proc)
        stopping = notify.wait_for("STOPPING=1", 2.0)
        notify.close()
    assert rc == 0 and stopping


@pytest.mark.integration
@pytest.mark.slow
def test_node_service_notifies_ready_and_feeds_the_watchdog(tmp_path):
    notify = _NotifySocket(tmp_path)
    cfg = _write_node_toml(tmp_path, _free_port())
    proc = _service_proc(tmp_path, "node", "--config", str(cfg), "--allow-unsigned", notify=notify)
    try:
        assert notify.wait_for("READY=1", 90), (tmp_path / "svc.log").read_text()[-2000:]
        n0 = sum("WATCHDOG=1" in m for m in notify.messages)
        assert notify.wait_for("WATCHDOG=1", 5)
        time.sleep(1.0)
        notify.wait_for("never", 0.6)
        assert sum("WATCHDOG=1" in m for m in notify.messages) >= n0 + 2
        assert any("STATUS=node svc" in m for m in notify.messages)
    finally:
        rc = _stop(proc)
        notify.close()
    assert rc == 0, (tmp_path / "svc.log").read_text()[-2000:]


# --------------------------------------------------------------------------- keys
@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_key_provisioning_is_private_and_never_overwrites(tmp_path):
    from asv_autonomy.mavlink.signing import load_key
    kd = tmp_path / "keys"
    env = {**os.environ, "KEYDIR": str(kd), "CLIENTS": "asv-node asv-sensors"}
    r = subprocess.run(["sh", str(PROVISION), "all"], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    files = [p for p in kd.rglob("*") if p.is_file()]
    assert {p.name for p in files} >= {"mavlink-signing.key", "ca.pem", "router.pem", "router-key.pem",
                                        "asv-node.pem", "asv-node-key.pem", "asv-sensors.pem"}
    for p in files:
        assert stat.S_IMODE(p.stat().st_mode) & 0o077 == 0, p
    for d in (kd, kd / "tls"):
        assert stat.S_IMODE(d.stat().st_mode) == 0o700
    key = load_key(kd / "mavlink-signing.key")
    assert len(key) == 32
    assert __import__('asv_autonomy.mavlink.signing', fromlist=['x']).mavlink_key_problem({"signing_key_file": str(kd / "mavlink-signing.key")}) is None
    before = {p: p.read_bytes() for p in files}
    r = subprocess.run(["sh", str(PROVISION), "all"], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "keep existing" in r.stderr, r.stderr
    assert all(p.read_bytes() == b for p, b in before.items())
    cn = subprocess.run(["openssl", "x509", "-in", str(kd / "tls/asv-node.pem"), "-noout", "-subject"],
                        capture_output=True, text=True).stdout
    assert "asv-node" in cn


def test_router_refuses_wildcard_listen_address():
    # the check itself, not a started router: a regression must never be able to bind all interfaces
    for host in ("0.0.0.0", "[::]", "0", "0x0", "0.0", "[::0]", "[0:0::0]"):
        items = {"mode": "router", "listen/endpoints": [f"tls/{host}:7447#tls_handshake_timeout_ms=2000"]}
        assert any("wildcard" in p for p in asv_service.router_config_problems(items)), host
    named = {"mode": "router", "listen/endpoints": ["tls/localhost:7447"]}
    assert any("not an IP address" in p for p in asv_service.router_config_problems(named))
    assert asv_service.router_config_problems({"mode": "peer"}) == ['mode must be "router"']


def test_nmea_bridge_unit_and_config():
    from asv_autonomy.feeds.bridge import load_bridge_config, parse_source
    u = _unit(DEPLOY / "systemd" / "asv-nmea-bridge.service")
    s = u["Service"]
    assert s["Type"] == "notify" and "asv-autonomy service nmea-bridge" in s["ExecStart"] and int(s["WatchdogSec"]) > 0
    assert "dialout" in s["SupplementaryGroups"] and "asv-zenoh-router.service" in u["Unit"]["Requires"]
    cfg = load_bridge_config(DEPLOY / "etc/asv-autonomy/nmea-bridge.toml")
    assert cfg.sources and all(parse_source(x).kind == "serial" for x in cfg.sources)
    assert cfg.zenoh_config == "/etc/asv-autonomy/zenoh-client-sensors.json5"
    env = dict(ln.split("=", 1) for ln in (DEPLOY / "etc/asv-autonomy/asv-autonomy.env").read_text().splitlines()
               if ln and not ln.startswith("#"))
    assert env["ASV_NMEA_BRIDGE_CONFIG"] == "/etc/asv-autonomy/nmea-bridge.toml"


def test_nmea_bridge_service_refuses_a_config_without_sources(tmp_path):
    p = tmp_path / "b.toml"
    p.write_text("[bridge]\nvessel_id = 'asv1'\n")
    r = _run_service("nmea-bridge", "--config", str(p))
    assert r.returncode == 2 and "no [[source]]" in r.stderr


# --------------------------------------------------------------------------- the guide itself
def _readme_commands() -> list[list[str]]:
    """argv of every asv-autonomy command in the guide: its sh blocks (continuations joined) and the
    inline ones (those that are one command, not a list of choices like ``node|router``)."""
    import re
    import shlex
    text = README.read_text()
    lines = [ln for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S)
             for ln in block.replace("\\\n", " ").splitlines()]
    prose = re.sub(r"```.*?```", "", text, flags=re.S).replace("\n", " ")
    lines += [c for c in re.findall(r"`([^`]+)`", prose)
              if re.search(r"asv-autonomy \S+ \S", c) and "|" not in c and "..." not in c]
    out = []
    for line in lines:
        words = shlex.split(line, comments=True)
        for i, w in enumerate(words):
            if w == "asv-autonomy" or w.endswith("/bin/asv-autonomy"):
                out.append(words[i + 1:])
                break
    return out


def test_every_asv_autonomy_command_in_the_guide_parses():
    from asv_autonomy_tools import cli
    cmds = _readme_commands()
    assert len(cmds) >= 8 and {c[0] for c in cmds} >= {"demo", "run", "sim", "command", "monitor", "bench"}
    for argv in cmds:
        try:
            cli.build_parser(only=argv[0]).parse_args(argv)
        except SystemExit:
            pytest.fail(f"deploy/README.md: `asv-autonomy {' '.join(argv)}` does not parse")


def test_the_guide_names_only_files_actions_and_reloads_that_exist():
    import re
    text = README.read_text()
    for rel in set(re.findall(r"`((?:etc|systemd|bin)/[\w./-]+)`", text)):
        if "*" not in rel:
            assert (DEPLOY / rel).exists(), rel
    script = PROVISION.read_text()
    actions = set(re.search(r'\n  (\S+)\) ;;\n  revoke\|rotate\)', script).group(1).split("|")) | {"revoke", "rotate"}
    used = set(re.findall(r"asv-provision-keys\.sh\s+(\w+)", text))
    assert used and used <= actions, used - actions
    for unit in set(re.findall(r"systemctl reload (asv-[\w-]+)", text)):
        assert _unit(DEPLOY / "systemd" / f"{unit}.service")["Service"].get("ExecReload"), unit

"""Throwaway keys from deploy/bin/asv-provision-keys.sh and the deploy/ Zenoh configs pointed at them
and at free loopback ports (tests only)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
PROVISION = DEPLOY / "bin" / "asv-provision-keys.sh"


def need_openssl() -> None:
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed (needed to issue throwaway certificates)")


def provision(keydir: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(["sh", str(PROVISION), *args], env={**os.environ, "KEYDIR": str(keydir), **env},
                          capture_output=True, text=True, timeout=60)


def router_config_text(keydir: Path, port: int, guarded_port: int) -> str:
    """deploy/etc/asv-autonomy/zenoh-router.json5 with these keys and ports (7447 and 7448)."""
    text = (DEPLOY / "etc/asv-autonomy/zenoh-router.json5").read_text()
    text = text.replace("/etc/asv-autonomy/keys", str(keydir))
    text = text.replace("tls/127.0.0.1:7447#", f"tls/127.0.0.1:{port}#")
    text = text.replace("tls/127.0.0.1:7448#", f"tls/127.0.0.1:{guarded_port}#")
    assert f":{port}#" in text and f":{guarded_port}#" in text
    return text


def client_config_text(keydir: Path, cn: str, endpoint: str) -> str:
    """deploy/etc/asv-autonomy/zenoh-client-sensors.json5 as identity ``cn`` connecting to ``endpoint``."""
    text = (DEPLOY / "etc/asv-autonomy/zenoh-client-sensors.json5").read_text()
    text = text.replace("/etc/asv-autonomy/keys", str(keydir)).replace("asv-sensors", cn)
    return text.replace("tls/127.0.0.1:7447", endpoint)


def station_config(keydir: Path, tmp_path: Path, guard_port: int, name: str) -> Path:
    """A station's deploy/etc/asv-autonomy/NAME (operator, monitor) with these keys, the boat's LAN
    address replaced by the accept guard on loopback."""
    text = (DEPLOY / "etc/asv-autonomy" / name).read_text()
    text = text.replace("/etc/asv-autonomy/keys", str(keydir)).replace("tls/192.168.2.10:7447",
                                                                       f"tls/127.0.0.1:{guard_port}")
    p = tmp_path / name
    p.write_text(text)
    return p


def client_config(keydir: Path, cn: str, endpoint: str):
    import zenoh
    return zenoh.Config.from_json5(client_config_text(keydir, cn, endpoint))

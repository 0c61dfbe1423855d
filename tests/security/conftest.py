"""Fixtures of the security suite: throwaway keys, the deploy/ router started as `service router`
with its accept guard, on loopback only."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))          # node_fakes, pki
sys.path.insert(0, str(HERE))                 # sec_util

from pki import client_config, need_openssl, provision, router_config_text  # noqa: E402

from sec_util import ROOT, connect_time_s, free_port, peak_rss_mb  # noqa: E402,F401

IDENTITIES = "asv-node asv-sensors asv-telemetry asv-operator asv-monitor"


@pytest.fixture(scope="session")
def pki(tmp_path_factory):
    need_openssl()
    kd = tmp_path_factory.mktemp("keys")
    r = provision(kd, "all", CLIENTS=IDENTITIES)
    assert r.returncode == 0, r.stderr
    return kd


class Router:
    def __init__(self, keydir: Path, workdir: Path):
        self.keydir = keydir
        self.port, self.inner, self.guard = free_port(), free_port(), free_port()
        self.config = workdir / "router.json5"
        self.config.write_text(router_config_text(keydir, self.port, self.inner))
        self.log = workdir / "router.log"
        self.proc = None

    def start(self) -> "Router":
        env = {**os.environ, "PYTHONPATH": str(ROOT), "ASV_LOG_LEVEL": "INFO"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "asv_autonomy", "service", "router", "--config", str(self.config),
             "--guard", f"127.0.0.1:{self.guard}=127.0.0.1:{self.inner}"],
            env=env, stdout=subprocess.DEVNULL, stderr=open(self.log, "w"))
        end = time.monotonic() + 30
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise AssertionError(self.log.read_text())
            if connect_time_s(self.keydir, "asv-monitor", self.direct) < 5 and \
                    connect_time_s(self.keydir, "asv-monitor", self.guarded) < 5:
                return self
            time.sleep(0.05)
        raise AssertionError("router did not come up: " + self.log.read_text())

    @property
    def direct(self) -> str:       # the loopback listener the boat's own processes use
        return f"tls/127.0.0.1:{self.port}"

    @property
    def guarded(self) -> str:      # the network side, through the accept guard
        return f"tls/127.0.0.1:{self.guard}"

    @property
    def inner_endpoint(self) -> str:   # the listener behind the guard, reached without it
        return f"tls/127.0.0.1:{self.inner}"

    def reload(self, wait: bool = True) -> None:
        """SIGHUP, as `systemctl reload`; ``wait``: until the router says it reopened with the new pins."""
        import signal
        done = self.log.read_text().count("router reloaded")
        self.proc.send_signal(signal.SIGHUP)
        end = time.monotonic() + 10
        while wait and self.log.read_text().count("router reloaded") <= done:
            if time.monotonic() > end:
                raise AssertionError("router did not reload: " + self.log.read_text()[-2000:])
            time.sleep(0.05)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


@pytest.fixture
def router(pki, tmp_path):
    r = Router(pki, tmp_path)
    try:
        yield r.start()
    finally:
        r.stop()


@pytest.fixture
def own_router(pki, tmp_path):
    """A router with its own copy of the keys, for a test that revokes one of them."""
    import shutil
    kd = tmp_path / "keys"
    shutil.copytree(pki, kd)
    r = Router(kd, tmp_path)
    try:
        yield r.start()
    finally:
        r.stop()

"""End-to-end against the real closed loop: `asv-autonomy demo` serves the monitor,
headless Chromium watches the simulated boat, its target and the node's plans."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time

import pytest

from test_monitor_browser import CHROMEDRIVER, CHROMIUM, assert_no_js_errors, driver, shot, wait_js  # noqa: F401
from repo_paths import REPO

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = REPO


@pytest.fixture
def demo():
    proc = subprocess.Popen([sys.executable, "-m", "asv_autonomy_tools", "demo", "harbour", "--headless",
                             "--monitor-port", "0", "--timeout-s", "150"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines: queue.Queue = queue.Queue()
    log: list[str] = []

    def pump():
        for line in proc.stdout:
            log.append(line)
            lines.put(line)

    threading.Thread(target=pump, daemon=True).start()
    try:
        url = None
        end = time.monotonic() + 90
        while url is None and time.monotonic() < end and proc.poll() is None:
            try:
                line = lines.get(timeout=0.5)
            except queue.Empty:
                continue
            if line.startswith("monitor: "):
                url = line.split()[1]
        assert url, "demo never printed its monitor address:\n" + "".join(log[-40:])
        yield url, log
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)      # the demo stops its simulator on Ctrl-C
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                raise AssertionError("the demo did not stop within 30 s of SIGINT") from None


def test_demo_monitor_in_a_browser(demo, driver, tmp_path):
    url, log = demo
    assert url.startswith("http://127.0.0.1:")
    driver.get(url)
    first = wait_js(driver, lambda s: "asv1" in s["drawn"]["ownship"] and s["drawn"]["targets"]
                    and s["drawn"]["planId"], "own ship, targets and a plan from the demo", timeout_s=60)
    e0, n0 = first["drawn"]["ownship"]["asv1"][:2]
    later = wait_js(driver, lambda s: s["drawn"]["planId"] != first["drawn"]["planId"]
                    and abs(s["drawn"]["ownship"]["asv1"][0] - e0) + abs(s["drawn"]["ownship"]["asv1"][1] - n0) > 3,
                    "the boat moving and a new plan", timeout_s=60)
    assert later["drawn"]["previousPoints"] > 0
    assert "ais:257000001" in later["drawn"]["targets"]      # the scenario's boat-1 over AIS
    # one symbol per ship: as many as the node's own fusion makes of its AIS and radar tracks
    import json
    import urllib.request
    with urllib.request.urlopen(url + "api/state", timeout=10) as r:
        tracks = json.loads(r.read())["live"]["vessels"]["asv1"]["status"]["tracks"]
    assert len(set(later["drawn"]["targets"])) == tracks["ais"] + tracks["radar"] - tracks["fused"]
    panel = driver.find_element("id", "panel").text
    assert "online" in panel and "OWN SHIP ASV1" in panel and "TARGETS" in panel
    shot(driver, tmp_path, "monitor_demo.png")
    assert_no_js_errors(driver)

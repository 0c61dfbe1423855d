"""End-to-end: headless Chromium against a live monitor fed over loopback Zenoh.

Needs Debian's ``chromium`` and ``chromium-driver`` (/usr/bin/chromium,
/usr/bin/chromedriver) and the ``selenium`` test extra; skipped otherwise.
Set ASV_MONITOR_SCREENSHOT_DIR to keep the screenshots somewhere you can look.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import time
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")

pytestmark = [pytest.mark.integration, pytest.mark.slow]

if not CHROMIUM.exists() or not CHROMEDRIVER.exists():
    pytest.skip("needs Debian's chromium and chromium-driver (/usr/bin/chromium, /usr/bin/chromedriver): "
                "apt-get install -y chromium chromium-driver", allow_module_level=True)
webdriver = pytest.importorskip("selenium.webdriver", reason="needs selenium (pip install -e '.[test]')")

import zenoh  # noqa: E402
from zenoh_wait import wait_subscribed  # noqa: E402
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.support.ui import Select  # noqa: E402

from asv_autonomy.monitor import start_monitor  # noqa: E402
from asv_autonomy.monitor.bus import make_config  # noqa: E402
from asv_autonomy.monitor.synthetic import SyntheticVessel  # noqa: E402
from asv_autonomy.interfaces import keys, wire  # noqa: E402
from asv_autonomy.scenario import load_scenario  # noqa: E402

CHROME_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
               "--disable-dev-shm-usage", "--window-size=1400,900")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def driver(tmp_path):
    opts = webdriver.ChromeOptions()
    for a in CHROME_ARGS:
        opts.add_argument(a)
    opts.add_argument(f"--user-data-dir={tmp_path / 'chrome-profile'}")
    opts.binary_location = str(CHROMIUM)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    d = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    try:
        d.set_page_load_timeout(30)
        yield d
    finally:
        d.quit()


def js_state(d) -> dict | None:
    """The monitor's state, or None before its script has set one (JSON.stringify(undefined) is
    undefined: a slow page load made json.loads(None) raise out of wait_js)."""
    raw = d.execute_script("return JSON.stringify(window.__monitorState)")
    return None if raw is None else json.loads(raw)


def wait_js(d, pred, what, timeout_s=15.0):
    end = time.monotonic() + timeout_s
    st = None
    while time.monotonic() < end:
        st = js_state(d)
        try:
            if pred(st):
                return st
        except (KeyError, TypeError, IndexError):
            pass
        time.sleep(0.1)
    raise AssertionError(f"page never showed {what}; last state: {json.dumps(st)[:800]}")


def pixel(d, east_m, north_m) -> tuple[int, int, int]:
    return tuple(d.execute_script(
        "const c=document.getElementById('map'), x=c.getContext('2d');"
        "const p=window.__monitorW2S(arguments[0], arguments[1]), r=window.devicePixelRatio||1;"
        "return Array.from(x.getImageData(Math.round(p[0]*r), Math.round(p[1]*r), 1, 1).data).slice(0,3);",
        east_m, north_m))


def shot(d, tmp_path, name):
    p = tmp_path / name
    assert d.save_screenshot(str(p)) and p.stat().st_size > 10_000
    keep = os.environ.get("ASV_MONITOR_SCREENSHOT_DIR")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(p, Path(keep) / name)
    return p


def assert_no_js_errors(d):
    errors = d.execute_script("return window.__monitorErrors")
    assert errors == [], errors
    severe = [e for e in d.get_log("browser") if e.get("level") == "SEVERE"]
    assert severe == [], severe


def test_page_shows_and_updates_everything(driver, tmp_path):
    harbour = load_scenario("harbour")
    sv = SyntheticVessel(harbour)
    port = free_port()

    def pub(samples):
        for k, p, e in samples:
            node.put(k, p, encoding=e)

    with zenoh.open(make_config({"mode": "peer", "listen/endpoints": [f"tcp/127.0.0.1:{port}"]})) as node:
        token = node.liveliness().declare_token(keys.alive("asv1", "node"))
        mon = start_monitor({"mode": "client", "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}, ["asv1"],
                            scenario=harbour)
        try:
            wait_subscribed(node, keys.ownship_state("asv1"))
            pub(sv.samples(2.0))
            driver.get(mon.url)
            st = wait_js(driver, lambda s: s["connected"] and "asv1" in s["drawn"]["ownship"]
                         and s["drawn"]["targets"] == ["257000001"] and s["drawn"]["planId"] == "plan-0000"
                         and s["drawn"]["risk"]["nonzero"] > 0, "own ship, target, plan and risk layer")
            e2, n2, _ = sv.ownship_enu(2.0)
            assert st["drawn"]["ownship"]["asv1"][:2] == pytest.approx([e2, n2], abs=0.05)
            assert st["drawn"]["risk"]["layer"] == "hazard" and st["banner"] is None
            # pixels: the hull is drawn in the vessel colour where the ship is
            r, g, b = pixel(driver, e2, n2)
            assert b > 150 and r < 90, (r, g, b)
            # the risk layer changes what water looks like near the basin wall (high P(grounding))
            with_risk = pixel(driver, 157.0, 80.0)
            Select(driver.find_element("id", "layer")).select_by_value("none")
            wait_js(driver, lambda s: s["layer"] == "none" and s["drawn"]["risk"] is None, "risk layer off")
            without = pixel(driver, 157.0, 80.0)
            assert sum(abs(a - c) for a, c in zip(with_risk, without)) > 40, (with_risk, without)
            Select(driver.find_element("id", "layer")).select_by_value("p_collision")
            wait_js(driver, lambda s: s["drawn"]["risk"]["layer"] == "p_collision", "P(collision) layer")

            # live update without reload: ship moves, next plan, previous plan kept faded
            for t in (6.0, 9.0, 12.0):
                pub(sv.samples(t, risk=t == 12.0))
            e12, n12, _ = sv.ownship_enu(12.0)
            st = wait_js(driver, lambda s: s["drawn"]["planId"] == "plan-0001" and s["drawn"]["previousPoints"] > 0
                         and abs(s["drawn"]["ownship"]["asv1"][0] - e12) < 0.05, "second plan and new position")
            assert driver.find_element("id", "banner").get_attribute("class") == "hidden"
            panel = driver.find_element("id", "panel").text
            for needle in ("tracking", "plan-0001", "D length", "J cost", "max hazard on path", "planning time",
                           "replans", "stamp_past 2", "257000001", "up / AUTO, armed", "ACTIVE item 2 of 6"):
                assert needle in panel, needle
            shot(driver, tmp_path, "monitor.png")

            # the node loses its plan: alarm banner
            node.put(keys.status("asv1"), wire.encode(sv.status(13.0, state="alarm", alarm=True,
                                                                 reason="no_solution: goal blocked")))
            wait_js(driver, lambda s: s["banner"]["level"] == "alarm", "alarm banner")
            banner = driver.find_element("id", "banner")
            assert "ALARM" in banner.text and "goal blocked" in banner.text
            shot(driver, tmp_path, "monitor_alarm.png")

            # the node goes away and comes back
            token.undeclare()
            wait_js(driver, lambda s: s["banner"]["level"] == "offline", "node offline")
            assert "NODE OFFLINE" in driver.find_element("id", "banner").text
            token = node.liveliness().declare_token(keys.alive("asv1", "node"))
            pub(sv.samples(14.0, risk=False))
            wait_js(driver, lambda s: s["banner"] is None, "node back, banner gone")
            # read the panel in one script call: it is re-rendered live, and element handles go stale
            cells = driver.execute_script(
                "return Array.from(document.querySelectorAll('#panel td')).map(td => td.textContent.trim())")
            assert cells[cells.index("node restarts seen") + 1] == "1"
            assert_no_js_errors(driver)
        finally:
            mon.close()
            token.undeclare()


def test_several_vessels_all_and_one(driver, tmp_path):
    harbour = load_scenario("harbour")
    a = SyntheticVessel(harbour, "asv1")
    b = SyntheticVessel(harbour, "asv2", route_enu_m=[(140.0, 140.0), (120.0, 110.0), (90.0, 120.0), (60.0, 130.0)])
    port = free_port()
    with zenoh.open(make_config({"mode": "peer", "listen/endpoints": [f"tcp/127.0.0.1:{port}"]})) as node:
        tokens = [node.liveliness().declare_token(keys.alive(v, "node")) for v in ("asv1", "asv2")]
        mon = start_monitor({"mode": "client", "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}, None,
                            scenario=harbour)
        try:
            wait_subscribed(node, keys.ownship_state("asv1"))
            wait_subscribed(node, keys.ownship_state("asv2"))
            for k, p, e in a.samples(3.0) + b.samples(3.0, risk=False):
                node.put(k, p, encoding=e)
            driver.get(mon.url)
            st = wait_js(driver, lambda s: sorted(s["drawn"]["ownship"]) == ["asv1", "asv2"]
                         and s["drawn"]["planPoints"] > 0, "both vessels")
            assert st["vessels"] == ["asv1", "asv2"] and st["selected"] == ""
            assert len(driver.find_elements("css selector", "#panel .vcard")) == 2
            shot(driver, tmp_path, "monitor_all.png")
            Select(driver.find_element("id", "vessel")).select_by_value("asv2")
            st = wait_js(driver, lambda s: s["selected"] == "asv2" and list(s["drawn"]["ownship"]) == ["asv2"],
                         "asv2 alone")
            assert st["drawn"]["risk"] is None               # asv2 published no risk map
            assert "node asv2" in driver.find_element("id", "panel").text.lower()
            assert_no_js_errors(driver)
        finally:
            mon.close()
            for t in tokens:
                t.undeclare()

"""End-to-end: headless Chromium against a live monitor fed over loopback Zenoh, as a watch officer
uses it: one picture per ship, alarms raised, acknowledged and cleared, selection, the page at
800x600 and on a phone, a node that stops and a monitor link that dies.

Needs Debian's ``chromium`` and ``chromium-driver`` (/usr/bin/chromium, /usr/bin/chromedriver)
and the ``selenium`` test extra; skipped otherwise.  One browser session serves the module.
Screenshots go to pytest's temporary directory (set ASV_MONITOR_SCREENSHOT_DIR to keep copies).
"""

from __future__ import annotations

import json
import math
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
from selenium.common.exceptions import StaleElementReferenceException  # noqa: E402
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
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


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    opts = webdriver.ChromeOptions()
    for a in CHROME_ARGS:
        opts.add_argument(a)
    opts.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chrome-profile')}")
    opts.binary_location = str(CHROMIUM)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    d = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    try:
        d.set_page_load_timeout(30)
        yield d
    finally:
        d.quit()


def viewport(d, width: int, height: int, mobile: bool = False) -> None:
    """The page's own size (CSS pixels), whatever the window around it."""
    d.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": mobile})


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
        time.sleep(0.05)
    raise AssertionError(f"page never showed {what} within {timeout_s} s; last state: {json.dumps(st)[:1500]}")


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


def cells(d, selector="#panel td") -> list[str]:
    """The panel's cells in one script call: it is re-rendered live, and element handles go stale."""
    return d.execute_script(f"return Array.from(document.querySelectorAll('{selector}')).map(e => e.textContent.trim())")


def panel_value(d, label):
    c = cells(d)
    return c[c.index(label) + 1]


def click(d, css, tries=20):
    """Click an element of the live panel (found again if a re-render replaced it)."""
    for _ in range(tries):
        try:
            d.find_element("css selector", css).click()
            return
        except StaleElementReferenceException:
            time.sleep(0.05)
    raise AssertionError(f"could not click {css}")


def click_target_on_chart(d, key):
    """Click a target where the page draws it now (it moves on between pictures)."""
    canvas = d.find_element("id", "map")
    x, y = d.execute_script("return window.__monitorState.drawn.targetXY[arguments[0]]", key)
    w, h = d.execute_script("const r=document.getElementById('map').getBoundingClientRect(); return [r.width, r.height]")
    ActionChains(d).move_to_element_with_offset(canvas, int(x - w / 2), int(y - h / 2)).click().perform()


def overlaps(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def assert_labels_clear(st):
    """Labels overlap neither each other nor the own ship."""
    labels = [(b["x0"], b["y0"], b["x1"], b["y1"]) for b in st["drawn"]["labels"]]
    for i, a in enumerate(labels):
        for b in labels[i + 1:]:
            assert not overlaps(a, b), (a, b)
        for own in st["drawn"]["ownBoxes"]:
            assert not overlaps(a, own), (a, own)


def assert_header_fits(d):
    """Every control of the header is on screen (the page at 800x600 cut the header off)."""
    out = d.execute_script(
        "const W=innerWidth, H=innerHeight; return Array.from(document.querySelectorAll('header#top > *'))"
        ".filter(e => e.offsetParent !== null).map(e => {const r=e.getBoundingClientRect();"
        " return [e.id || e.className || e.tagName, r.left >= 0 && r.right <= W + 0.5 && r.top >= 0 && r.bottom <= H]})")
    assert out and all(ok for _, ok in out), out


def test_watch_officer_page(driver, tmp_path):
    harbour = load_scenario("harbour")
    sv = SyntheticVessel(harbour)
    radar = SyntheticVessel(harbour, radar_targets=True)     # the same ship on radar: r1 on 257000001
    port = free_port()

    node = zenoh.open(make_config({"mode": "peer", "listen/endpoints": [f"tcp/127.0.0.1:{port}"],
                                   "transport/link/tx/lease": 1000}))

    def pub(samples):
        for k, p, e in samples:
            node.put(k, p, encoding=e)

    def pub_msg(key, msg):
        node.put(key, wire.encode(msg), encoding=wire.zenoh_encoding(msg.schema))

    def samples(t, **kw):
        out = sv.samples(t, **kw)
        for m in radar.targets(t):
            out.append((keys.radar_track("asv1", m.track_id), wire.encode(m), wire.zenoh_encoding(m.schema)))
        return out

    mon = None
    try:
        token = node.liveliness().declare_token(keys.alive("asv1", "node"))
        mon = start_monitor({"mode": "client", "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}, ["asv1"],
                            scenario=harbour)
        wait_subscribed(node, keys.ownship_state("asv1"))
        pub(samples(2.0))
        viewport(driver, 1400, 900)
        driver.get(mon.url)
        # -- one picture per ship: AIS + radar of boat-1 are one symbol and one row with two badges
        st = wait_js(driver, lambda s: s["connected"] and "asv1" in s["drawn"]["ownship"]
                     and s["drawn"]["targets"] == ["ais:257000001"] and s["drawn"]["planId"] == "plan-0000"
                     and s["drawn"]["risk"]["nonzero"] > 0, "own ship, one fused target, plan and risk layer")
        e2, n2, _ = sv.ownship_enu(2.0)
        assert st["drawn"]["ownship"]["asv1"][:2] == pytest.approx([e2, n2], abs=0.05)
        assert st["targetRows"] == ["ais:257000001"]
        assert cells(driver, "#targets-box td.name .badge") == ["AIS", "R"]
        assert st["banner"] is None and st["drawn"]["risk"]["layer"] == "hazard"
        assert_labels_clear(st)
        # the own ship is drawn on top of its plan, in its own colour (dark), not the plan's blue
        # (where it is drawn: dead-reckoned for a moment past its fix)
        r, g, b = pixel(driver, *st["drawn"]["ownshipAt"][:2])
        assert max(r, g, b) < 90, (r, g, b)
        # the risk layer changes what water looks like near the basin wall (high P(grounding)),
        # and plain water far from everything stays the chart's water
        with_risk = pixel(driver, 157.0, 80.0)
        plain = pixel(driver, 80.0, 150.0)
        Select(driver.find_element("id", "layer")).select_by_value("none")
        wait_js(driver, lambda s: s["layer"] == "none" and s["drawn"]["risk"] is None, "risk layer off")
        assert sum(abs(a - c) for a, c in zip(with_risk, pixel(driver, 157.0, 80.0))) > 40
        assert plain == pixel(driver, 80.0, 150.0)
        Select(driver.find_element("id", "layer")).select_by_value("hazard")

        # -- live update without reload: ship moves, next plan, previous plan kept faded
        for t in (6.0, 9.0, 12.0):
            pub(samples(t, risk=t == 12.0))
        t_wall12 = time.monotonic()
        e12, n12, _ = sv.ownship_enu(12.0)
        st = wait_js(driver, lambda s: s["drawn"]["planId"] == "plan-0001" and s["drawn"]["previousPoints"] > 0
                     and abs(s["drawn"]["ownship"]["asv1"][0] - e12) < 0.05, "second plan and new position")
        panel = driver.find_element("id", "panel").text
        for needle in ("tracking", "plan-0001", "BOAT-1", "up / AUTO, armed", "OWN SHIP ASV1", "E / N"):
            assert needle in panel, needle
        # units: one choice for every speed on the page
        sog_kn = panel_value(driver, "SOG")
        assert sog_kn.endswith(" kn") and float(sog_kn.split()[0]) == pytest.approx(2.0 * 1.943844, abs=0.06)
        click(driver, "#units")
        wait_js(driver, lambda s: s["units"] == "mps", "m/s")
        assert panel_value(driver, "SOG") == "2.0 m/s"
        # positions in lat/lon as well as local metres, for the own ship and at the cursor
        lat, lon = harbour.datum.to_wgs84(e12, n12)
        assert panel_value(driver, "position").startswith(f"{int(lat):02d}°{(lat - int(lat)) * 60:06.3f}′N")
        js_ll = driver.execute_script("return window.__monitorENU2LL(arguments[0], arguments[1])", 150.0, -120.0)
        assert js_ll == pytest.approx(list(harbour.datum.to_wgs84(150.0, -120.0)), abs=2e-8)   # < 2 mm
        shot(driver, tmp_path, "monitor.png")

        # -- selection: a row centres its target and shows its details; a click on the map selects too
        click(driver, 'tr[data-key="ais:257000001"]')
        st = wait_js(driver, lambda s: s["selectedTarget"] == "ais:257000001", "target selected from the list")
        tgt = driver.execute_script("return window.__monitorTarget('ais:257000001')")
        # centred on it (where it was when selected: it moves on at 1.5 m/s, a picture every 0.5 s)
        assert st["view"][:2] == pytest.approx(st["centredOn"], abs=1e-6)
        assert st["centredOn"] == pytest.approx([tgt["east_m"], tgt["north_m"]], abs=2.0)
        assert panel_value(driver, "MMSI") == "257000001" and panel_value(driver, "radar track") == "r1"
        assert "track age" in cells(driver)
        driver.find_element("id", "map").click()                  # keyboard focus on the chart
        driver.switch_to.active_element.send_keys("\ue00c")       # Esc: selection cleared
        wait_js(driver, lambda s: s["selectedTarget"] is None, "selection cleared with Esc")
        click_target_on_chart(driver, "ais:257000001")
        wait_js(driver, lambda s: s["selectedTarget"] == "ais:257000001", "target selected on the chart")
        driver.switch_to.active_element.send_keys("f")            # F: follow the own ship
        wait_js(driver, lambda s: s["follow"], "follow mode")

        # -- a target forced into the CPA limits raises the alarm within 1 s; ACK; it clears within 1 s
        # (the node goes on publishing meanwhile, so nothing else is stale)
        t_now = 12.0 + (time.monotonic() - t_wall12)
        pub(samples(t_now, plan=False, risk=False))
        e, n, hd = sv.ownship_enu(t_now)
        ahead_e, ahead_n = e + 45.0 * math.sin(hd), n + 45.0 * math.cos(hd)
        lat, lon = harbour.datum.to_wgs84(ahead_e, ahead_n)
        coming = wire.AisTrackMsg("asv1", sv.t0_utc_s + t_now, 257000077, lat, lon,
                                  (math.degrees(hd) + 180.0) % 360.0, 2.0, length_m=8.0, beam_m=3.0, name="RAMMER")
        t0 = time.monotonic()
        pub_msg(keys.ais_track("asv1", 257000077), coming)
        st = wait_js(driver, lambda s: any(a["id"] == "cpa:ais:257000077" for a in s["alarms"]), "the CPA alarm",
                     timeout_s=1.0)
        raised_s = time.monotonic() - t0
        (a,) = [a for a in st["alarms"] if a["id"] == "cpa:ais:257000077"]
        assert a["level"] == "alarm" and not a["acked"] and "RAMMER" in a["text"] and "DANGEROUS" in a["text"]
        assert st["banner"]["level"] == "alarm" and not st["banner"]["acked"]
        assert st["targetRows"][0] == "ais:257000077"             # dangerous first
        classes = driver.execute_script(
            "return document.querySelector('tr[data-key=\"ais:257000077\"]').className")
        assert "alarm" in classes
        assert "unacked" in driver.find_element("id", "alertbar").get_attribute("class")
        shot(driver, tmp_path, "monitor_alarm.png")
        click(driver, "#ack")
        st = wait_js(driver, lambda s: all(a["acked"] for a in s["alarms"] if a["level"] != "caution"),
                     "the alarms acknowledged")
        assert "unacked" not in driver.find_element("id", "alertbar").get_attribute("class")
        away = wire.AisTrackMsg("asv1", sv.t0_utc_s + t_now + 0.2, 257000077, lat, lon, math.degrees(hd) % 360.0,
                                3.0, length_m=8.0, beam_m=3.0, name="RAMMER")
        t0 = time.monotonic()
        pub_msg(keys.ais_track("asv1", 257000077), away)
        wait_js(driver, lambda s: not any(a["id"] == "cpa:ais:257000077" for a in s["alarms"]), "the alarm cleared",
                timeout_s=1.0)
        cleared_s = time.monotonic() - t0
        print(f"CPA alarm raised in the browser {raised_s:.2f} s after the put, cleared {cleared_s:.2f} s after")

        # -- 800x600 and a phone: the header fits, the target list is on screen or one key away
        viewport(driver, 800, 600)
        st = wait_js(driver, lambda s: s["frames"] > 0 and s["drawn"]["targets"], "the page at 800x600")
        time.sleep(0.6)
        assert_header_fits(driver)
        assert driver.execute_script("return document.getElementById('targets-box').getBoundingClientRect().top") < 600
        assert_labels_clear(js_state(driver))
        shot(driver, tmp_path, "monitor_800x600.png")
        viewport(driver, 390, 844, mobile=True)
        time.sleep(0.6)
        assert_header_fits(driver)
        driver.find_element("id", "map").click()
        driver.switch_to.active_element.send_keys("l")            # L: the target list
        time.sleep(0.3)
        top = driver.execute_script("return document.getElementById('targets-box').getBoundingClientRect().top")
        assert 0 <= top < 844 / 2
        shot(driver, tmp_path, "monitor_phone.png")
        click(driver, 'tr[data-key="ais:257000001"]')             # a row brings the chart back, centred on it
        wait_js(driver, lambda s: s["selectedTarget"] == "ais:257000001", "selected on the phone")
        assert driver.execute_script("return document.body.classList.contains('list-only')") is False
        viewport(driver, 1400, 900)

        # -- ages count up in the page from the data's own stamps, with no event carrying them
        time.sleep(0.2)
        a0 = float(panel_value(driver, "fix age").split()[0])
        time.sleep(1.2)
        a1 = float(panel_value(driver, "fix age").split()[0])
        assert a1 >= a0 + 1.0, (a0, a1)

        # -- the node stops: its liveliness token goes and the page says so within the lease
        node.close()
        t0 = time.monotonic()
        st = wait_js(driver, lambda s: any(a["id"] == "node_offline" for a in s["alarms"]), "node offline",
                     timeout_s=3.0)
        assert time.monotonic() - t0 < 3.0
        assert st["banner"]["level"] == "alarm"
        shot(driver, tmp_path, "monitor_offline.png")

        # -- the monitor itself goes away: the page says its link is lost, ages go on counting
        mon.close()
        mon = None
        st = wait_js(driver, lambda s: s["linkLost"] and s["banner"]["id"] == "monitor_link", "monitor link lost",
                     timeout_s=6.0)
        assert "LINK LOST" in driver.find_element("id", "conn").text
        assert "unknown" in panel_value(driver, "liveliness")
        shot(driver, tmp_path, "monitor_link_lost.png")
        assert_no_js_errors(driver)
    finally:
        if mon is not None:
            mon.close()
        if not node.is_closed():
            node.close()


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
            viewport(driver, 1400, 900)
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
            assert "own ship asv2" in driver.find_element("id", "panel").text.lower()
            assert_no_js_errors(driver)
        finally:
            mon.close()
            for t in tokens:
                t.undeclare()


def click_chart(d, east_m, north_m):
    """Click the chart at a world position."""
    canvas = d.find_element("id", "map")
    x, y = d.execute_script("return window.__monitorW2S(arguments[0], arguments[1])", east_m, north_m)
    w, h = d.execute_script("const r=document.getElementById('map').getBoundingClientRect(); return [r.width, r.height]")
    ActionChains(d).move_to_element_with_offset(canvas, int(round(x - w / 2)), int(round(y - h / 2))).click().perform()


def test_operator_commands_from_the_page_reach_the_node(driver, tmp_path):
    """With an operator key: a route picked on the chart, HOLD and resume from the page's buttons
    reach the real node; a goal on land comes back refused, and the node's count of refusals shows."""
    from node_fakes import OPERATOR_KEYS_FILE, SCENE_TOML, loopback_node
    vid = "testboat"
    scene = tmp_path / "monitor-scene.toml"
    scene.write_text(SCENE_TOML)
    with loopback_node(tmp_path, vid) as (node, port), \
            start_monitor({"mode": "client", "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}, [vid],
                          scenario=str(scene), operator_key=OPERATOR_KEYS_FILE) as mon:
        viewport(driver, 1400, 900)
        driver.get(mon.url)
        wait_js(driver, lambda s: s["commands"]["enabled"] and s["vessels"] == [vid] and s["frames"] > 2,
                "the page with commands")
        result = lambda: driver.find_element("id", "cmd-result").text      # noqa: E731
        click(driver, "#cmd-route")
        for e, n in ((20.0, 120.0), (40.0, 170.0)):
            click_chart(driver, e, n)
        wait_js(driver, lambda s: len(s["commands"]["points"]) == 2, "two route points picked")
        driver.switch_to.active_element.send_keys("\ue007")     # Enter sends
        wait_js(driver, lambda s: s["commands"]["last"] and s["commands"]["last"].get("accepted"), "route accepted")
        wps = node.world.route().waypoints_enu_m
        assert len(wps) == 2
        assert wps[0] == pytest.approx((20.0, 120.0), abs=1.0) and wps[1] == pytest.approx((40.0, 170.0), abs=1.0)
        assert "route accepted" in result()
        where = lambda: driver.execute_script(      # noqa: E731
            "const r=document.getElementById('cmd-resume').getBoundingClientRect(); return [r.x, r.y]")
        before = where()
        click(driver, "#cmd-hold")
        wait_js(driver, lambda s: s["commands"]["sent"] == 2 and s["commands"]["last"].get("accepted"), "hold accepted")
        assert "monitor" in node.world.hold_reason
        wait_js(driver, lambda s: s["banner"] is not None, "the HOLD's alarm")
        assert where() == before            # the alarm coming up moved no button under the pointer
        click(driver, "#cmd-resume")
        wait_js(driver, lambda s: s["commands"]["sent"] == 3 and s["commands"]["last"].get("accepted"), "resume")
        assert node.world.hold_reason is None
        # a goal on the rock: signed, sent, refused by the node with its reason, counted, shown
        click(driver, "#cmd-goal")
        click_chart(driver, 150.0, 150.0)
        click(driver, "#cmd-send")
        wait_js(driver, lambda s: s["commands"]["sent"] == 4 and s["commands"]["last"].get("accepted") is False,
                "goal refused")
        assert "REFUSED" in result()
        end = time.monotonic() + 5
        refused = lambda: " ".join(panel_value(driver, "operator requests refused").split())   # noqa: E731 (nbsp)
        while "goal_rejected" not in refused() and time.monotonic() < end:
            time.sleep(0.1)
        assert "goal_rejected 1" in refused()
        shot(driver, tmp_path, "monitor_commands.png")
        assert_no_js_errors(driver)

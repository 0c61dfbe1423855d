"""The closed loop: `asv-autonomy demo harbour` drives the boat to the goal around the moving target."""

import argparse
import io
import json
import threading
from pathlib import Path

import pytest

from asv_autonomy_tools import demo
from asv_autonomy.planning.types import FALLBACKS


def _args(*argv):
    p = argparse.ArgumentParser()
    demo.configure_parser(p)
    return p.parse_args(list(argv))


class _OperatorAtTheMonitor(io.StringIO):
    """The demo's output; once the monitor's address is written, a thread plays the operator at the
    page: reads the session's CSRF token and sends a signed RESUME (harmless while the boat is under
    way) -- the demo's own operator key, in the node's keyring, signs it."""

    def __init__(self):
        super().__init__()
        self.results: dict = {}
        self.thread = None

    def write(self, text):
        if text.startswith("monitor: ") and self.thread is None:
            self.thread = threading.Thread(target=self._operate, args=(text.split()[1],), daemon=True)
            self.thread.start()
        return super().write(text)

    def _operate(self, url):
        import http.client
        from urllib.parse import urlsplit
        u = urlsplit(url)

        def call(method, path, body=None, headers=None):
            c = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
            try:
                c.request(method, path, body, {"Host": u.netloc, **(headers or {})})
                r = c.getresponse()
                return r.status, json.loads(r.read())
            finally:
                c.close()
        try:
            self.results["session"] = call("GET", "/api/session")[1]
            cmd = json.dumps({"action": "resume", "vessel_id": "asv1"}).encode()
            page = {"Origin": f"http://{u.netloc}", "Content-Type": "application/json"}
            self.results["no_token"] = call("POST", "/api/command", cmd, page)
            self.results["resume"] = call("POST", "/api/command", cmd,
                                          {**page, "X-CSRF-Token": self.results["session"]["csrf_token"]})
        except Exception as exc:      # reported by the test's assertions
            self.results["error"] = repr(exc)


@pytest.mark.integration
@pytest.mark.slow
def test_harbour_closed_loop_reaches_goal_without_collision(tmp_path):
    out = _OperatorAtTheMonitor()
    r = demo.run_demo(_args("harbour", "--speedup", "8", "--headless", "--timeout-s", "240",
                               "--monitor-port", "0"), out=out)
    # the demo made an operator key for the run and gave it to the node and the monitor
    out.thread.join(15)
    res = out.results
    assert res["session"]["commands"] and res["session"]["key_id"] == "demo-operator", res
    assert res["no_token"][0] == 403, res
    assert res["resume"][0] == 200 and res["resume"][1]["accepted"], res
    key_line = next(ln for ln in out.getvalue().splitlines() if ln.startswith("operator key: "))
    assert not Path(key_line.split()[2]).exists()          # gone with the run's temporary directory
    assert r["arrived"], r
    assert r["collisions"] == 0 and r["groundings"] == 0
    assert r["min_distance_target_m"]["boat-1"] > r["safety_radius_m"]
    assert r["min_distance_land_m"] > 0.0
    assert r["replans"] >= 2 and r["plans_followed"] >= 2 and r["setpoints"] > 50
    assert r["encounters"] and r["encounters"][0]["target"] == "boat-1"
    # sailed as planned: no stop on the way, on time within 15 %, engaged once and held at the goal
    assert r["stops"] == [] and r["sailed_s"] <= 1.15 * r["planned_s"]
    assert r["mode_changes"] <= 2 and r["rejected"] == {}
    # The monitor saw the run through the wire contract only.
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("monitor: http://127.0.0.1:")
    assert any("node=tracking" in ln and "mode=GUIDED" in ln for ln in lines)
    text = demo.format_report(r)
    assert "arrived:              yes" in text and "collisions:           0" in text
    assert "plans found only by relaxing a rule (or escapes): " in text
    assert set(r["planner"]["fallback_plans"]) <= set(FALLBACKS)
    json.dumps(r)      # the report is JSON-serialisable (--out)


def test_a_stall_report_goes_beside_the_node_log():
    from pathlib import Path
    assert demo.stacks_path("out/failures/run.log.gz") == Path("out/failures/run.stacks.txt")
    assert demo.stacks_path("node.log") == Path("node.stacks.txt")


def test_bad_speedup_and_unknown_scene_are_clean_errors():
    assert demo.main(_args("harbour", "--speedup", "0")) == 2
    assert demo.main(_args("no-such-scene")) == 2


def test_node_log_capture_keeps_info_off_a_warning_console(tmp_path, capsys):
    """--node-log writes the package's INFO records, stamped with simulated time, to a file; the
    console still gets only what it got before (warnings), and closing restores the logger."""
    import gzip
    import logging
    import re
    import time

    lg = logging.getLogger("asv_autonomy")
    before = (lg.level, lg.propagate, list(lg.handlers))
    console = logging.StreamHandler()          # stands in for the CLI's basicConfig handler (stderr)
    root = logging.getLogger()
    old_root_level = root.level
    root.addHandler(console)
    root.setLevel(logging.WARNING)
    try:
        cap = demo.capture_log(tmp_path / "node.log.gz", lambda: 42.5)
        child = logging.getLogger("asv_autonomy.node.replanner")
        child.info("discarding plan p-7: invalid against newer snapshot")
        child.warning("planning failed: no_solution")
        child.debug("not wanted anywhere")
        cap.close()
        child.info("after close: nowhere")
    finally:
        root.removeHandler(console)
        root.setLevel(old_root_level)
    text = gzip.open(tmp_path / "node.log.gz", "rt").read().splitlines()
    assert [re.sub(r"utc=[0-9.]+ ", "", line) for line in text] == [
        "t=42.50 INFO asv_autonomy.node.replanner: discarding plan p-7: invalid against newer snapshot",
        "t=42.50 WARNING asv_autonomy.node.replanner: planning failed: no_solution"]
    utc = float(re.search(r"utc=([0-9.]+)", text[0]).group(1))
    assert abs(utc - time.time()) < 60.0
    err = capsys.readouterr().err
    assert "planning failed: no_solution" in err and "discarding plan" not in err and "after close" not in err
    assert (lg.level, lg.propagate, list(lg.handlers)) == before


def test_a_recording_header_names_the_scene_and_the_settings_the_node_ran_with(tmp_path):
    meta = demo._record_meta(_args("harbour", "--speedup", "4", "--alpha", "0.3", "--seed", "7"))
    assert meta == {"scenario": "harbour", "vessel_id": meta["vessel_id"], "speedup": 4.0, "alpha": 0.3,
                    "seed": 7}
    f = tmp_path / "x.toml"
    f.write_text("")
    meta = demo._record_meta(_args(str(f)))
    assert meta["scenario"] == str(f.resolve()) and meta["alpha"] is None    # a file: by absolute path
    json.dumps(meta)


@pytest.mark.integration
@pytest.mark.slow
def test_an_autopilot_that_ignores_its_setpoints_raises_an_alarm_and_is_held():
    """The simulated autopilot takes no GUIDED setpoints (--ignore-setpoints): the node sees no
    headway while its plans ask for way, says so (alarm) and commands HOLD."""
    r = demo.run_demo(_args("harbour", "--speedup", "8", "--headless", "--no-monitor", "--timeout-s", "30",
                            "--sim-option=--ignore-setpoints"), out=io.StringIO())
    assert r["planner"]["not_following_alarms"] >= 1, r
    assert r["vehicle_holds"] >= 1 and not r["arrived"] and r["collisions"] == 0, r

"""Signing that cannot fail silently: a key mismatch is an alarm with a reason; `run` refuses a key
it cannot trust and warns when unsigned; a captured signed frame replayed on a new connection is
refused by the node's link and by the simulator.  Against ArduPilot SITL too when it is here."""

from __future__ import annotations

import argparse
import logging
import os
import socket
import time

import pytest

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.dialect import mavlink2
from asv_autonomy.mavlink.link import MavlinkLink
from asv_autonomy.mavlink.signing import setup_signing
from sim_bridge.autopilot import AutopilotConfig, SimAutopilot
from sim_bridge.clock import SimClock
from sim_bridge.vessel import VesselState

pytestmark = pytest.mark.integration
KEY, WRONG = b"\x11" * 32, b"\x22" * 32


def _wait(pred, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not pred():
        time.sleep(0.05)
    return pred()


def _sim(key):
    return SimAutopilot(SimClock.start_now(4.0), Datum(59.9, 10.7), VesselState(0.0, 0.0),
                        config=AutopilotConfig(ekf_delay_s=1.0, boot_s=0.5), signing_key=key).start()


def test_key_mismatch_is_an_alarm_with_a_reason(caplog):
    ap = _sim(KEY)
    wrong = MavlinkLink(ap.url(), signing_key=WRONG, signing_alarm_s=1.0)
    right = MavlinkLink(ap.url(), signing_key=KEY, signing_alarm_s=1.0)
    try:
        with caplog.at_level(logging.ERROR, logger="asv_autonomy.mavlink.link"):
            wrong.start()
            right.start()
            assert _wait(lambda: wrong.signing_alarm is not None, 6.0)
            assert right.wait_autopilot(5.0)
        st = wrong.status()
        assert st["connected"] and not st["autopilot_alive"] and "key mismatch" in st["signing_alarm"]
        assert st["dropped"]["bad_signature"] > 0
        assert any("signing key mismatch" in r.getMessage() for r in caplog.records)
        assert right.status()["signing_alarm"] is None
    finally:
        wrong.close()
        right.close()
        ap.stop()


def _capture_signed_frame(key, link_id=1):
    """A genuinely signed COMMAND_LONG (ARM) as an eavesdropper records it."""
    class Sink:
        def __init__(self):
            self.buf = b""

        def write(self, b):
            self.buf += b
    sink = Sink()
    mav = mavlink2.MAVLink(sink, srcSystem=1, srcComponent=191)
    setup_signing(mav, key, link_id=link_id)
    mav.send(mav.command_long_encode(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    mav.send(mav.command_long_encode(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    return sink.buf


def test_simulator_refuses_a_signed_arm_replayed_on_a_new_connection():
    ap = _sim(KEY)
    try:
        frames = _capture_signed_frame(KEY)
        first = socket.create_connection(("127.0.0.1", ap.ports[0]))
        first.sendall(frames[: len(frames) // 2])            # the genuine command, on its own connection
        assert _wait(lambda: ap.good_signatures + sum(c.mav.signing.goodsig_count for c in ap._clients) >= 1, 3.0)
        first.close()
        time.sleep(0.3)
        before = ap.rx_counts.get("COMMAND_LONG", 0)
        second = socket.create_connection(("127.0.0.1", ap.ports[0]))
        second.sendall(frames[: len(frames) // 2])           # the same bytes, replayed on a new connection
        time.sleep(0.5)
        second.close()
        assert ap.rx_counts.get("COMMAND_LONG", 0) == before     # refused, as ArduPilot does
    finally:
        ap.stop()


def test_node_link_refuses_replayed_autopilot_frames_after_a_reconnect():
    """The node's link remembers the newest timestamp of each signing stream across reconnects."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]

    class Sink:
        buf = b""

        def write(self, b):
            Sink.buf += b
    ap = mavlink2.MAVLink(Sink(), srcSystem=1, srcComponent=1)
    setup_signing(ap, KEY, link_id=0)
    ap.send(ap.heartbeat_encode(mavlink2.MAV_TYPE_SURFACE_BOAT, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0))
    hb = Sink.buf
    link = MavlinkLink(f"tcp:127.0.0.1:{port}", signing_key=KEY, heartbeat_timeout_s=60).start()
    try:
        c1, _ = srv.accept()
        c1.sendall(hb)
        assert _wait(lambda: link.autopilot_alive, 3.0)
        c1.close()                                    # the link drops and reconnects
        c2, _ = srv.accept()
        n = link.rx_count
        c2.sendall(hb)                                # an eavesdropper replays the recorded heartbeat
        time.sleep(0.5)
        assert link.rx_count == n and not link.autopilot_alive
        c2.close()
    finally:
        link.close()
        srv.close()


def _run_main(tmp_path, mavlink: str, capsys):
    from asv_autonomy.node import app
    from node_fakes import SCENE_TOML
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE_TOML)
    cfg = tmp_path / "node.toml"
    cfg.write_text(f'[node]\nscenario = "{scene}"\n[publish]\nrisk_map = false\n[mavlink]\nurl = "tcp:127.0.0.1:1"\n{mavlink}\n')
    p = argparse.ArgumentParser()
    app.configure_parser(p)
    return app.main(p.parse_args(["--config", str(cfg), "--check-config"]))


@pytest.mark.parametrize("what", ["missing", "0644", "directory", "empty"])
def test_run_refuses_a_key_it_cannot_trust_without_a_traceback(tmp_path, capsys, caplog, what):
    key = tmp_path / "k.key"
    if what == "0644":
        key.write_text("secret\n")
        key.chmod(0o644)
    elif what == "directory":
        key.mkdir()
    elif what == "empty":
        key.write_text("")
        key.chmod(0o600)
    with caplog.at_level(logging.ERROR):
        rc = _run_main(tmp_path, f'signing_key_file = "{key}"', capsys)
    assert rc == 2
    assert "Traceback" not in capsys.readouterr().err
    assert any("signing_key_file" in r.getMessage() for r in caplog.records)


def test_run_warns_loudly_when_unsigned(tmp_path, capsys, caplog):
    with caplog.at_level(logging.WARNING):
        rc = _run_main(tmp_path, "", capsys)
    assert rc == 0
    assert any("MAVLINK SIGNING IS OFF" in r.getMessage() for r in caplog.records)


# --------------------------------------------------------------------------- ArduPilot SITL
def _sitl_script():
    from pathlib import Path
    env = os.environ.get("ASV_ARDUPILOT_SITL")
    if env:
        return env
    p = Path(__file__).resolve().parents[3] / "shared/sitl/start-sitl.sh"
    return str(p) if p.exists() else None


@pytest.mark.slow
def test_ardupilot_sitl_serial1_refuses_a_wrong_key_and_the_node_link_says_so(tmp_path):
    """SITL instance 6: signing set up over SERIAL0 (trusted), the node's link on SERIAL1 with the
    right key hears authentic heartbeats; with a wrong key on SERIAL2 it raises the alarm."""
    import subprocess
    script = _sitl_script()
    if script is None:
        pytest.skip("ArduPilot SITL not found ($ASV_ARDUPILOT_SITL or ../shared/sitl/start-sitl.sh)")
    proc = subprocess.Popen([script, "--wipe", "--instance", "6", "--speedup", "5", "--workdir", str(tmp_path)],
                            stdout=subprocess.DEVNULL, stderr=open(tmp_path / "sitl.log", "w"))
    serial0 = right = wrong = None
    try:
        serial0 = MavlinkLink("tcp:127.0.0.1:5820", name="serial0", reconnect_period_s=0.3).start()
        assert serial0.wait_autopilot(60.0), (tmp_path / "sitl.log").read_text()[-2000:]
        ts, mav = int((time.time() - 1420070400) * 1e5), serial0.mav
        serial0.send(mav.setup_signing_encode(*serial0.targets(), KEY, ts))
        time.sleep(1.0)
        right = MavlinkLink("tcp:127.0.0.1:5822", signing_key=KEY, signing_alarm_s=2.0, name="serial1").start()
        wrong = MavlinkLink("tcp:127.0.0.1:5823", signing_key=WRONG, signing_alarm_s=2.0, name="serial2").start()
        assert right.wait_autopilot(15.0)
        assert _wait(lambda: wrong.signing_alarm is not None, 15.0), wrong.status()
        assert "key mismatch" in wrong.signing_alarm and right.signing_alarm is None
    finally:
        for lk in (wrong, right, serial0):
            if lk is not None:
                lk.close()
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()

"""Mission protocol client against the simulated ArduPilot autopilot over real loopback TCP."""

import math
import threading
import time

import pytest

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.link import LinkDown, MavlinkLink
from asv_autonomy.mavlink.mission import MAV_CMD_NAV_WAYPOINT, MissionItem, missions_match, plan_to_mission
from asv_autonomy.mavlink.protocol import MissionClient, MissionError
from asv_autonomy.mavlink.signing import load_key, write_key
from asv_autonomy.mavlink.synthetic import arc_curve, plan_from_curve
from sim_bridge.autopilot import AutopilotConfig, SimAutopilot
from sim_bridge.clock import SimClock
from sim_bridge.vessel import VesselState

pytestmark = pytest.mark.integration
DATUM = Datum(59.4, 10.5)


def _sim(**cfg):
    key = cfg.pop("signing_key", None)
    conf = AutopilotConfig(**{"ekf_delay_s": 0.5, "boot_s": 0.2, **cfg})
    return SimAutopilot(SimClock.start_now(4.0), DATUM, VesselState(0.0, -40.0), config=conf, signing_key=key).start()


def _mission(n_pts=300, sweep=math.pi / 2):
    return plan_to_mission(plan_from_curve(arc_curve(40.0, sweep, n_pts), 2.0), DATUM,
                           home_lat_lon_deg=DATUM.to_wgs84(0.0, -40.0))


def _wait(pred, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    raise AssertionError("condition not met in time")


@pytest.fixture
def sim():
    ap = _sim()
    try:
        yield ap
    finally:
        ap.stop()


@pytest.fixture
def link(sim):
    lk = MavlinkLink(sim.url(), heartbeat_timeout_s=1.5).start()
    try:
        assert lk.wait_autopilot(5.0)
        _wait(lambda: sim.snapshot()["ekf_ready"], 5.0)
        yield lk
    finally:
        lk.close()


def test_target_ids_from_heartbeat_and_own_heartbeat_is_onboard_controller(sim, link):
    assert (link.target_system, link.target_component) == (1, 1)
    hb = link.last["HEARTBEAT"]
    assert hb.type == 11 and hb.autopilot == 3
    _wait(lambda: sim.rx_counts.get("HEARTBEAT", 0) >= 1, 3.0)   # we send ours


def test_upload_then_readback_equal(sim, link):
    mc = MissionClient(link)
    m = _mission()
    rep = mc.upload(m.items)
    # ArduPilot requests with the deprecated MISSION_REQUEST; we must answer it.
    assert rep.requests_deprecated == len(m.items) and rep.requests_int == 0
    back = mc.download()
    assert missions_match(m.items, back) is None
    assert all(it.frame == 3 for it in back[1:] if it.command == MAV_CMD_NAV_WAYPOINT)
    # MISSION_CURRENT.total counts items without home.
    time.sleep(0.6)
    assert link.last["MISSION_CURRENT"].total == len(m.items) - 1


def test_upload_with_request_int_autopilot():
    ap = _sim(request_int=True)
    try:
        with MavlinkLink(ap.url()) as lk:
            assert lk.wait_autopilot(5.0)
            m = _mission()
            rep = MissionClient(lk).upload_verified(m.items)
            assert rep.requests_int == len(m.items) and rep.requests_deprecated == 0
    finally:
        ap.stop()


def test_readback_mismatch_detected(sim, link):
    mc = MissionClient(link)
    m = _mission()
    mc.upload(m.items)
    # Corrupt one stored item behind the client's back: the comparison must notice.
    with sim._lock:
        it = sim.items[2]
        sim.items[2] = MissionItem(it.seq, it.command, it.frame, it.param1, it.param2, it.param3, it.param4,
                                   it.x + 500, it.y, it.z)
    diff = missions_match(m.items, mc.download())
    assert diff is not None and "seq 2" in diff


def test_rejection_surfaced_by_name(sim, link):
    mc = MissionClient(link)
    home = MissionItem(0, MAV_CMD_NAV_WAYPOINT)
    too_many = [home] + [MissionItem(i, MAV_CMD_NAV_WAYPOINT, x=594000000 + i, y=105000000) for i in range(1, 800)]
    with pytest.raises(MissionError) as ei:
        mc.upload(too_many)
    assert ei.value.code == "MAV_MISSION_NO_SPACE"


def test_clear_all_refused_in_auto(sim, link):
    mc = MissionClient(link)
    mc.upload_verified(_mission().items)
    assert mc.arm() == "MAV_RESULT_ACCEPTED"
    assert mc.set_mode(10) == "MAV_RESULT_ACCEPTED"
    assert mc.clear() == "MAV_MISSION_ERROR"
    assert sim.snapshot()["items"] > 1
    assert mc.set_mode(4) == "MAV_RESULT_ACCEPTED"
    assert mc.clear() == "MAV_MISSION_ACCEPTED"


def test_link_cut_during_upload_completes_after_return(sim, link):
    mc = MissionClient(link)
    m = _mission(600, math.pi)   # a longer mission
    assert len(m.items) >= 6
    cut = {"done": False}

    def hook(seq):
        if seq == 3 and not cut["done"]:
            cut["done"] = True
            sim.cut_links(1.0)
    sim.on_upload_item = hook
    epoch0 = link.epoch
    rep = mc.upload_verified(m.items, attempts=4, link_wait_s=10.0)
    assert cut["done"]
    assert rep.attempts >= 2
    assert link.epoch > epoch0 and link.disconnects >= 1
    assert missions_match(m.items, mc.download()) is None


def test_upload_raises_linkdown_when_cut(sim, link):
    sim.on_upload_item = lambda seq: sim.cut_links(2.0) if seq == 2 else None
    with pytest.raises((LinkDown, MissionError)):
        MissionClient(link, retries=1).upload(_mission().items)


def test_heartbeat_loss_detected_and_epoch_grows(sim, link):
    e0 = link.epoch
    sim.cut_links(1.0)
    end = time.monotonic() + 1.0
    while time.monotonic() < end and link.autopilot_alive:
        time.sleep(0.02)
    assert not link.autopilot_alive
    assert link.wait_autopilot(6.0)
    assert link.epoch == e0 + 1
    assert link.heartbeat_losses >= 1


def test_signed_link_works_and_everything_sent_is_signed(tmp_path):
    key = write_key(tmp_path / "key.hex")
    assert load_key(tmp_path / "key.hex") == key
    ap = _sim(signing_key=key)
    try:
        with MavlinkLink(ap.url(), signing_key=key) as lk:
            assert lk.wait_autopilot(5.0)
            MissionClient(lk).upload_verified(_mission().items)
            time.sleep(0.3)
        time.sleep(0.3)
        assert ap.dropped_total == {"bad_signature": 0, "unsigned": 0}
        assert ap.good_signatures > len(_mission().items)
        assert lk.dropped == {"bad_signature": 0, "unsigned": 0}
    finally:
        ap.stop()


def test_wrongly_signed_input_is_dropped_and_counted(tmp_path):
    ours = write_key(tmp_path / "ours.hex")
    theirs = write_key(tmp_path / "theirs.hex")
    ap = _sim(signing_key=theirs)
    try:
        with MavlinkLink(ap.url(), signing_key=ours) as lk:
            assert not lk.wait_autopilot(0.8)          # their heartbeats (4 per second here) are dropped
            assert lk.dropped["bad_signature"] > 0
            assert "HEARTBEAT" not in lk.last
        time.sleep(0.2)
        assert ap.dropped_total["bad_signature"] > 0    # and ours are dropped there
    finally:
        ap.stop()


def test_unsigned_input_is_dropped_and_counted(tmp_path):
    key = write_key(tmp_path / "k.hex")
    ap = _sim()                                         # autopilot does not sign
    try:
        with MavlinkLink(ap.url(), signing_key=key) as lk:
            assert not lk.wait_autopilot(0.8)
            assert lk.dropped["unsigned"] > 0 and lk.dropped["bad_signature"] == 0
    finally:
        ap.stop()


def test_udpout_link_to_simulated_autopilot():
    ap = SimAutopilot(SimClock.start_now(4.0), DATUM, VesselState(0.0, -40.0),
                      config=AutopilotConfig(ekf_delay_s=0.5, boot_s=0.2), ports=(), udp_ports=(0,)).start()
    try:
        with MavlinkLink(f"udpout:127.0.0.1:{ap.udp_ports[0]}", heartbeat_timeout_s=1.5) as lk:
            assert lk.wait_autopilot(5.0)
            assert (lk.target_system, lk.target_component) == (1, 1)
            m = _mission()
            rep = MissionClient(lk).upload_verified(m.items)
            assert rep.attempts == 1 and ap.snapshot()["items"] == len(m.items)
    finally:
        ap.stop()


def test_udpin_link_hears_autopilot_and_replies_to_it():
    """A listening link learns its peer from the first datagram (as with an autopilot
    or router configured to send to us)."""
    import socket
    import threading
    from asv_autonomy.mavlink.dialect import mavlink2
    from asv_autonomy.interfaces.zenoh_util import free_port

    port = free_port()
    lk = MavlinkLink(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=1.0).start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)

    class _F:
        def write(self, b):
            sock.sendto(b, ("127.0.0.1", port))
    fake = mavlink2.MAVLink(_F(), srcSystem=7, srcComponent=1)
    stop = threading.Event()
    acks = []

    def autopilot():
        parser = mavlink2.MAVLink(None)
        while not stop.is_set():
            fake.send(fake.heartbeat_encode(11, 3, 0, 0, 3))
            try:
                data, _ = sock.recvfrom(4096)
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "COMMAND_LONG":
                        acks.append(m.command)
                        fake.send(fake.command_ack_encode(m.command, 0))
            except socket.timeout:
                pass
    t = threading.Thread(target=autopilot, daemon=True)
    t.start()
    try:
        assert lk.wait_autopilot(3.0) and lk.target_system == 7
        assert MissionClient(lk).set_mode(4) == "MAV_RESULT_ACCEPTED"
        assert acks == [176]
        stop.set()
        t.join(2)
        end = time.monotonic() + 3.0
        while lk.autopilot_alive and time.monotonic() < end:
            time.sleep(0.05)
        assert not lk.autopilot_alive and lk.heartbeat_losses == 1
    finally:
        stop.set()
        lk.close()
        sock.close()


def test_verified_upload_waiting_for_a_dead_link_can_be_aborted():
    """A hold must never wait behind an upload retrying against a dead link."""
    from asv_autonomy.interfaces.zenoh_util import free_port
    with MavlinkLink(f"tcp:127.0.0.1:{free_port()}") as lk:        # nobody listens there
        t0 = time.monotonic()
        with pytest.raises(MissionError) as ei:
            MissionClient(lk).upload_verified(_mission().items, attempts=3, link_wait_s=10.0,
                                              should_abort=lambda: time.monotonic() - t0 > 0.3)
        assert ei.value.code == "aborted"
        assert time.monotonic() - t0 < 1.5
        with pytest.raises(MissionError) as ei:
            MissionClient(lk).upload_verified(_mission().items, attempts=2, link_wait_s=0.2)
        assert ei.value.code == "no_autopilot"


def test_signing_timestamp_is_kept_at_wall_clock_and_never_goes_back():
    """pymavlink adds one per packet: on a quiet link the timestamp falls behind real time
    and a rebooted peer would refuse the stream as too old."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from asv_autonomy.mavlink.signing import keep_timestamp_current, setup_signing, signing_timestamp

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    setup_signing(mav, b"k" * 32)
    mav.signing.timestamp -= 10 * 60 * 100_000          # ten minutes behind (a long quiet link)
    keep_timestamp_current(mav)
    assert abs(mav.signing.timestamp - signing_timestamp()) < 5 * 100_000
    ahead = signing_timestamp() + 3_600 * 100_000        # already ahead (used on a previous stream)
    mav.signing.timestamp = ahead
    keep_timestamp_current(mav)
    assert mav.signing.timestamp == ahead


def test_supervisor_survives_the_link_dropping_between_its_check_and_its_heartbeat():
    """The link can go down between 'connected?' and the heartbeat send; the supervisor thread
    (the link's watchdog: heartbeats out, heartbeat loss in) once died of that LinkDown."""
    from asv_autonomy.interfaces.zenoh_util import free_port

    class RacyLink(MavlinkLink):
        connected = True               # says "connected" - but there is no socket behind it

    lk = RacyLink(f"tcp:127.0.0.1:{free_port()}")       # never started, never connected
    lk._send_heartbeat()                                # no LinkDown escapes
    lk.autopilot_alive = True
    lk.last_rx_s["HEARTBEAT"] = time.monotonic() - 10.0
    t = threading.Thread(target=lk._supervisor_loop, daemon=True)
    t.start()
    try:
        time.sleep(0.3)
        assert t.is_alive()
        assert lk.autopilot_alive is False and lk.heartbeat_losses == 1     # the watchdog still works
    finally:
        lk._stop.set()
        t.join(2.0)

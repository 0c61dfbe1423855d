"""`asv-autonomy plan RUN.jsonl.gz --at T`: one moment of a recorded run re-planned
(experiments/replay_plan.py).  The recordings here are written by hand, message by message, the
way `demo --record` writes them, so what the node saw at each time is known exactly."""

import gzip
import json
from dataclasses import replace

import numpy as np
import pytest

from asv_autonomy_tools import cli
from asv_autonomy_tools.experiments.replay_plan import ReplayError, replay_point
from asv_autonomy.planning.settings import parse_overrides, parse_section_overrides
from asv_autonomy.monitor.record import FORMAT, VERSION
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.scenario import load_scenario

EPOCH = 1.8e9          # the simulated clock's epoch (UTC s)
K = 4.0                # speed-up: sim time t is stamped EPOCH + t and arrives at wall EPOCH + t / K
VID = "asv1"
MMSI = 257000001


@pytest.fixture(scope="module")
def harbour_plan():
    """A real plan of the harbour scene at t = 0 (what the node would have published first)."""
    from asv_autonomy.planning import pipeline
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.risk.model import load_risk_model
    sc = load_scenario("harbour")
    snap = sc.snapshot(0.0)
    snap = replace(snap, targets=())                            # traffic comes from the recording
    plan = pipeline.plan(snap, PlannerSettings.from_dict(sc.planner, alpha=0.5), load_risk_model(), seed=0)
    return sc, plan


def _record(key, msg, t_sim):
    utc = EPOCH + t_sim / K + 0.002                     # 2 ms of delivery
    return {"t": round(utc - EPOCH, 6), "utc": utc, "ch": "data", "key": key, "kind": "put",
            "enc": "application/json", "text": wire.encode(msg).decode()}


def _own_at(plan, t):
    tr = plan.trajectory
    e, n = np.interp(t, tr.t_s, tr.east_m), np.interp(t, tr.t_s, tr.north_m)
    spd = float(np.interp(t, tr.t_s, tr.speed_mps))
    hd = float(np.interp(t, tr.t_s, np.unwrap(tr.heading_rad)))
    return float(e), float(n), spd, hd


def write_recording(path, sc, plan, *, epoch_in_header=True, target_enu=None, until_s=30.0):
    """Own ship sails ``plan`` (a sample every 0.5 s); the plan is published at t = 0.5 s; one
    AIS target lies still at ``target_enu`` (default: far off in a corner of the chart)."""
    from asv_autonomy.node.app import plan_to_msg
    from asv_autonomy.node.clock import ScaledClock
    from asv_autonomy.node.replanner import ServedPlan
    header = {"scenario": "harbour", "vessel_id": VID, "speedup": K, "alpha": 0.5, "seed": 3,
              "format": FORMAT, "version": VERSION, "started_utc_s": EPOCH}
    if epoch_in_header:
        header["clock_epoch_utc_s"] = EPOCH
    dat = sc.datum
    te, tn = target_enu if target_enu is not None else (150.0, 5.0)
    recs = []
    # the demo node's plan clock starts at the first own-ship stamp (sim t = 0): plan time = sim time
    clock = ScaledClock(EPOCH, 1.0, lambda: EPOCH)
    for k in range(int(until_s / 0.5) + 1):
        t = 0.5 * k
        e, n, spd, hd = _own_at(plan, t)
        lat, lon = dat.to_wgs84(e, n)
        recs.append(_record(keys.ownship_state(VID), wire.OwnShipStateMsg(
            VID, EPOCH + t, float(lat), float(lon), float(np.degrees(hd) % 360), spd), t))
        if k % 2 == 0:
            lat, lon = dat.to_wgs84(te, tn)
            recs.append(_record(keys.ais_track(VID, MMSI), wire.AisTrackMsg(
                VID, EPOCH + t, MMSI, float(lat), float(lon), 0.0, 0.0, length_m=8.0, beam_m=3.0), t))
        if k == 1:
            served = ServedPlan(plan, None, "initial", 1, "initial", 0.5)
            recs.append(_record(keys.plan(VID), plan_to_msg(served, VID, clock, dat, 200), t))
    with gzip.open(path, "wt") as f:
        f.write(json.dumps(header) + "\n")
        for r in recs:
            f.write(json.dumps(r) + "\n")
    return path


def test_the_world_at_t_is_what_the_node_had_received_by_then(tmp_path, harbour_plan):
    sc, plan = harbour_plan
    rec = write_recording(tmp_path / "run.jsonl.gz", sc, plan)
    p10 = replay_point(rec, 10.0)
    o = p10.snapshot.ownship
    e, n, _, _ = _own_at(plan, 10.0)
    assert np.hypot(o.east_m - e, o.north_m - n) < 1.0     # the sample of 9.5 s, carried on to 10 s
    # the sample stamped 10 s arrived 2 ms wall (8 ms simulated) after T: not yet received
    assert p10.fed["ownship"] == 20 and p10.fed["ais"] == 10 and p10.fed["plan"] == 1
    (tgt,) = p10.snapshot.targets
    assert tgt.track_id == f"ais:{MMSI}" and abs(tgt.east_m - 150.0) < 0.01 and abs(tgt.north_m - 5.0) < 0.01
    # nothing recorded after T is used: 5 s later the boat is metres further along
    p15 = replay_point(rec, 15.0)
    e15, n15, _, _ = _own_at(plan, 15.0)
    o15 = p15.snapshot.ownship
    assert np.hypot(o15.east_m - e15, o15.north_m - n15) < 1.0 and np.hypot(o15.east_m - o.east_m,
                                                                           o15.north_m - o.north_m) > 3.0
    # the followed plan comes back from its message, and is the replanner's reference
    f = p10.followed
    assert f.plan_id == plan.plan_id and f.speed_fraction == 1.0
    assert np.allclose(f.waypoints_enu_m, plan.waypoints_enu_m, atol=0.01)
    assert np.allclose(p10.snapshot.reference_path_enu_m, plan.waypoints_enu_m, atol=0.01)
    assert p10.next_msg is None                                   # the node published no plan after T


def test_the_clock_epoch_is_recovered_from_the_messages_of_an_older_recording(tmp_path, harbour_plan):
    sc, plan = harbour_plan
    # (away from a sample's arrival: the estimate carries the delivery latency, milliseconds)
    new = replay_point(write_recording(tmp_path / "a.jsonl.gz", sc, plan), 12.2)
    old = replay_point(write_recording(tmp_path / "b.jsonl.gz", sc, plan, epoch_in_header=False), 12.2)
    a, b = new.snapshot.ownship, old.snapshot.ownship
    assert abs(a.east_m - b.east_m) < 0.1 and abs(a.north_m - b.north_m) < 0.1
    assert new.fed == old.fed


def test_the_followed_plan_is_rechecked_against_the_traffic_at_t(tmp_path, harbour_plan, capsys):
    sc, plan = harbour_plan
    # an anchored boat on the plan's path, 8 s ahead of where the own ship is at T = 10 s
    e, n, _, _ = _own_at(plan, 18.0)
    rec = write_recording(tmp_path / "blocked.jsonl.gz", sc, plan, target_enu=(e, n))
    out = tmp_path / "out"
    rc = cli.main(["plan", str(rec), "--at", "10", "--out", str(out), "--no-png"])
    text = capsys.readouterr().out
    assert f"followed plan {plan.plan_id}" in text and "INVALID: target" in text
    assert rc == 0, text                                           # and a new plan goes around it
    doc = json.loads((out / "plan.json").read_text())
    tr = doc["trajectory"]
    east, north = np.array(tr["east_m"]), np.array(tr["north_m"])
    o = replay_point(rec, 10.0).snapshot.ownship
    assert np.hypot(east[0] - o.east_m, north[0] - o.north_m) < 0.5     # it starts where the boat is at T
    assert not np.any(sc.chart.is_land(east, north))
    assert np.min(np.hypot(east - e, north - n)) > sc.limits.safety_radius_m
    assert doc["replay"]["at_s"] == 10.0 and doc["replay"]["followed_plan"] == plan.plan_id
    # with the path clear the same plan is still valid
    clear = write_recording(tmp_path / "clear.jsonl.gz", sc, plan)
    assert cli.main(["plan", str(clear), "--at", "10", "--out", str(out), "--no-png"]) == 0
    assert "still valid" in capsys.readouterr().out


def test_bad_requests_are_clean_errors(tmp_path, harbour_plan, capsys):
    sc, plan = harbour_plan
    rec = write_recording(tmp_path / "run.jsonl.gz", sc, plan)
    assert cli.main(["plan", str(rec), "--out", str(tmp_path / "o")]) == 2          # no --at
    assert "--at" in capsys.readouterr().err
    assert cli.main(["plan", str(rec), "--at", "10", "--set", "planner.no_such_key=1",
                     "--out", str(tmp_path / "o")]) == 2
    assert "no_such_key" in capsys.readouterr().err
    assert cli.main(["plan", "harbour", "--at", "10", "--out", str(tmp_path / "o")]) == 2   # not a recording
    assert "recording" in capsys.readouterr().err
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format": "something else"}\n')
    assert cli.main(["plan", str(bad), "--at", "1", "--out", str(tmp_path / "o")]) == 2
    assert "not an asv-autonomy-recording" in capsys.readouterr().err
    with pytest.raises(ReplayError, match="no own-ship"):
        replay_point(rec, 0.0)                                     # before the first sample arrived
    with pytest.raises(ReplayError, match=">= 0"):
        replay_point(rec, float("nan"))
    assert parse_overrides(["planner.alpha=0.3", "stall_iterations=0", "rewire=true"]) == {
        "alpha": 0.3, "stall_iterations": 0, "rewire": True}
    with pytest.raises(ValueError, match="planner.KEY=VALUE"):
        parse_overrides(["alpha"])
    with pytest.raises(ValueError, match="not a section"):
        parse_overrides(["replan.executor=process"])         # not the planner's
    assert parse_section_overrides(["replan.executor=process", "alpha=0.2", "planner.rewire=false"]) == {
        "planner": {"alpha": 0.2, "rewire": False}, "replan": {"executor": "process"}}


def test_the_replay_runs_the_node_with_the_demos_set_and_its_own(tmp_path, harbour_plan):
    """A demo run with --set is replayed with the same node settings (its recording's header keeps
    them), and `plan --set ingest.KEY=VALUE` changes them further."""
    import argparse
    from asv_autonomy_tools import demo
    sc, plan = harbour_plan
    p = argparse.ArgumentParser()
    demo.configure_parser(p)
    meta = demo._record_meta(p.parse_args(["harbour", "--set", "ingest.track_filter=false"]), EPOCH)
    assert meta["node_set"] == ["ingest.track_filter=false"]
    assert "node_set" not in demo._record_meta(p.parse_args(["harbour"]), EPOCH)
    rec = write_recording(tmp_path / "run.jsonl.gz", sc, plan)
    assert replay_point(rec, 5.0).config.ingest.track_filter is True           # the default
    lines = gzip.open(rec, "rt").read().splitlines()
    header = {**json.loads(lines[0]), "node_set": meta["node_set"]}
    with gzip.open(tmp_path / "set.jsonl.gz", "wt") as f:
        f.write("\n".join([json.dumps(header)] + lines[1:]) + "\n")
    point = replay_point(tmp_path / "set.jsonl.gz", 5.0, node_sets=["ingest.radar_position_sigma_m=4"])
    ing = point.config.ingest
    assert ing.track_filter is False and ing.radar_position_sigma_m == 4.0
    with pytest.raises(ValueError, match="ingest.no_such"):
        replay_point(rec, 5.0, node_sets=["ingest.no_such=1"])

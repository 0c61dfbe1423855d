"""Encounter templates and the safety campaign (`asv-autonomy bench safety`)."""

from __future__ import annotations

import argparse
import gzip
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from asv_autonomy_tools.experiments import bench_safety, encounters as enc
from asv_autonomy.scenario import load_scenario, parse_scenario


def _unavoided_cpa_m(sc) -> float:
    """Closest approach if the own ship sails straight at cruise speed after the nominal
    start-up delay and nobody manoeuvres (targets follow their routes, as in the simulator)."""
    from sim_bridge.traffic import TrafficModel
    model = TrafficModel.from_scenario(sc)
    L = math.hypot(sc.goal.east_m - sc.start.east_m, sc.goal.north_m - sc.start.north_m)
    v = sc.limits.cruise_speed_mps
    best = math.inf
    for t in np.arange(0.0, enc.OWN_DELAY_S + L / v + 5.0, 0.2):
        s = min(max(0.0, (t - enc.OWN_DELAY_S) * v), L)
        for tg in model.targets:
            best = min(best, math.hypot(tg.east_m - sc.start.east_m, tg.north_m - (sc.start.north_m + s)))
        model.advance(0.2)
    return best


@pytest.mark.parametrize("template", enc.TEMPLATES)
def test_every_template_is_a_valid_scenario_on_a_collision_course(template):
    for seed in range(6):
        d = enc.make_encounter(template, seed)
        sc = parse_scenario(tomllib.loads(enc.to_toml(d, "comment")), f"{template}-{seed}")
        assert sc.name == f"{template}-{seed}" and sc.targets
        # without avoidance the target would violate the own ship's safety domain
        assert _unavoided_cpa_m(sc) < sc.limits.safety_radius_m + 3.0, (template, seed)
    assert enc.make_encounter(template, 3) == enc.make_encounter(template, 3)       # seeded
    assert enc.make_encounter(template, 3) != enc.make_encounter(template, 4)


def test_template_specifics():
    multi = [len(enc.make_encounter("multi", s)["targets"]) for s in range(10)]
    assert min(multi) >= 2 and max(multi) <= 3
    turning = enc.make_encounter("turning", 0)["targets"][0]
    legs = [turning["course_deg"]] + [math.degrees(math.atan2(b[0] - a[0], b[1] - a[1])) % 360
                                      for a, b in zip(turning["route"], turning["route"][1:])]
    assert abs(((legs[1] - legs[0] + 180) % 360) - 180) > 45          # it really turns
    ch = enc.make_encounter("channel", 0)["chart"]
    assert len(ch["land"]) == 3 and {a["depth_m"] for a in ch["depth_area"]} == {0.3, 0.9}
    over = enc.make_encounter("overtaken", 0)["targets"][0]
    assert over["north_m"] < 0 and over["speed_mps"] > enc.OWNSHIP["cruise_speed_mps"]
    with pytest.raises(ValueError, match="unknown encounter template"):
        enc.make_encounter("zigzag", 0)


def test_campaign_cycles_templates_and_toml_round_trips(tmp_path):
    items = enc.campaign(20, seed0=5)
    assert [i[0] for i in items[:8]] == [f"{t}-5" for t in enc.TEMPLATES]
    assert items[8][0] == "head_on-6"
    p = enc.write_scenario(items[7][2], tmp_path / "x.toml", "two\nlines")
    text = p.read_text()
    assert text.startswith("# two\n# lines\n") and tomllib.loads(text) == json.loads(json.dumps(items[7][2]))
    assert load_scenario(p).name == "channel-5"
    soak = parse_scenario(tomllib.loads(enc.to_toml(enc.soak_scenario(0))), "soak")
    assert len(soak.targets) == 3 and all(len(t.route_enu_m) == 200 for t in soak.targets)


def test_generated_file_plans_offline(tmp_path):
    from asv_autonomy_tools import plan_cli
    path = enc.write_scenario(enc.make_encounter("channel", 2), tmp_path / "channel-2.toml")
    p = argparse.ArgumentParser()
    plan_cli.configure_parser(p)
    args = p.parse_args([str(path), "--out", str(tmp_path / "out"), "--no-png"])
    assert plan_cli.main(args) == 0
    plan = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert plan and (tmp_path / "out" / "plan.geojson").exists()


# --------------------------------------------------------------------------- campaign mechanics
def _fake_runner(bad: set[str]):
    def run(task):
        fail = task["key"] in bad
        return {"key": task["key"], "encounter": task["encounter"], "template": task["template"], "seed": task["seed"],
                "alpha": task["alpha"], "arrived": True, "collision": fail, "hull_contacts": 0, "groundings": 0,
                "min_target_m": 20.0, "min_domain_m": 3.0 if fail else 12.0, "min_shore_m": 50.0,
                "min_clearance_m": 40.0, "time_overhead": 0.1, "path_overhead": 0.05, "replans": 10, "error": None,
                "wall_s": 0.0}
    return run


def test_campaign_is_resumable_and_writes_reproducing_failures(tmp_path):
    bad = {"crossing_port-0@1"}
    rows, recs = bench_safety.run_campaign(4, [0.5, 1.0], out_dir=tmp_path, max_runs=5, progress=False,
                                           runner=_fake_runner(bad))
    assert len(recs) == 5
    rows, recs = bench_safety.run_campaign(4, [0.5, 1.0], out_dir=tmp_path, progress=False, runner=_fake_runner(bad))
    assert len(recs) == 8 and len((tmp_path / "results.jsonl").read_text().splitlines()) == 8   # no run twice
    by = {r["alpha"]: r for r in rows}
    assert by[0.5]["collisions"] == 0 and by[1.0]["collisions"] == 1 and by[1.0]["failed_runs"] == ["crossing_port-0@1"]
    f = tmp_path / "failures" / "crossing_port-0-a1.toml"
    assert f.exists() and "reproduce: asv-autonomy demo FILE --alpha 1" in f.read_text()
    sc = load_scenario(f)
    assert sc.planner["alpha"] == 1.0 and sc.name == "crossing_port-0"
    md = bench_safety.markdown(rows, recs, [0.5, 1.0], {"encounters": 4, "templates": enc.TEMPLATES[:4],
                                                        "speedup": 8, "timeout_s": 240, "command": "x"})
    assert "| 1 (baseline, geometry only) | 4 | 4 | 1 |" in md and "`crossing_port-0@1`" in md
    png = tmp_path / "closest.png"
    bench_safety.plot_campaign(recs, [0.5, 1.0], png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_campaign_with_planner_overrides_runs_reproduces_and_resumes_with_them(tmp_path, monkeypatch):
    """--set planner.KEY=VALUE reaches every run's scenario and a failing run's TOML; a results
    directory of one setting is not resumed with another (the table would mix two planners)."""
    from asv_autonomy_tools import demo
    seen = []

    def fake_run_demo(args, out=None):
        seen.append(load_scenario(args.scenario).planner)
        raise RuntimeError("stop after reading the scenario")
    monkeypatch.setattr(demo, "run_demo", fake_run_demo)
    task = bench_safety.tasks_for(1, [0.5], 0, enc.TEMPLATES, 8.0, 240.0, {"deadline_s": 0.75})[0]
    assert task["planner"] == {"deadline_s": 0.75}
    rec = bench_safety.run_one(task)
    assert rec["error"] and seen[0]["deadline_s"] == 0.75
    first = bench_safety.tasks_for(2, [0.5], 0, enc.TEMPLATES, 8.0, 240.0)[0]
    bad = {first["key"]}
    bench_safety.run_campaign(2, [0.5], out_dir=tmp_path, progress=False, runner=_fake_runner(bad),
                              planner={"deadline_s": 0.75, "stall_iterations": 0})
    f = tmp_path / "failures" / f"{first['encounter']}-a0.5.toml"
    text = f.read_text()
    assert "the campaign changed planner settings" in text and "deadline_s = 0.75" in text
    assert load_scenario(f).planner["deadline_s"] == 0.75 and load_scenario(f).planner["stall_iterations"] == 0
    with pytest.raises(ValueError, match="use another --out"):
        bench_safety.run_campaign(2, [0.5], out_dir=tmp_path, progress=False, runner=_fake_runner(bad))
    bench_safety.run_campaign(3, [0.5], out_dir=tmp_path, progress=False, runner=_fake_runner(bad),
                              planner={"deadline_s": 0.75, "stall_iterations": 0})     # same ones: resumes
    assert len((tmp_path / "results.jsonl").read_text().splitlines()) == 3
    # a bad key stops the command before any run
    p = argparse.ArgumentParser()
    bench_safety.configure_parser(p)
    args = p.parse_args(["-n", "1", "--out", str(tmp_path / "x"), "--set", "planner.no_such=1"])
    assert bench_safety.main(args) == 2 and not (tmp_path / "x").exists()


def test_a_campaign_with_node_overrides_passes_them_to_each_run_and_its_reproducer(tmp_path, monkeypatch):
    """--set replan.KEY=VALUE / ingest.KEY=VALUE (the node's, not the scenario's) reach every run's
    node config and a failing run's reproducing command; a campaign of one such setting is not
    resumed with another."""
    from asv_autonomy_tools import demo
    from asv_autonomy.scenario import load_scenario
    seen = []

    def fake_run_demo(args, out=None):
        sc = load_scenario(args.scenario)
        seen.append(demo._node_config(args, sc, 7447, "tcp:127.0.0.1:5760"))
        raise RuntimeError("stop after reading the node's config")
    monkeypatch.setattr(demo, "run_demo", fake_run_demo)
    node = {"replan": {"executor": "process"}, "ingest": {"track_filter": False}}
    task = bench_safety.tasks_for(1, [0.5], 0, enc.TEMPLATES, 8.0, 240.0, node=node)[0]
    rec = bench_safety.run_one(task)
    assert rec["error"] and seen[0].replan.executor == "process" and seen[0].ingest.track_filter is False
    assert seen[0].ingest.ownship_timeout_s > 0                 # the demo's own ingest settings kept
    assert bench_safety.run_one(bench_safety.tasks_for(1, [0.5], 0, enc.TEMPLATES, 8.0, 240.0)[0])["error"]
    assert seen[1].replan.executor == "thread" and seen[1].ingest.track_filter is True   # the defaults
    first = bench_safety.tasks_for(2, [0.5], 0, enc.TEMPLATES, 8.0, 240.0)[0]
    bench_safety.run_campaign(2, [0.5], out_dir=tmp_path, progress=False, runner=_fake_runner({first["key"]}),
                              node=node)
    text = (tmp_path / "failures" / f"{first['encounter']}-a0.5.toml").read_text()
    assert '--set replan.executor="process" --set ingest.track_filter=false' in text
    for section in ("replan", "ingest"):
        with pytest.raises(ValueError, match=f"{section} overrides"):
            bench_safety.run_campaign(2, [0.5], out_dir=tmp_path, progress=False, runner=_fake_runner(set()),
                                      node={s: v for s, v in node.items() if s != section})
    # a bad replan / ingest value or section stops the command before any run
    p = argparse.ArgumentParser()
    bench_safety.configure_parser(p)
    for bad in ("replan.executor=gpu", "replan.no_such=1", "ingest.radar_position_sigma_m=0", "mavlink.url=x"):
        args = p.parse_args(["-n", "1", "--out", str(tmp_path / "x"), "--set", bad])
        assert bench_safety.main(args) == 2 and not (tmp_path / "x").exists()


def test_a_run_whose_simulator_lost_its_port_is_started_again_and_other_errors_are_results(monkeypatch):
    from asv_autonomy_tools import demo
    calls = []

    def fake_run_demo(args, out=None):
        calls.append(args.scenario)
        if len(calls) == 1:
            raise RuntimeError("simulator did not start; see /tmp/x/sim.log:\n"
                               "ERROR sim_bridge.cli: cannot start the simulator: [Errno 98] Address already in use")
        if len(calls) == 2:
            return {"arrived": True, "arrival_time_s": 80.0, "path_length_m": 140.0,
                    "min_distance_target_m": {"tgt-1": 30.0}, "min_hull_margin_m": {"tgt-1": 20.0},
                    "collisions": 0, "groundings": 0, "replans": 3, "planner": {},
                    "autopilot": {"final_enu_m": [0.0, 1.0]}}
        raise RuntimeError("the simulator exited early")
    monkeypatch.setattr(demo, "run_demo", fake_run_demo)
    task = bench_safety.tasks_for(1, [0.5], 0, enc.TEMPLATES, 8.0, 240.0)[0]
    rec = bench_safety.run_one(task)
    assert len(calls) == 2 and rec["error"] is None and rec["arrived"]
    rec = bench_safety.run_one(task)                      # any other failure is the run's result
    assert len(calls) == 3 and "exited early" in rec["error"]


def test_demo_set_changes_the_nodes_planner_and_replan_settings():
    from asv_autonomy_tools import demo
    from asv_autonomy.scenario import load_scenario
    p = argparse.ArgumentParser()
    demo.configure_parser(p)
    args = p.parse_args(["harbour", "--set", "replan.executor=process", "--set", "planner.deadline_s=0.75",
                         "--set", "replan.max_result_age_s=9", "--set", "ingest.radar_position_sigma_m=3"])
    cfg = demo._node_config(args, load_scenario("harbour"), 7447, "tcp:127.0.0.1:5760")
    assert cfg.replan.executor == "process" and cfg.replan.max_result_age_s == 9
    assert cfg.ingest.track_store().radar_position_sigma_m == 3.0
    assert cfg.planner["deadline_s"] == 0.75
    args = p.parse_args(["harbour", "--set", "replan.executor=gpu"])
    with pytest.raises(ValueError, match="replan.executor"):
        demo._node_config(args, load_scenario("harbour"), 7447, "tcp:127.0.0.1:5760")


def test_a_failing_run_keeps_its_recording_beside_its_scenario(tmp_path, monkeypatch):
    """run_one records the run; a failing one's recording is kept in failures/ with a header that
    names the scenario file beside it (so `plot` finds the chart), a passing one's is not kept."""
    from asv_autonomy_tools.experiments import plot as plot_mod
    from asv_autonomy.monitor.record import Recorder, read_header
    from asv_autonomy_tools import demo

    arrive = {"value": False}

    def fake_run_demo(args, out=None):
        assert args.record, "the campaign asked for a recording"
        r = Recorder(args.record, meta={"scenario": args.scenario, "vessel_id": args.vessel_id})
        r.tap("sample", "asv/x/status", "put", b'{"state": "tracking"}', None)
        r.close()
        assert args.node_log, "the campaign asked for the node's log"
        with gzip.open(args.node_log, "wt") as f:
            f.write("t=12.00 INFO asv_autonomy.node.replanner: discarding plan p-3: why\n")
        assert args.keep_logs, "the campaign asked for the simulator's log"
        Path(args.keep_logs).mkdir(parents=True, exist_ok=True)
        (Path(args.keep_logs) / "sim.log").write_text("sim: cannot write report: disk full\n")
        return {"arrived": arrive["value"], "arrival_time_s": 80.0, "path_length_m": 140.0,
                "min_distance_target_m": {"tgt-1": 30.0}, "min_hull_margin_m": {"tgt-1": 20.0}, "collisions": 0,
                "groundings": 0, "replans": 3, "planner": {}, "autopilot": {"final_enu_m": [0.0, 1.0]}}

    monkeypatch.setattr(demo, "run_demo", fake_run_demo)
    task = bench_safety.tasks_for(1, [0.5], 0, enc.TEMPLATES, 8.0, 240.0)[0]
    rec = bench_safety.run_one({**task, "keep_failed_recording": str(tmp_path)})
    assert rec["error"] is None and not rec["arrived"] and rec["recording"] == f"{task['encounter']}-a0.5.jsonl.gz"
    kept = tmp_path / "failures" / rec["recording"]
    bench_safety.write_failure(rec, tmp_path, 8.0)
    toml = tmp_path / "failures" / f"{task['encounter']}-a0.5.toml"
    assert read_header(kept)["scenario"] == toml.name and rec["recording"] in toml.read_text()
    sc = plot_mod._recorded_scenario(kept)
    assert sc is not None and sc.name == task["encounter"]
    assert rec["node_log"] == f"{task['encounter']}-a0.5.log.gz" and rec["node_log"] in toml.read_text()
    with gzip.open(tmp_path / "failures" / rec["node_log"], "rt") as f:
        assert "discarding plan p-3" in f.read()
    assert rec["sim_log"] in toml.read_text()
    assert "cannot write report" in (tmp_path / "failures" / rec["sim_log"]).read_text()
    arrive["value"] = True
    task2 = bench_safety.tasks_for(2, [0.5], 0, enc.TEMPLATES, 8.0, 240.0)[1]
    rec2 = bench_safety.run_one({**task2, "keep_failed_recording": str(tmp_path)})
    assert rec2["arrived"] and "recording" not in rec2
    assert sorted(p.name for p in (tmp_path / "failures").iterdir()) == sorted([kept.name, toml.name,
                                                                                rec["node_log"], rec["sim_log"]])


def test_summarise_run_counts_domain_violations_not_only_hull_contact():
    sc = enc.make_encounter("head_on", 0)
    rep = {"arrived": True, "arrival_time_s": 80.0, "path_length_m": 140.0, "min_distance_target_m": {"tgt-1": 9.0},
           "min_hull_margin_m": {"tgt-1": 2.0}, "collisions": 0, "groundings": 0, "min_distance_land_m": 99.0,
           "replans": 12, "planner": {"mean_time_s": 0.05, "holds": 3, "slow_plans": 2, "not_following_alarms": 4,
                                      "fallback_plans": {"turn_back": 1, "side_released": 3}},
           "wall_clock_steps": [{"sim_t_s": 26.0, "step_s": 6.1}]}
    r = bench_safety.summarise_run(rep, sc)
    assert r["wall_clock_steps"] == 1
    assert r["holds"] == 2 and r["slow_plans"] == 2        # the HOLD at the goal is not one en route
    assert r["not_following_alarms"] == 4 and r["fallback_plans"] == {"turn_back": 1, "side_released": 3}
    own_r = 0.5 * math.hypot(enc.OWNSHIP["length_m"], enc.OWNSHIP["beam_m"])
    assert r["min_domain_m"] == pytest.approx(2.0 + own_r, abs=1e-3) and r["collision"] is True
    assert r["hull_contacts"] == 0
    L = sc["goal"]["north_m"]
    assert r["path_overhead"] == pytest.approx(140.0 / L - 1) and r["time_overhead"] == pytest.approx(80.0 / (L / 2.0) - 1)


def test_the_campaign_table_counts_how_often_each_fallback_fired():
    """Per alpha: runs that adopted a plan found by relaxing each rule, and such plans in all;
    a run from before the counter (no fallback_plans) counts as none."""
    base = {"template": "head_on", "arrived": True, "collision": False, "groundings": 0, "min_domain_m": 9.0}
    recs = [{**base, "key": "a", "alpha": 0.5, "fallback_plans": {"turn_back": 2, "berth_released": 1}},
            {**base, "key": "b", "alpha": 0.5, "fallback_plans": {"turn_back": 1}},
            {**base, "key": "c", "alpha": 0.5},
            {**base, "key": "d", "alpha": 1.0, "fallback_plans": {}}]
    rows = bench_safety.summarise(recs, [0.5, 1.0])
    assert rows[0]["fallbacks"] == {"berth_released": (1, 1), "turn_back": (2, 3)}
    assert rows[1]["fallbacks"] == {}
    md = bench_safety.markdown(rows, recs, [0.5, 1.0], {"encounters": 4, "templates": ["head_on"], "speedup": 2.0,
                                                         "timeout_s": 240.0, "command": "x"})
    assert "| turn_back | 2 / 3 | 0 / 0 |" in md and "| berth_released | 1 / 1 | 0 / 0 |" in md
    assert "side_released |" not in md
    assert "node stalled" in md and md.count("`a`") == 0
    assert "clock stepped (the simulated clock does not follow: `sim_bridge.clock`): none." in md
    recs[1]["node_stalls"] = 1
    recs[2]["wall_clock_steps"] = 1
    md = bench_safety.markdown(bench_safety.summarise(recs, [0.5, 1.0]), recs, [0.5, 1.0],
                               {"encounters": 4, "templates": ["head_on"], "speedup": 2.0, "timeout_s": 240.0,
                                "command": "x"})
    assert "`.stacks.txt`): `b`." in md and "`sim_bridge.clock`): `c`." in md


def test_the_campaign_table_pairs_each_risk_aware_run_with_the_baselines_run_of_the_same_encounter():
    """The margin over the baseline is read per encounter (and repeat): differences of the closest
    approach, how often the risk-aware run kept more, and the outcomes that differ; runs with an
    error, or whose baseline run is missing, are not paired."""
    def rec(enc_id, alpha, dom, repeat=0, **kw):
        return {"key": f"{enc_id}@{alpha:g}" + (f"#{repeat}" if repeat else ""), "encounter": enc_id,
                "template": enc_id.rsplit("-", 1)[0], "alpha": alpha, "arrived": True, "groundings": 0,
                "collision": dom < 5.0, "min_domain_m": dom, "error": None, **({"repeat": repeat} if repeat else {}), **kw}
    recs = [rec("head_on-0", 0.5, 20.0), rec("head_on-0", 1.0, 6.0),
            rec("head_on-1", 0.5, 8.0), rec("head_on-1", 1.0, 4.0),            # the baseline violated
            rec("head_on-1", 0.5, 4.5, repeat=1), rec("head_on-1", 1.0, 9.0, repeat=1),   # a repeat pairs with its own
            rec("head_on-2", 0.5, 30.0),                                         # no baseline run: not paired
            rec("head_on-3", 0.5, 12.0), rec("head_on-3", 1.0, 7.0, error="boom"),
            rec("head_on-0", 0.2, 25.0)]
    paired = {p["alpha"]: p for p in bench_safety.paired_with_baseline(recs, [0.2, 0.5, 1.0])}
    assert sorted(paired) == [0.2, 0.5]
    p = paired[0.5]
    assert p["pairs"] == 3 and p["higher"] == 2
    assert p["diff_min"] == pytest.approx(-4.5) and p["diff_p50"] == pytest.approx(4.0)
    assert p["only_baseline_failed"] == 1 and p["only_risk_aware_failed"] == 1
    assert paired[0.2]["pairs"] == 1 and paired[0.2]["diff_p50"] == pytest.approx(19.0)
    md = bench_safety.markdown(bench_safety.summarise(recs, [0.2, 0.5, 1.0]), recs, [0.2, 0.5, 1.0],
                               {"encounters": 4, "templates": ["head_on"], "speedup": 2.0, "timeout_s": 240.0,
                                "command": "x"})
    assert "| 0.5 | 3 | -4.5 / " in md and "| 2 of 3 | 1 | 1 |" in md
    md = bench_safety.markdown(bench_safety.summarise(recs, [0.5]), [r for r in recs if r["alpha"] == 0.5], [0.5],
                               {"encounters": 4, "templates": ["head_on"], "speedup": 2.0, "timeout_s": 240.0,
                                "command": "x"})
    assert "Paired with the baseline" not in md       # --no-baseline: nothing to pair with


@pytest.mark.integration
@pytest.mark.slow
def test_closed_loop_campaign_on_a_handful_of_seeds(tmp_path):
    """One encounter, risk-aware and the geometry-only baseline, at 10x: the real loop."""
    rows, recs = bench_safety.run_campaign(1, [0.5, 1.0], out_dir=tmp_path, speedup=10.0, timeout_s=200.0,
                                           progress=False)
    assert len(recs) == 2 and not any(r["error"] for r in recs), recs
    for r in recs:
        assert r["arrived"] and r["groundings"] == 0 and r["hull_contacts"] == 0, r
        assert r["replans"] >= 2 and r["min_domain_m"] is not None
    risk_aware = [r for r in recs if r["alpha"] == 0.5]
    assert all(not r["collision"] for r in risk_aware), risk_aware


def _slow_runner(task):
    """Campaign runner for the stop test (module level: spawned workers import it)."""
    import time as _time
    if task["seed"] != 0:
        _time.sleep(120.0)
    return {"key": task["key"], "template": task["template"], "seed": task["seed"], "alpha": task["alpha"],
            "error": "stop test", "arrived": False}


def test_a_failing_campaign_with_jobs_stops_its_running_workers(tmp_path, monkeypatch):
    """An exception (or Ctrl-C / SIGTERM) in the parent drops the runs not started and terminates
    the ones running, instead of waiting for them (here 120 s each)."""
    import time as _time

    def boom(rec, out, speedup, *rest):
        raise RuntimeError("disk full")

    monkeypatch.setattr(bench_safety, "write_failure", boom)
    t0 = _time.monotonic()
    with pytest.raises(RuntimeError, match="disk full"):
        bench_safety.run_campaign(3, [0.5], out_dir=tmp_path, jobs=2, progress=False, runner=_slow_runner,
                                  record_failures=False)
    assert _time.monotonic() - t0 < 60.0


def test_repeats_of_chosen_encounters_measure_how_often_a_hard_one_fails():
    """--only picks encounters by id, --repeat K runs each K times with its own run seed (the
    scenario stays the encounter's); repeats come outermost so a partial campaign covers all."""
    tasks = bench_safety.tasks_for(75, [0.2, 0.5], 0, ("channel", "turning", "multi"), 2.0, 240.0,
                                   only=("channel-8", "turning-3"), repeat=3)
    assert [t["key"] for t in tasks[:4]] == ["turning-3@0.2", "turning-3@0.5", "channel-8@0.2", "channel-8@0.5"]
    assert len(tasks) == 12 and len({t["key"] for t in tasks}) == 12
    second = [t for t in tasks if t.get("repeat") == 1]
    assert [t["key"] for t in second][:2] == ["turning-3@0.2#1", "turning-3@0.5#1"]
    assert all(t["seed"] in (3, 8) and t["run_seed"] == t["seed"] + bench_safety.RUN_SEED_STRIDE for t in second)
    assert bench_safety.failure_stem({**second[0], "alpha": 0.2}) == "turning-3-a0.2-r1"
    assert bench_safety.failure_stem({**tasks[0]}) == "turning-3-a0.2"
    assert bench_safety._which({"encounters": 75, "only": ["channel-8", "turning-3"], "repeat": 3}) == \
        "2 chosen encounters (channel-8, turning-3) of the first 75, each run 3 times"
    assert bench_safety._which({"encounters": 200}) == "200 seeded encounters"
    assert bench_safety._which({"encounters": 200, "generator": "sobol"}) == "200 Sobol-design encounters"
    with pytest.raises(ValueError, match="channel-99"):
        bench_safety.tasks_for(75, [0.5], 0, ("channel", "turning", "multi"), 2.0, 240.0, only=("channel-99",))


def test_the_recorded_command_runs_the_same_campaign_again():
    """The table's command line carries every argument that picks the runs or changes them
    (campaigns 25-27's tables had lost --templates and --no-baseline): parsed back, it gives the
    same tasks and settings."""
    p = argparse.ArgumentParser()
    bench_safety.configure_parser(p)
    argv = ["-n", "75", "--templates", "channel,turning,multi", "--alphas", "0.2,0.5", "--no-baseline",
            "--seed0", "3", "--speedup", "2", "--timeout-s", "300", "--jobs", "2",
            "--set", "planner.start_turn_speed_mps=1.18", "--only", "channel-8,turning-3", "--repeat", "4",
            "--out", "somewhere"]
    args = p.parse_args(argv)
    alphas = [0.2, 0.5]
    templates = ("channel", "turning", "multi")
    cmd = bench_safety.campaign_command(args, alphas, templates, {"start_turn_speed_mps": 1.18}, {})
    assert cmd.startswith("asv-autonomy bench safety ") and "--out" not in cmd
    again = p.parse_args(cmd.split()[3:])
    for name in ("encounters", "alphas", "no_baseline", "templates", "seed0", "speedup", "timeout_s", "jobs",
                 "planner_set", "only", "repeat"):
        assert getattr(again, name) == getattr(args, name), name
    # the defaults stay short, and a campaign with the baseline says nothing about it
    plain = p.parse_args([])
    cmd = bench_safety.campaign_command(plain, [0.2, 0.5, 1.0], enc.TEMPLATES)
    assert cmd == "asv-autonomy bench safety -n 200 --alphas 0.2,0.5 --lockstep"

"""The lock-step loop: one encounter gives the same run at two speeds, under a CPU-heavy process
and in another interpreter; its latency model and its place in `bench safety`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from asv_autonomy_tools.experiments import bench_safety, lockstep
from asv_autonomy_tools.experiments import encounters as enc

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
# a short piece of one encounter: the crossing target is met, replans happen, the boat is under way
TEMPLATE, SEED, ALPHA, SIM_S = "crossing_port", 0, 0.5, 20.0


def _run(pace=None, latency=lockstep.DEFAULT_LATENCY, full=False) -> dict:
    from asv_autonomy.scenario import parse_scenario
    sc = parse_scenario(enc.make_encounter(TEMPLATE, SEED), f"{TEMPLATE}-{SEED}")
    r = lockstep.run_lockstep(sc, alpha=ALPHA, seed=SEED, timeout_s=SIM_S, pace=pace, latency=latency)
    out = {"digest": bench_safety.run_digest(r), "replans": r["replans"], "setpoints": r["setpoints"],
           "path_length_m": r["path_length_m"], "min_hull_margin_m": r["min_hull_margin_m"],
           "planning_calls": r["planning_calls"], "wall_time_s": r["wall_time_s"], "sim_time_s": r["sim_time_s"]}
    return (out, r) if full else out


CHILD = textwrap.dedent(f"""
    import json, sys
    sys.path.insert(0, {str(HERE)!r})
    from test_lockstep import _run
    print(json.dumps(_run()))
""")


@pytest.mark.slow
def test_one_encounter_gives_the_same_run_at_two_speeds_under_load_and_in_another_process():
    """The digest covers every plan's simulated time and iterations, the boat's and targets' truth,
    the replans and setpoints: unpaced, paced at 8x real time, and in a second interpreter (another
    hash seed) while a CPU-bound process competes for the cores, it is the same run."""
    free, report = _run(full=True)
    assert free["planning_calls"] > 5 and free["setpoints"] > 20 and free["sim_time_s"] >= SIM_S
    paced = _run(pace=8.0)
    assert paced["wall_time_s"] >= SIM_S / 8.0 * 0.95             # it really ran at most 8x real time
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        env = {**os.environ, "PYTHONHASHSEED": "12345", "PYTHONPATH": str(ROOT)}
        out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, env=env, timeout=240,
                             cwd=str(ROOT))
    finally:
        hog.kill()
        hog.wait()
    assert out.returncode == 0, out.stderr[-2000:]
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    for other in (paced, loaded):
        assert {k: v for k, v in other.items() if k != "wall_time_s"} == \
            {k: v for k, v in free.items() if k != "wall_time_s"}
    # and the digest tells runs apart: one plan charged 0.05 s more, or the boat 1 cm further, is another run
    later = {**report, "plans_log": [dict(p) for p in report["plans_log"]]}
    later["plans_log"][3]["charged_s"] += 0.05
    assert bench_safety.run_digest(later) != free["digest"]
    assert bench_safety.run_digest({**report, "path_length_m": report["path_length_m"] + 0.01}) != free["digest"]
    assert bench_safety.run_digest({**report, "wall_time_s": 1e6}) == free["digest"]      # not the machine's


def test_latency_models_parse_and_charge():
    m = lockstep.LatencyModel.parse("affine:0.1,1e-4")
    assert m.latency_s(1000, 5.0) == pytest.approx(0.2) and m.describe() == "affine:0.1,0.0001"
    assert lockstep.LatencyModel.parse("fixed:0.3").latency_s(50_000, 0.01) == pytest.approx(0.3)
    meas = lockstep.LatencyModel.parse("measured:2")
    assert meas.measured and meas.latency_s(10, 0.05) == pytest.approx(0.1)
    for bad in ("affine:1", "fixed:-1", "measured:x", "quadratic:1,2,3", "fixed:nan", ""):
        with pytest.raises(ValueError, match="latency model"):
            lockstep.LatencyModel.parse(bad)


def test_counting_terminations_add_up_every_try():
    calls = []
    counter = lockstep._CountingTerminations(lambda st: (lambda it, sol: calls.append(it) or it >= 30))
    for _ in range(2):                      # two tries (cruise, a speed-ladder try), 10 iterations a batch
        term = counter("settings")
        for it in (10, 20, 30):
            term(it, False)
    assert counter.iterations == 60


def test_the_bus_delivers_to_the_nodes_handlers_and_refuses_unknown_keys():
    from asv_autonomy.interfaces import keys
    got = []

    class N:
        def _on_ownship(self, s): got.append(("own", s.payload.to_bytes()))
        def _on_nmea(self, s): got.append(("nmea", s.payload.to_bytes()))
        def _on_ais(self, s): got.append(("ais", s.payload.to_bytes()))
        def _on_radar(self, s): got.append(("radar", s.payload.to_bytes()))
    bus = lockstep.InProcessBus(N(), "asv1")
    bus.put(keys.ownship_state("asv1"), b"o")
    bus.put(keys.ais_track("asv1", 257000001), b"a")
    bus.put(keys.radar_track("asv1", "R001"), b"r")
    bus.put(keys.ais_nmea("asv1"), b"n")
    assert got == [("own", b"o"), ("ais", b"a"), ("radar", b"r"), ("nmea", b"n")]
    with pytest.raises(KeyError):
        bus.put(keys.plan("asv1"), b"x")


def test_bench_safety_runs_a_lockstep_campaign_and_writes_statistics(tmp_path):
    """The CLI's default mode, one short encounter in both arms: records carry the mode, the latency
    model, the digest; the table has the exact intervals and the paired section."""
    import argparse
    p = argparse.ArgumentParser()
    bench_safety.configure_parser(p)
    out = tmp_path / "c"
    args = p.parse_args(["-n", "1", "--templates", TEMPLATE, "--alphas", "0.5", "--timeout-s", "20", "--jobs", "1",
                         "--no-progress", "--out", str(out)])
    rc = bench_safety.main(args)
    recs = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert rc in (0, 1) and len(recs) == 2 and {r["alpha"] for r in recs} == {0.5, 1.0}
    assert all(r["mode"] == "lockstep" and r["latency"] == lockstep.DEFAULT_LATENCY.describe() and r["digest"]
               and r["geometry"]["cpa0_m"] >= 0 for r in recs)
    assert not any(r["error"] for r in recs)
    md = (out / "table.md").read_text()
    assert "Clopper-Pearson" in md and "Paired with the baseline on the same encounters" in md
    assert json.loads((out / "campaign.json").read_text())["mode"] == "lockstep"
    # a wall-clock campaign is never resumed into it
    with pytest.raises(ValueError, match="use another --out"):
        bench_safety.run_campaign(1, [0.5], out_dir=out, templates=(TEMPLATE,), progress=False, mode="wallclock")


def test_demo_lockstep_refuses_what_needs_the_wall_clock_loop_and_bad_sensor_settings(tmp_path):
    import argparse
    from asv_autonomy_tools import demo
    p = argparse.ArgumentParser()
    demo.configure_parser(p)
    for extra, match in ((["--record", str(tmp_path / "r.jsonl")], "--record"), (["--sitl"], "--sitl"),
                         (["--sensor", "radar_noise=2"], "--sensor"), (["--sensor", "radar_dropout=x"], "number"),
                         (["--latency", "fixed:-1"], "latency model")):
        with pytest.raises(ValueError, match=match):
            demo.run_demo(p.parse_args(["harbour", "--lockstep", *extra]))
    with pytest.raises(ValueError, match="add --lockstep"):
        demo.run_demo(p.parse_args(["harbour", "--latency", "fixed:0.2"]))


def test_the_comparison_names_qualitative_differences():
    from asv_autonomy_tools.experiments import bench_lockstep
    base = {"arrived": True, "collision": False, "min_domain_m": 10.0, "time_overhead": 0.2, "wall_s": 10.0,
            "holds": 0, "replans": 50, "error": None}
    lock = {"a@0.5": base, "b@0.5": base, "c@0.5": base}
    wall = {"a@0.5": {**base, "min_domain_m": 12.0, "wall_s": 40.0}, "b@0.5": {**base, "arrived": False},
            "c@0.5": {**base, "collision": True, "min_domain_m": 4.0}}
    c = bench_lockstep.compare(lock, wall)
    assert c["pairs"] == 3 and c["qualitative"] == ["b@0.5", "c@0.5"]
    assert c["domain_diff_m"]["median"] == 0.0 and c["wall_s"]["ratio_median"] == 1.0
    md = bench_lockstep.markdown(c, "t")
    assert "`b@0.5`, `c@0.5`" in md and "| c@0.5 | yes / yes | 20 / 20 | 10.0 / 4.0 | no / YES |" in md

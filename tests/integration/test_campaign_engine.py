"""Campaigns on the engine (Dask distributed on 127.0.0.1), their statistics, the Sobol design,
shards and merging."""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import pytest

from asv_autonomy_tools.experiments import bench_safety, campaign_engine, campaign_stats
from asv_autonomy_tools.experiments import encounters as enc


def _record(task, fail=False, domain=12.0):
    return {"key": task["key"], "encounter": task["encounter"], "template": task["template"], "seed": task["seed"],
            "alpha": task["alpha"], "arrived": True, "collision": fail, "hull_contacts": 0, "groundings": 0,
            "min_target_m": 20.0, "min_domain_m": 3.0 if fail else domain, "min_shore_m": 50.0,
            "min_clearance_m": 40.0, "time_overhead": 0.1, "path_overhead": 0.05, "replans": 10, "error": None,
            "wall_s": 0.0, "mode": task.get("mode", "wallclock"), "digest": f"d-{task['key']}"}


def dying_runner(task):
    """Kills its worker process the first time it meets the first task (a lost machine)."""
    marker = Path(task["marker"])
    if task["key"].startswith("head_on-0@") and task["alpha"] == 0.5 and not marker.exists():
        marker.write_text("died once")
        os._exit(1)
    return {**_record(task), "worker": campaign_engine.worker_index()}


@pytest.mark.skipif(not campaign_engine.available(), reason="needs the [campaign] extra (Dask distributed)")
def test_a_campaign_on_two_local_workers_survives_a_lost_worker_and_resumes(tmp_path):
    import cloudpickle
    me = sys.modules[__name__]
    cloudpickle.register_pickle_by_value(me)        # the workers need not import the tests
    marker = tmp_path / "marker"
    runner = lambda t: dying_runner({**t, "marker": str(marker)})
    out = tmp_path / "c"
    rows, recs = bench_safety.run_campaign(3, [0.5, 1.0], out_dir=out, progress=False, runner=runner, jobs=2,
                                           mode="lockstep", max_runs=4)
    assert marker.exists()                           # a worker died in the middle of a task ...
    recs = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    keys = [r["key"] for r in recs]
    assert len(keys) == 4 == len(set(keys))         # ... which ran again elsewhere: every task once
    assert {r["worker"] for r in recs} <= {0, 1}    # each worker knows its index (its own SITL instance)
    rows, recs = bench_safety.run_campaign(3, [0.5, 1.0], out_dir=out, progress=False, runner=runner, jobs=2,
                                           mode="lockstep")
    keys = [json.loads(x)["key"] for x in (out / "results.jsonl").read_text().splitlines()]
    assert sorted(keys) == sorted(t["key"] for t in bench_safety.tasks_for(3, [0.5, 1.0], 0, enc.TEMPLATES, None,
                                                                            240.0, mode="lockstep"))


def test_shards_split_a_campaign_and_merge_back_into_one_table(tmp_path):
    runner = _record
    for i in range(2):
        bench_safety.run_campaign(4, [0.5, 1.0], out_dir=tmp_path / f"m{i}", progress=False, runner=runner,
                                  mode="lockstep", shard=(i, 2))
    a = [json.loads(x)["key"] for x in (tmp_path / "m0" / "results.jsonl").read_text().splitlines()]
    b = [json.loads(x)["key"] for x in (tmp_path / "m1" / "results.jsonl").read_text().splitlines()]
    assert len(a) == len(b) == 4 and not set(a) & set(b)
    added, conflicts = bench_safety.merge_results([tmp_path / "m0", tmp_path / "m1", tmp_path / "m0"], tmp_path / "all")
    assert added == 8 and conflicts == []
    rows, recs = bench_safety.run_campaign(4, [0.5, 1.0], out_dir=tmp_path / "all", progress=False, runner=runner,
                                           mode="lockstep", max_runs=0)
    assert len(recs) == 8 and {r["alpha"]: r["runs"] for r in rows} == {0.5: 4, 1.0: 4}
    # a run that two machines made differently is named; other settings are refused
    bad = tmp_path / "m2"
    bench_safety.run_campaign(4, [0.5], out_dir=bad, progress=False, mode="lockstep", max_runs=1,
                              runner=lambda t: {**_record(t), "digest": "other"})
    assert bench_safety.merge_results([bad], tmp_path / "all")[1] == ["head_on-0@0.5"]
    other = tmp_path / "m3"
    bench_safety.run_campaign(4, [0.5], out_dir=other, progress=False, mode="lockstep", latency="fixed:0.5",
                              runner=_record, max_runs=1)
    with pytest.raises(ValueError, match="other settings"):
        bench_safety.merge_results([tmp_path / "m0", other], tmp_path / "x")
    with pytest.raises(ValueError, match="use another --out"):
        bench_safety.merge_results([other], tmp_path / "all")
    assert campaign_engine.parse_shard("1/3") == (1, 3)
    for text in ("3/3", "a/b", "1"):
        with pytest.raises(ValueError, match="--shard"):
            campaign_engine.parse_shard(text)


def test_exact_intervals_and_paired_tests():
    lo, hi = campaign_stats.clopper_pearson(0, 300)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 300), rel=1e-9)      # about 3.7/n
    lo, hi = campaign_stats.clopper_pearson(3, 200)
    assert lo < 3 / 200 < hi and lo == pytest.approx(0.0031, abs=2e-4) and hi == pytest.approx(0.0432, abs=2e-4)
    assert campaign_stats.clopper_pearson(5, 5)[1] == 1.0 and math.isnan(campaign_stats.clopper_pearson(0, 0)[0])
    assert campaign_stats.mcnemar_exact(0, 0) == 1.0
    assert campaign_stats.mcnemar_exact(0, 8) == pytest.approx(2 * 0.5 ** 8)
    assert campaign_stats.mcnemar_exact(3, 3) == pytest.approx(1.0)
    med, p = campaign_stats.wilcoxon_paired([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    assert med == 4.5 and p < 0.01
    assert campaign_stats.wilcoxon_paired([1.0, -1.0])[1] is None
    assert campaign_stats.runs_for_bound(1e-3) in range(3680, 3695)
    # on records: violations at the baseline only, on the same encounters
    tasks = bench_safety.tasks_for(16, [0.5, 1.0], 0, enc.TEMPLATES, None, 240.0)
    recs = [_record(t, fail=(t["alpha"] == 1.0 and t["seed"] == 0), domain=20.0 if t["alpha"] == 0.5 else 8.0)
            for t in tasks]
    t = campaign_stats.paired(recs, 0.5, 1.0)
    assert t["pairs"] == 16 and t["violation"]["only_baseline"] == 8 and t["violation"]["only_alpha"] == 0
    assert t["violation"]["p"] == pytest.approx(2 * 0.5 ** 8) and t["domain_diff"]["higher"] == 16
    md = "\n".join(campaign_stats.markdown_section(recs, [0.5, 1.0], 1.0))
    assert "0/16 (< 20.6 %)" in md and "8/16 (24.7 %-75.3 %)" in md


def test_the_sobol_design_is_fixed_extends_and_keeps_the_templates_ranges():
    a, sa = enc.make_systematic("head_on", 5)
    b, sb = enc.make_systematic("head_on", 5)
    assert a == b and sa == sb and a["scenario"]["name"] == "head_on-s5"
    assert enc.sobol_point("head_on", 5).tolist() == enc.sobol_point("head_on", 5).tolist()
    pts = [enc.make_systematic("crossing_starboard", i) for i in range(16)]
    speeds = [sc["targets"][0]["speed_mps"] for sc, _ in pts]
    detect = [s["detect_after_s"] for _, s in pts]
    assert all(1.0 <= v <= 2.0 for v in speeds) and len(set(speeds)) == 16
    assert all(0.0 <= d <= 20.0 for d in detect)
    # evenly covered: each quarter of the detection range holds 4 of the first 16 points
    assert sorted(sum(q * 5.0 <= d < (q + 1) * 5.0 for d in detect) for q in range(4)) == [4, 4, 4, 4]
    for tpl in enc.TEMPLATES:                         # every template draws within the design's dimensions
        sc, _ = enc.make_systematic(tpl, 3)
        assert sc["targets"]
    assert enc.make_encounter("head_on", 0) == enc.encounter_for("seeded", "head_on", 0)[0]   # unchanged
    ids = [t["encounter"] for t in bench_safety.tasks_for(9, [0.5], 0, enc.TEMPLATES, None, 240.0, mode="lockstep",
                                                          generator="sobol")]
    assert ids[0] == "head_on-s0" and ids[8] == "head_on-s1"


def test_each_engine_worker_drives_its_own_sitl_instance(monkeypatch):
    """--sitl on the engine: the run on worker I starts SITL instance 20 + I (ports 5760 + 10 (20 + I));
    off a worker (or a worker without a number) the demo takes the first free instance."""
    assert campaign_engine.worker_index() is None          # not on a worker
    monkeypatch.setattr(campaign_engine, "worker_index", lambda: 3)
    args = bench_safety._demo_args("scene.toml", 0.5, 0, 2.0, 240.0, sitl="")
    assert args.sitl == "" and args.sitl_instance == bench_safety.SITL_INSTANCE_BASE + 3
    monkeypatch.setattr(campaign_engine, "worker_index", lambda: None)
    assert bench_safety._demo_args("scene.toml", 0.5, 0, 2.0, 240.0, sitl="").sitl_instance is None

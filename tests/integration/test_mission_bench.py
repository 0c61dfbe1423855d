"""`asv-autonomy bench mission` runs end to end (no timing asserted: timing is the benchmark's job)."""

import argparse
import json

import pytest

from asv_autonomy_tools.experiments import bench_mission


@pytest.mark.integration
def test_bench_mission_reports_median_and_p95(tmp_path, capsys):
    p = argparse.ArgumentParser()
    bench_mission.configure_parser(p)
    args = p.parse_args(["--sizes", "10,50", "--repeats", "3", "--out", str(tmp_path / "m.json")])
    assert bench_mission.main(args) == 0
    res = json.loads((tmp_path / "m.json").read_text())
    assert set(res["sizes"]) == {"10", "50"}
    for r in res["sizes"].values():
        assert 0 < r["upload_median_ms"] <= r["upload_p95_ms"]
        assert r["verified_median_ms"] > 0
    assert isinstance(res["goal_50_items_le_150ms"], bool)
    assert "goal 50 items" in capsys.readouterr().out

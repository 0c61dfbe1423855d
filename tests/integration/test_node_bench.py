"""Smoke test of `asv-autonomy bench node` (few events; figures come from the full run)."""

import argparse
import json

import pytest

from asv_autonomy_tools.experiments import bench_node

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_bench_node_small_run(tmp_path):
    p = argparse.ArgumentParser()
    bench_node.configure_parser(p)
    out = tmp_path / "bench.json"
    args = p.parse_args(["--events", "3", "--targets", "4", "--flood-rate", "1000", "--flood-seconds", "1",
                         "--out", str(out)])
    assert bench_node.main(args) == 0
    res = json.loads(out.read_text())
    lat, thr = res["latency"], res["throughput"]
    assert lat["events"] + lat["missed"] == 3 and lat["events"] >= 1
    assert lat["median_ms"] > 0
    assert thr["sent"] > 500 and thr["ingested"] > 0.5 * thr["sent"]
    assert res["node_status"]["tracks"]["ais"] == 4

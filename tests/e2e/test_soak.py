"""Short soak: the closed loop with traffic for ~30 s; memory must not grow beyond a bound.

(Timing is reported by `asv-autonomy bench soak`, never asserted here.)
"""

from __future__ import annotations

import pytest

from asv_autonomy_tools.experiments import bench_soak


@pytest.mark.integration
@pytest.mark.slow
def test_short_soak_memory_bounded_and_the_loop_keeps_working():
    rows = []
    result = bench_soak.run_soak(22.0 / 60.0, window_s=7.0, speedup=8.0, progress=rows.append)
    assert len(result["rows"]) >= 3 and rows == result["rows"]
    # the loop kept working in every window: plans adopted, own-ship/track traffic ingested, nothing rejected
    for r in result["rows"]:
        assert r["plans"] > 0 and r["received"] > 100 and r["rejected"] == 0, r
    assert result["legs"] >= 1                      # at least one goal reached and the next leg started
    # bounded memory: after the first window (imports, numba, first plans) the node grows < 40 MB in ~14 s
    rss = [r["node_rss_mb"] for r in result["rows"]]
    assert all(v is not None for v in rss)
    assert max(rss[1:]) - rss[1] < 40.0, rss
    assert result["rows"][-1]["tracks"] <= 10       # the track store holds the 3 targets (AIS + radar), not history


def test_drift_summary_from_rows():
    rows = [{"t_min": t, "node_rss_mb": 100.0 + 2.0 * t, "sim_rss_mb": 50.0, "plan_ms_p50": p}
            for t, p in ((1.0, 40.0), (2.0, 40.0), (3.0, 42.0), (4.0, 60.0))]
    d = bench_soak.drift(rows)
    assert d["node_rss_mb_per_min"] == pytest.approx(2.0) and d["sim_rss_mb_per_min"] == pytest.approx(0.0)
    assert d["node_rss_growth_mb"] == pytest.approx(4.0) and d["plan_p50_last_over_first"] == pytest.approx(1.5)
    assert bench_soak.rss_mb() > 10.0

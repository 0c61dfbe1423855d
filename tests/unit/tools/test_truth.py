"""The node's picture against the truth through a recorded simulated run (experiments.truth,
`asv-autonomy plan RUN --truth`)."""

import math

import pytest

from asv_autonomy_tools import cli
from asv_autonomy_tools.experiments.replay_plan import ReplayError, parse_time_range
from asv_autonomy_tools.experiments.truth import _Line, trace
from repo_paths import FIXTURES

# A failing run of safety campaign 38's control arm (no track filter), kept with its recording;
# the simulator scored it at 2.66 m of domain (its TOML's first line).
CHANNEL_19 = FIXTURES / "safety/x38-nofilter/channel-19-a0.5.jsonl.gz"
SIM_MIN_DOMAIN_M = 2.66


def test_a_target_sails_on_between_reports_and_turns_once_where_their_lines_meet():
    # north at 2 m/s from (0, 0); at t = 3 s, at (0, 6), it turns east on the spot; reports every 2 s
    line = _Line(1, 5.0, [(4.0, 2.0, 6.0, 2.0, 0.0), (0.0, 0.0, 0.0, 0.0, 2.0), (2.0, 0.0, 4.0, 0.0, 2.0)])
    e, n, turning = line.at(1.0)
    assert (e, n, turning) == (0.0, 2.0, False)
    e, n, turning = line.at(2.5)                      # still northbound: the turn comes at 3 s
    assert turning and math.hypot(e - 0.0, n - 5.0) < 1e-9
    e, n, turning = line.at(3.5)
    assert turning and math.hypot(e - 1.0, n - 6.0) < 1e-9
    e, n, turning = line.at(6.0)                      # after the last report: sailed on, for a while
    assert not turning and math.hypot(e - 6.0, n - 6.0) < 1e-9
    assert line.at(-0.1) is None and line.at(20.0) is None


def test_time_ranges_are_read_and_bad_ones_refused():
    assert parse_time_range(":") == (None, None, 0.5)
    assert parse_time_range("40:60:1") == (40.0, 60.0, 1.0)
    assert parse_time_range("40:") == (40.0, None, 0.5)
    for bad in ("40", "a:b", "1:2:0", "1:2:-1", "nan:3", "1:2:3:4"):
        with pytest.raises(ReplayError):
            parse_time_range(bad)


def test_the_truth_of_a_recorded_run_agrees_with_the_simulators_score():
    tr = trace(CHANNEL_19, 50.0, 54.0, 0.05)
    assert tr.safety_radius_m == 5.0
    rows = tr.rows
    closest = min(tt.true_domain_m for row in rows for tt in row.targets)
    assert abs(closest - SIM_MIN_DOMAIN_M) < 0.1, closest
    # that run's node took each target's newest report; its estimate was metres off at times
    errs = [tt.est_error_m for row in rows for tt in row.targets]
    assert max(errs) > 1.0
    # the boat was where its plan had it (it was not a following failure)
    assert max(row.off_schedule_m for row in rows) < 1.0


def test_the_track_filter_replayed_on_the_same_reports_halves_the_estimate_error():
    def median_error(flag):
        rows = trace(CHANNEL_19, 20.0, 80.0, 0.5, node_sets=[f"ingest.track_filter={flag}"]).rows
        errs = sorted(tt.est_error_m for row in rows for tt in row.targets if tt.est_error_m is not None)
        return errs[len(errs) // 2]
    assert median_error("true") < 0.5 * median_error("false")


def test_the_command_line_prints_the_closest_approach_and_refuses_planner_settings(capsys):
    assert cli.main(["plan", str(CHANNEL_19), "--truth", "48:56:1"]) == 0
    text = capsys.readouterr().out
    assert "true closest 2.6" in text and "inside the safety domain" in text and "est err m" in text
    assert cli.main(["plan", str(CHANNEL_19), "--truth", "48:56", "--set", "planner.alpha=0.2"]) == 2
    assert "expected replan.KEY=VALUE or ingest.KEY=VALUE" in capsys.readouterr().err
    assert cli.main(["plan", str(CHANNEL_19), "--truth", "48:56", "--set", "alpha=0.2"]) == 2
    assert "--truth re-plans nothing" in capsys.readouterr().err
    assert cli.main(["plan", "harbour", "--truth"]) == 2

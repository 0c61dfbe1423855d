"""The simulator's ground truth counts stops under way (sim_bridge/truth.py)."""

from asv_autonomy.scenario import load_scenario
from sim_bridge.truth import TruthRecorder


def _recorder():
    sc = load_scenario("open_water")
    return TruthRecorder(sc.chart, (1e4, 1e4), 5.0, 3.0, 10.0)


def _sail(rec, speeds, t0=0.0, dt=0.1, north0=0.0, hold_every=1):
    """Positions at 10 Hz that only change every ``hold_every`` samples (a 5 Hz telemetry feed)."""
    t, n, shown = t0, north0, north0
    for i, v in enumerate(speeds):
        t += dt
        n += v * dt
        if i % hold_every == 0:
            shown = n
        rec.update(t, 0.0, shown, [])
    return t, n


def test_a_stop_under_way_is_counted_with_its_start_and_length():
    rec = _recorder()
    t, n = _sail(rec, [2.0] * 50)                 # 5 s under way
    t, n = _sail(rec, [0.0] * 40, t0=t, north0=n)  # 4 s stopped
    _sail(rec, [2.0] * 30, t0=t, north0=n)
    stops = rec.report()["stops"]
    # (measured over half-second windows: start and length within a window)
    assert len(stops) == 1 and 4.5 <= stops[0][0] <= 5.6 and 2.9 <= stops[0][1] <= 4.6


def test_drift_before_departure_and_a_slower_position_feed_are_no_stops():
    rec = _recorder()
    t, n = _sail(rec, [0.4, 0.0] * 30)             # drifting at the start: never under way
    t, n = _sail(rec, [0.0] * 30, t0=t, north0=n)
    _sail(rec, [2.0] * 80, t0=t, north0=n, hold_every=2)   # under way, positions at 5 Hz
    assert rec.report()["stops"] == []


def test_a_boat_that_stops_and_never_goes_on_has_an_open_stop():
    rec = _recorder()
    t, n = _sail(rec, [2.0] * 30)
    _sail(rec, [0.0] * 50, t0=t, north0=n)
    stops = rec.report()["stops"]
    assert len(stops) == 1 and stops[0][1] >= 4.0

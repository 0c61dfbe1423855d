"""The node's watch on whether the boat does what it was told (asv_autonomy/node/progress.py)."""

import numpy as np

from asv_autonomy.node.progress import ProgressSettings, ProgressWatch
from asv_autonomy.planning.types import Plan, Trajectory


def straight_plan(speed_mps=2.0, length_m=100.0, t0=0.0, accel_s=0.0):
    """A plan north along x = 0 at ``speed_mps`` from (0, 0) starting at t0 (optionally accelerating
    from rest over accel_s)."""
    t = np.arange(0.0, length_m / speed_mps + accel_s + 0.05, 0.1)
    v = np.minimum(speed_mps, speed_mps * t / accel_s) if accel_s > 0 else np.full_like(t, speed_mps)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    s = np.minimum(s, length_m)
    z = np.zeros_like(t)
    tr = Trajectory(t + t0, z, s, z, v, z, s)
    pts = np.column_stack([z, s])
    return Plan("p", t0, 0.5, 10.0, pts[[0, -1]], pts, tr, length_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 99.0, 99.0,
                0.1, 10, 10, "polyline")


def test_a_boat_on_its_schedule_is_on_plan():
    w = ProgressWatch()
    plan = straight_plan()
    for k in range(100):
        now = 0.5 * k
        p = w.update(plan, 0.0, 2.0 * now, now)
        assert p.state == "on_plan" and abs(p.lag_s) < 0.1 and p.stalled_s == 0.0


def test_a_boat_that_falls_behind_is_behind_but_not_stalled():
    w = ProgressWatch(ProgressSettings(behind_s=3.0))
    plan = straight_plan()
    states = [w.update(plan, 0.0, 1.0 * now, now).state for now in np.arange(0.0, 20.0, 0.5)]
    # at half the speed it is 3 s behind after 6 s: behind from then on, never stalled (it moves)
    assert states[0] == "on_plan" and states[-1] == "behind" and "stalled" not in states
    assert states.index("behind") in range(12, 15)


def test_a_boat_that_does_not_move_is_stalled_after_stall_s_even_when_replanned_from_rest_each_second():
    w = ProgressWatch(ProgressSettings(stall_s=8.0))
    verdicts = []
    for now in np.arange(0.0, 12.0, 0.25):
        # each second a fresh plan from where the boat is, accelerating from rest
        plan = straight_plan(t0=float(np.floor(now)), accel_s=3.0)
        verdicts.append((now, w.update(plan, 0.0, 0.0, float(now))))
    first = next(now for now, v in verdicts if v.state == "stalled")
    assert 8.0 <= first <= 8.5
    assert "not following" in verdicts[-1][1].describe()


def test_a_plan_that_asks_for_no_way_never_stalls():
    w = ProgressWatch(ProgressSettings(stall_s=2.0))
    plan = straight_plan(speed_mps=0.3)      # slower than moving_mps: a crawl the boat may not show
    assert all(w.update(plan, 0.0, 0.0, now).state != "stalled" for now in np.arange(0.0, 10.0, 0.5))


def test_reset_forgets_a_stall_in_the_making():
    w = ProgressWatch(ProgressSettings(stall_s=4.0))
    plan = straight_plan()
    for now in np.arange(0.0, 3.5, 0.5):
        w.update(plan, 0.0, 0.0, now)
    w.reset()
    assert w.update(plan, 0.0, 0.0, 4.5).state != "stalled"

"""planning.schedule - how late a boat is on a timed plan (the commander's schedule keeping)."""

import numpy as np
import pytest

from asv_autonomy.planning.schedule import schedule_lag_s
from asv_autonomy.planning.types import Trajectory


def test_schedule_lag_counts_a_wait_on_the_plan_as_on_time():
    t = np.arange(0.0, 20.0)
    north = np.r_[np.zeros(5), np.arange(1.0, 16.0)]            # waits at the start until t = 4 s
    zero = np.zeros_like(t)
    tr = Trajectory(t, zero, north, zero, zero, zero, north)
    assert schedule_lag_s(tr, 0.0, 0.0, 2.0) == 0.0             # inside the wait
    assert schedule_lag_s(tr, 0.0, 0.0, 6.0) == pytest.approx(2.0)
    assert schedule_lag_s(tr, 0.0, 1.5, 6.0) == pytest.approx(0.5)
    assert schedule_lag_s(tr, 0.2, 3.0, 3.0) == pytest.approx(-4.0)   # early (and a little off the path)
    assert schedule_lag_s(tr, float("nan"), 3.0, 3.0) == 0.0

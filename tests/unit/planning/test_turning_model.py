"""planning.turning - the turning model the lead-in and the commander's join check share: the
jerk-limited braking distance (against ruckig itself), the braking turn, the arc toward an aim."""

import math

import numpy as np
import pytest

from asv_autonomy.planning.turning import turning_arc


@pytest.mark.parametrize("v0,v1", [(2.0, 1.18), (3.0, 0.5), (1.3, 1.18), (1.0, 1.18)])
def test_the_braking_distance_is_the_jerk_limited_slow_down_the_timing_sails(v0, v1):
    """braking_distance_m against ruckig's own velocity-to-velocity profile (offline 1-DoF)."""
    from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory
    from asv_autonomy.planning.turning import braking_distance_m

    a, j = 0.5, 0.5
    if v1 >= v0:
        assert braking_distance_m(v0, v1, a, j) == 0.0
        return
    inp = InputParameter(1)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v0], [0.0]
    inp.target_velocity, inp.target_acceleration = [v1], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [10.0], [a], [j]
    traj = Trajectory(1)
    assert Ruckig(1).calculate(inp, traj) == Result.Working
    pos, _, _ = traj.at_time(traj.duration)
    assert braking_distance_m(v0, v1, a, j) == pytest.approx(pos[0], rel=1e-3)


def test_the_braking_turn_comes_round_on_the_smallest_circle_at_the_quickest_speed():
    from asv_autonomy.planning.turning import braking_turn, quickest_turn_speed_mps
    from asv_autonomy.world.snapshot import OwnShipLimits

    lim = OwnShipLimits(cruise_speed_mps=2.0, max_speed_mps=3.0, max_accel_mps2=0.5, max_jerk_mps3=0.5,
                        max_lateral_accel_mps2=0.4, min_turn_radius_m=3.5)
    v_q = quickest_turn_speed_mps(0.4, 3.5)
    assert v_q == pytest.approx(math.sqrt(1.4))           # a_lat / v = v / r_min there
    radius, lead, v_turn = braking_turn(2.0, lim)
    assert v_turn == pytest.approx(v_q) and radius == pytest.approx(3.5)
    assert lead > 2.0 * 1.0                               # a second's helm lag and the slow-down
    # already slower: no slow-down, the smallest circle, just the helm lag
    radius, lead, v_turn = braking_turn(0.8, lim)
    assert (radius, v_turn) == (pytest.approx(3.5), 0.8) and lead == pytest.approx(0.8)


def test_an_arc_toward_a_point_inside_its_circle_never_aims_at_it():
    from asv_autonomy.planning.turning import arc_aims_at
    r = 5.0
    for aim, aims in (((20.0, 20.0), True), ((-20.0, 5.0), True), ((0.0, 30.0), True),
                      ((4.0, 2.0), False), ((-3.0, 1.0), False)):      # the last two inside the circles
        arc = turning_arc(np.zeros(2), 0.0, np.array(aim), lead_m=1.0, radius_m=r)
        assert arc_aims_at(arc, np.array(aim), r) is aims, aim
    # a U-turn to a point far astern does aim (it gets there on the reversed course)
    arc = turning_arc(np.zeros(2), 0.0, np.array([-12.0, -40.0]), lead_m=1.0, radius_m=r)
    assert arc_aims_at(arc, np.array([-12.0, -40.0]), r)

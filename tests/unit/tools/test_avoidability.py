"""experiments.avoidability: the oracle that says whether any constant command from a moment of a
run would have kept the safety domain against the targets' true routes (the simulator's own
vessel and traffic models)."""

import math
from dataclasses import replace

import pytest

from asv_autonomy_tools.experiments.avoidability import avoidability
from asv_autonomy.scenario import load_scenario
from repo_paths import FIXTURES

TURNING_24 = FIXTURES / "safety/x25-speedup2/turning-24-a0.5.toml"
CHANNEL_8 = FIXTURES / "safety/x25-speedup2/channel-8-a0.2.toml"


def test_the_turn_across_the_bow_could_be_escaped_when_it_was_seen_and_not_once_stopped_under_it():
    sc = load_scenario(TURNING_24)
    # campaign 25's run: the boat at 36.5 s (the turn just seen), heading 352 deg at 2 m/s
    seen = avoidability(sc, -4.35, 59.31, math.radians(352.0), 2.0, 36.5)
    assert seen.best.domain_m > 12.0 and seen.best.heading_deg in (165.0, 180.0, 195.0)   # turn back
    assert seen.stop.domain_m >= sc.limits.safety_radius_m                                 # holding there: just
    assert len(seen.keeping) >= 10
    # ... and at 44 s, stopped 4 m further on, under the target's track: holding there is not enough
    late = avoidability(sc, -5.8, 63.5, math.radians(320.0), 0.0, 44.0)
    assert late.stop.domain_m < sc.limits.safety_radius_m
    assert late.best.domain_m > late.stop.domain_m
    assert "keep the 5 m safety domain" in late.describe()


def test_without_traffic_every_command_keeps_the_domain_and_land_grounds():
    sc = load_scenario(CHANNEL_8)
    quiet = replace(sc, targets=())
    res = avoidability(quiet, sc.start.east_m, sc.start.north_m, 0.0, 2.0, 0.0, speeds_mps=(0.0, 2.0),
                       heading_step_deg=45)
    assert all(math.isinf(x.domain_m) for x in res.escapes)
    grounded = [x for x in res.escapes if x.grounded]
    assert grounded, "40 s at 2 m/s in some direction should reach the channel's banks"
    assert not set(grounded) & set(res.keeping)


def test_bad_states_are_refused():
    sc = load_scenario(TURNING_24)
    with pytest.raises(ValueError):
        avoidability(sc, float("nan"), 0.0, 0.0, 1.0, 10.0)
    with pytest.raises(ValueError):
        avoidability(sc, 0.0, 0.0, 0.0, 1.0, -1.0)

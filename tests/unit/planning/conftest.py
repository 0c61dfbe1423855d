"""Shared fixtures of the planner's unit tests: the risk model and the shipped scenes (loaded once)."""


import pytest



@pytest.fixture(scope="session")
def risk():
    from asv_autonomy.risk.model import load_risk_model
    return load_risk_model()


@pytest.fixture(scope="session")
def scenes():
    from asv_autonomy.scenario import load_scenario
    return {name: load_scenario(name) for name in ("harbour", "channel", "open_water")}


@pytest.fixture(scope="session")
def facing_land():
    """(east, north, heading) of a navigable point about 3.5 m from land on ``chart``, heading at
    the nearest land cell."""
    import math

    import numpy as np

    def spot(chart):
        ok = (chart.clearance_m > 3.2) & (chart.clearance_m < 3.8)
        r, c = np.argwhere(ok)[len(np.argwhere(ok)) // 2]
        e = chart.bounds.east_min_m + (c + 0.5) * chart.resolution_m
        n = chart.bounds.north_min_m + (r + 0.5) * chart.resolution_m
        land = np.argwhere(chart.land)
        le = chart.bounds.east_min_m + (land[:, 1] + 0.5) * chart.resolution_m
        ln = chart.bounds.north_min_m + (land[:, 0] + 0.5) * chart.resolution_m
        k = int(np.argmin(np.hypot(le - e, ln - n)))
        return float(e), float(n), math.atan2(le[k] - e, ln[k] - n)
    return spot

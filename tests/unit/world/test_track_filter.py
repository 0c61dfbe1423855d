"""Kalman filtering of target reports (world.track_filter) and its use in the track store."""

import math
import random

import numpy as np
import pytest

from asv_autonomy.node.config import ConfigError, parse_config
from asv_autonomy.world.track_filter import MAX_LAG_S, CvFilter, SensorNoise
from asv_autonomy.world.track_store import TrackStore, TrackStoreConfig

RADAR = SensorNoise(1.0, 0.1, math.radians(2.0))


def _noisy_crossing(rng, n_reports=150, speed=1.8, course_deg=76.0, period_s=1.0):
    """Radar plots of a target on a steady course: (truth, report) per scan."""
    c = math.radians(course_deg)
    out = []
    for k in range(n_reports):
        t = k * period_s
        e, n = 10.0 + speed * math.sin(c) * t, 50.0 + speed * math.cos(c) * t
        rep = (e + rng.gauss(0, 1.0), n + rng.gauss(0, 1.0), max(0.0, speed + rng.gauss(0, 0.1)),
               c + math.radians(rng.gauss(0, 2.0)), t)
        out.append(((e, n), rep))
    return out


def test_sensor_noise_is_along_and_across_the_course():
    R = SensorNoise(1.5, 0.1, math.radians(2.0)).covariance(5.0, math.pi / 2)    # heading east
    assert R[0][0] == R[1][1] == pytest.approx(2.25)
    assert R[2][2] == pytest.approx(0.01)                                 # along: the speed's
    assert R[3][3] == pytest.approx((5.0 * math.radians(2.0)) ** 2)       # across: speed x course
    slow = SensorNoise(1.5, 0.1, math.radians(2.0)).covariance(1.0, math.pi / 2)
    assert slow[3][3] == pytest.approx(0.01)                              # ...at least the speed's
    at_rest = SensorNoise(1.5, 0.1, math.radians(2.0)).covariance(0.0, 0.3)
    assert at_rest[2][2] + at_rest[3][3] == pytest.approx(0.02)          # a course at rest is noise


def test_the_filter_halves_the_error_of_noisy_radar_plots():
    rng = random.Random(7)
    data = _noisy_crossing(rng)
    kf = None
    raw_err, kf_err, pred_raw, pred_kf = [], [], [], []
    for k, ((e, n), rep) in enumerate(data):
        kf = CvFilter.from_report(*rep, RADAR, 0.2) if kf is None else kf
        if k:
            assert kf.update(*rep, RADAR) == "update"
        if k >= 10:
            raw_err.append(math.hypot(rep[0] - e, rep[1] - n))
            kf_err.append(math.hypot(kf.x[0] - e, kf.x[1] - n))
        if 10 <= k < len(data) - 10:                   # where each says the target is 10 s on
            (e10, n10), _ = data[k + 10]
            v = (rep[2] * math.sin(rep[3]), rep[2] * math.cos(rep[3]))
            pred_raw.append(math.hypot(rep[0] + 10 * v[0] - e10, rep[1] + 10 * v[1] - n10))
            pred_kf.append(math.hypot(kf.x[0] + 10 * kf.x[2] - e10, kf.x[1] + 10 * kf.x[3] - n10))
    rms = lambda xs: math.sqrt(sum(x * x for x in xs) / len(xs))
    assert rms(kf_err) < 0.5 * rms(raw_err)
    assert rms(pred_kf) < 0.7 * rms(pred_raw)
    assert kf.position_sigma_m < 1.0 and kf.resets == 0


def test_a_sharp_turn_restarts_the_filter_from_the_new_report():
    kf = CvFilter.from_report(0.0, 0.0, 2.0, 0.0, 0.0, RADAR, 0.2)       # north at 2 m/s
    for k in range(1, 20):
        assert kf.update(0.0, 2.0 * k, 2.0, 0.0, float(k), RADAR) == "update"
    # it turns to the east on the spot (the simulator's targets do, at a route's waypoint)
    assert kf.update(2.0, 40.0, 2.0, math.pi / 2, 20.0, RADAR) == "reset"
    assert kf.course_rad == pytest.approx(math.pi / 2, abs=1e-9)
    assert (kf.x[0], kf.x[1]) == (2.0, 40.0) and kf.resets == 1
    assert kf.P[0][0] == RADAR.position_m ** 2                          # and its uncertainty


def test_a_report_older_than_the_filter_is_moved_to_its_time_or_left_out():
    kf = CvFilter.from_report(0.0, 0.0, 2.0, 0.0, 10.0, RADAR, 0.2)
    # an AIS report 0.5 s older, 1 m further on than the radar's: moved along its own
    # velocity to t = 10 s, it pulls the estimate north
    assert kf.update(0.0, 0.0, 2.0, 0.0, 9.5, SensorNoise(1.0, 0.1, math.radians(2.0))) == "update"
    assert kf.t_s == 10.0 and 0.3 < kf.x[1] < 1.0
    before = list(kf.x)
    assert kf.update(50.0, 50.0, 2.0, 0.0, 10.0 - MAX_LAG_S - 0.1, RADAR) == "late"
    assert list(kf.x) == before


def _textbook_update(x, P, z, R, dt, q):
    """The matrix form the scalar filter writes out: predict with F, Q; update with H = I
    (a late report, dt < 0, moved by G = F(-dt) with its noise G R G^T); Joseph form."""
    x, P, z, R = np.array(x), np.array(P), np.array(z), np.array(R)
    if dt < 0:
        G = np.eye(4)
        G[0, 2] = G[1, 3] = -dt
        z, R = G @ z, G @ R @ G.T
    elif dt > 0:
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        Gq = np.array([[dt * dt / 2, 0], [0, dt * dt / 2], [dt, 0], [0, dt]])
        x, P = F @ x, F @ P @ F.T + q * Gq @ Gq.T
    S = P + R
    y = z - x
    nis = float(y @ np.linalg.solve(S, y))
    K = P @ np.linalg.inv(S)
    IK = np.eye(4) - K
    return x + K @ y, IK @ P @ IK.T + K @ R @ K.T, nis


def test_the_scalar_filter_equals_the_matrix_form():
    rng = random.Random(11)
    noises = (RADAR, SensorNoise(3.0, 0.2, math.radians(5.0)))
    compared = 0
    for trial in range(200):
        t = 0.0
        kf = CvFilter.from_report(rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(0, 6),
                                  rng.uniform(0, 2 * math.pi), t, noises[0], 0.2)
        for _ in range(rng.randint(1, 12)):
            dt = rng.choice((rng.uniform(0.05, 10.0), -rng.uniform(0.0, MAX_LAG_S), 0.0))
            noise = rng.choice(noises)
            rep = (kf.x[0] + rng.gauss(0, 2), kf.x[1] + rng.gauss(0, 2), max(0.0, kf.speed_mps + rng.gauss(0, 0.2)),
                   kf.course_rad + rng.gauss(0, 0.05))
            x0, P0 = list(kf.x), kf.P
            z = (rep[0], rep[1], rep[2] * math.sin(rep[3]), rep[2] * math.cos(rep[3]))
            want_x, want_P, nis = _textbook_update(x0, P0, z, noise.covariance(rep[2], rep[3]),
                                                   max(dt, -MAX_LAG_S), 0.04)
            got = kf.update(*rep, kf.t_s + dt, noise)
            if nis > 18.47 + 1e-6:
                assert got == "reset"
                continue
            if nis > 18.47 - 1e-6:
                break                                    # too close to the threshold to call
            assert got == "update"
            assert np.allclose(kf.x, want_x, rtol=1e-9, atol=1e-9)
            assert np.allclose(kf.P, want_P, rtol=1e-7, atol=1e-9)
            assert np.allclose(kf.P, np.transpose(kf.P)) and min(np.linalg.eigvalsh(kf.P)) > 0
            compared += 1
    assert compared > 500


def test_the_store_hands_the_planner_filtered_kinematics():
    rng = random.Random(3)
    data = _noisy_crossing(rng, 60)
    errs = {}
    for filtered in (False, True):
        s = TrackStore(TrackStoreConfig(filter=filtered))
        e_sq = []
        for k, ((e, n), rep) in enumerate(data):
            s.update_radar("R001", *rep)
            if k >= 10:
                (t,) = s.targets(rep[4])
                e_sq.append((t.east_m - e) ** 2 + (t.north_m - n) ** 2)
                assert t.track_id == "radar:R001" and t.stamp_s == rep[4]
        errs[filtered] = math.sqrt(sum(e_sq) / len(e_sq))
    assert errs[True] < 0.5 * errs[False]


def test_an_ais_target_filters_its_radar_track_too_and_a_released_radar_track_keeps_its_own():
    s = TrackStore(TrackStoreConfig(gate_m=10, release_factor=2))
    s.update_ais(7, 0.0, 0.0, 2.0, 0.0, 0.0)
    for k in range(1, 6):
        s.update_radar("r", 0.5, 2.0 * k, 2.0, 0.0, float(k))
    assert s.association() == {"r": 7}
    (t,) = s.targets(5.0)
    assert t.track_id == "ais:7" and t.stamp_s == 5.0 and 0.0 < t.east_m < 0.5    # the radar's reports count
    s.update_radar("r", 60.0, 12.0, 2.0, 0.0, 6.0)                                  # jumps away: released
    assert s.association() == {}
    by_id = {x.track_id: x for x in s.targets(6.0)}
    assert by_id["radar:r"].east_m == pytest.approx(60.0)                          # restarted there
    assert all(type(x.east_m) is float and type(x.speed_mps) is float for x in by_id.values())
    assert by_id["ais:7"].east_m < 0.5


def test_ingest_config_sets_the_filter_and_rejects_bad_noise():
    ing = parse_config({"ingest": {"track_filter": False, "radar_position_sigma_m": 5.0}}, "t").ingest
    cfg = ing.track_store()
    assert cfg.filter is False and cfg.radar_position_sigma_m == 5.0
    assert parse_config({}, "t").ingest.track_store().filter is True
    for bad in ({"radar_position_sigma_m": 0.0}, {"target_accel_sigma_mps2": -1.0}, {"track_filter": 1}):
        with pytest.raises(ConfigError):
            parse_config({"ingest": bad}, "t")
    with pytest.raises(ValueError):
        TrackStoreConfig(ais_course_sigma_deg=float("nan"))


def test_a_flood_of_reports_is_filtered_at_most_at_the_limit_rate():
    from asv_autonomy.world.track_store import FILTER_MIN_INTERVAL_S
    s = TrackStore()
    for k in range(200):                                   # 1,000 reports/s of one radar track
        s.update_radar("R001", 0.0, 0.002 * k, 2.0, 0.0, 0.001 * k)
    tr = s._radar["R001"]
    assert tr.state.stamp_s == pytest.approx(0.199)        # the newest report is still kept
    assert tr.kf.updates <= 0.2 / FILTER_MIN_INTERVAL_S + 1
    # reports of another sensor are not held back by this one's
    s.update_ais(7, 0.0, 0.4, 2.0, 0.0, 0.2)
    s.update_radar("R001", 0.0, 0.4, 2.0, 0.0, 0.2005)
    assert s.association() == {"R001": 7} and s._ais[7].kf.updates == 2

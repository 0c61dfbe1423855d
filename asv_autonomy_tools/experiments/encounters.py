"""Seeded encounter templates -> scenario dicts / TOML files (the safety campaign's inputs).

Every template puts the own ship at (0, 0) heading north with the goal straight
ahead at (0, L), and places one or more targets so that, *if nobody manoeuvres*,
a target passes close to the own ship's straight-line track at about the time the
own ship gets there.  "About": the own ship starts from rest a few seconds after
the traffic (EKF, first plan, arming), which :data:`OWN_DELAY_S` estimates, and a
random miss distance and timing error are added on purpose.

Templates (names used on the command line and in the result files):

``head_on``             target on a reciprocal course
``crossing_starboard``  target crossing from starboard (east -> west)
``crossing_port``       target crossing from port (west -> east)
``overtaking``          the own ship overtakes a slow target ahead on the same course
``overtaken``           a fast target comes up from astern
``multi``               two or three targets at once (head-on / crossing / overtaking)
``turning``             a target on a parallel reciprocal course that turns onto the own
                        track (the node's constant-velocity prediction does not see it coming)
``channel``             a channel between two banks with an island and shallow patches,
                        a target meeting the own ship in it

Headings/courses on the file are degrees from north, clockwise; lengths metres in
the local ENU frame (see asv_autonomy/scenario.py).  Pure: no I/O except
:func:`write_scenario`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

TEMPLATES = ("head_on", "crossing_starboard", "crossing_port", "overtaking", "overtaken", "multi", "turning",
             "channel")

# Own-ship model of a 2 m survey ASV (the harbour scene's).
OWNSHIP = {"cruise_speed_mps": 2.0, "max_speed_mps": 3.0, "max_accel_mps2": 0.5, "max_jerk_mps3": 0.5,
           "max_lateral_accel_mps2": 0.4, "safety_radius_m": 5.0, "land_clearance_m": 2.0, "draught_m": 0.5,
           "length_m": 2.0, "beam_m": 1.0, "min_turn_radius_m": 3.5}
# Simulated seconds between the traffic starting and the own ship reaching cruise speed
# (EKF delay, first plan, arming, acceleration) in the demo loop: nominal, it varies by a
# few seconds with machine load and speed-up (so do the actual miss distances).
OWN_DELAY_S = 12.0
DATUM = {"lat_deg": 63.44, "lon_deg": 10.40}
MARGIN_M = 40.0      # bounds around everything that matters
MMSI0 = 257_100_000


def _own_time_s(s_m: float) -> float:
    return OWN_DELAY_S + s_m / OWNSHIP["cruise_speed_mps"]


def _target(tid: str, k: int, east_m: float, north_m: float, course_deg: float, speed_mps: float,
            rng: np.random.Generator, route=None) -> dict:
    t = {"id": tid, "mmsi": MMSI0 + k, "east_m": round(float(east_m), 2), "north_m": round(float(north_m), 2),
         "course_deg": round(float(course_deg) % 360.0, 2), "speed_mps": round(float(speed_mps), 3),
         "length_m": round(float(rng.uniform(6.0, 15.0)), 1), "beam_m": round(float(rng.uniform(2.0, 4.5)), 1)}
    if route:
        t["route"] = [[round(float(e), 2), round(float(n), 2)] for e, n in route]
    return t


def _aimed(tid: str, k: int, rng, s_c: float, course_deg: float, speed_mps: float, miss_m: float,
           dt_s: float) -> dict:
    """A constant-velocity target that crosses the own track (x = miss_m) at north s_c
    when the own ship gets there (+ dt_s)."""
    t_c = _own_time_s(s_c) + dt_s
    c = math.radians(course_deg)
    e = miss_m - speed_mps * t_c * math.sin(c)
    n = s_c - speed_mps * t_c * math.cos(c)
    return _target(tid, k, e, n, course_deg, speed_mps, rng)


def _head_on(rng, L, k=0, tid="tgt-1"):
    s_c = rng.uniform(0.45, 0.7) * L
    return _aimed(tid, k, rng, s_c, 180.0 + rng.uniform(-10, 10), rng.uniform(1.0, 2.0),
                  rng.uniform(-3, 3), rng.uniform(-3, 3))


def _crossing(rng, L, from_starboard: bool, k=0, tid="tgt-1"):
    s_c = rng.uniform(0.4, 0.7) * L
    base = 270.0 if from_starboard else 90.0
    return _aimed(tid, k, rng, s_c, base + rng.uniform(-25, 25), rng.uniform(1.0, 2.0),
                  rng.uniform(-2, 2), rng.uniform(-3, 3))


def _overtaking(rng, L, k=0, tid="tgt-1"):
    # slow target ahead on (nearly) the same course; the own ship catches it mid-way
    v = rng.uniform(0.3, 0.7)
    s_c = rng.uniform(0.4, 0.6) * L
    n0 = s_c - v * _own_time_s(s_c)
    return _target(tid, k, rng.uniform(-2, 2), max(15.0, n0), rng.uniform(-4, 4), v, rng)


def _overtaken(rng, L, k=0, tid="tgt-1"):
    # fast target from astern, catches up with the own ship a third of the way along
    v = rng.uniform(3.0, 3.8)
    s_c = rng.uniform(0.25, 0.45) * L
    n0 = s_c - v * _own_time_s(s_c)
    return _target(tid, k, rng.uniform(-2, 2), n0, rng.uniform(-3, 3), v, rng)


def _turning(rng, L, k=0, tid="tgt-1"):
    # south-bound, 25-40 m to starboard of the own track (a safe pass as predicted), then
    # it turns west onto the own track and crosses it where the own ship will be
    v = rng.uniform(1.2, 2.0)
    side = 1.0 if rng.random() < 0.5 else -1.0
    offset = side * rng.uniform(25.0, 40.0)
    s_c = rng.uniform(0.45, 0.65) * L
    turn = (offset, s_c + rng.uniform(0.0, 12.0))
    cross = (rng.uniform(-2, 2), s_c)
    leg2 = math.hypot(turn[0] - cross[0], turn[1] - cross[1])
    leg1 = max(15.0, v * (_own_time_s(s_c) + rng.uniform(-3, 3)) - leg2)
    start = (turn[0], turn[1] + leg1)
    # after the crossing it carries on away from the track
    beyond = (cross[0] - (turn[0] - cross[0]) * 2.0, cross[1] - (turn[1] - cross[1]) * 2.0)
    return _target(tid, k, start[0], start[1], 180.0, v, rng, route=[turn, cross, beyond])


def _channel_chart(rng, L) -> tuple[list, list, float]:
    """Banks either side of x = 0 with an island off the track and two shallow patches."""
    w = rng.uniform(44.0, 60.0)
    half = w / 2
    n0, n1 = 0.2 * L, 0.85 * L          # the channel proper; open water at both ends
    far = half + MARGIN_M + 20.0
    jag = lambda: rng.uniform(-3.0, 3.0)
    west = [[-far, n0], [-half + jag(), n0 + 6], [-half + jag(), 0.5 * (n0 + n1)], [-half + jag(), n1 - 6],
            [-far, n1]]
    east = [[far, n0], [half + jag(), n0 + 6], [half + jag(), 0.5 * (n0 + n1)], [half + jag(), n1 - 6],
            [far, n1]]
    side = 1.0 if rng.random() < 0.5 else -1.0
    ie = side * rng.uniform(0.45, 0.6) * half
    in_ = rng.uniform(0.35, 0.55) * L
    r = rng.uniform(3.0, 5.0)
    island = [[ie + r * math.cos(a), in_ + r * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 7)[:-1]]
    land = [{"name": "West bank", "polygon": west}, {"name": "East bank", "polygon": east},
            {"name": "Islet", "polygon": island}]
    # a drying patch (shallower than the draught: non-navigable) on the other bank, and a
    # navigable-but-shallow shoal beside the islet
    ds = -side
    sn = rng.uniform(0.55, 0.75) * L
    dry = [[ds * half, sn - 12], [ds * (half - rng.uniform(8, 12)), sn - 4], [ds * (half - rng.uniform(8, 12)), sn + 6],
           [ds * half, sn + 12]]
    shoal = [[ie - 8, in_ - 12], [ie + 8, in_ - 12], [ie + 8, in_ + 12], [ie - 8, in_ + 12]]
    depth = [{"name": "Drying patch", "depth_m": 0.3, "polygon": dry},
             {"name": "Islet shoal", "depth_m": 0.9, "polygon": shoal}]
    return land, depth, w


def _rounded(polys):
    for p in polys:
        p["polygon"] = [[round(float(e), 2), round(float(n), 2)] for e, n in p["polygon"]]
    return polys


def make_encounter(template: str, seed: int) -> dict[str, Any]:
    """The scenario dict (as scenario.parse_scenario reads it) of one seeded encounter."""
    if template not in TEMPLATES:
        raise ValueError(f"unknown encounter template {template!r} (known: {', '.join(TEMPLATES)})")
    # mixing the template name into the seed keeps templates independent of each other
    rng = np.random.default_rng([seed, TEMPLATES.index(template)])
    return _build(template, rng, f"{template}-{seed}",
                  f"encounter template {template!r}, seed {seed} (asv_autonomy_tools.experiments.encounters)")


# --------------------------------------------------------------------------- systematic (Sobol) mode
GENERATORS = ("seeded", "sobol")
SOBOL_DIMS = 40                  # every draw any template makes (multi: about 25), and the sensors'
SENSOR_DIMS = 2                  # the first dimensions: detection delay, radar noise
DETECT_AFTER_S = (0.0, 20.0)     # the target is first reported this long into the scene ...
RADAR_SIGMA_M = (0.5, 3.0)       # ... and its radar plots are this noisy (1-sigma)


class _PointDraws:
    """The draws a template makes, taken in order from the coordinates of one point of the unit
    cube instead of a random stream: the same template code, its parameter ranges covered evenly."""

    def __init__(self, u: np.ndarray):
        self.u = np.asarray(u, dtype=float)
        self.i = 0

    def _next(self) -> float:
        if self.i >= len(self.u):
            raise ValueError(f"a template drew more than the {len(self.u)} dimensions of the Sobol point")
        x = float(self.u[self.i])
        self.i += 1
        return x

    def uniform(self, lo: float = 0.0, hi: float = 1.0) -> float:
        return lo + (hi - lo) * self._next()

    def random(self) -> float:
        return self._next()

    def integers(self, lo: int, hi: int) -> int:
        return int(min(hi - 1, lo + math.floor((hi - lo) * self._next())))

    def choice(self, n: int, size: int, replace: bool = False):
        # one coordinate picks the subset: a permutation seeded by it
        return np.random.default_rng(int(self._next() * 2 ** 32)).permutation(n)[:size]


def sobol_point(template: str, index: int) -> np.ndarray:
    """Point ``index`` of the template's scrambled Sobol sequence (fixed seed per template): the
    first N points of a campaign stay the same when it grows, so a campaign extends and resumes."""
    import warnings
    from scipy.stats import qmc
    if template not in TEMPLATES:
        raise ValueError(f"unknown encounter template {template!r} (known: {', '.join(TEMPLATES)})")
    if index < 0:
        raise ValueError(f"Sobol index must be >= 0, got {index}")
    s = qmc.Sobol(SOBOL_DIMS, scramble=True, seed=np.random.default_rng([7919, TEMPLATES.index(template)]))
    if index:
        s.fast_forward(index)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")       # balance properties hold for powers of two; we take a prefix
        return s.random(1)[0]


def make_systematic(template: str, index: int) -> tuple[dict[str, Any], dict[str, float]]:
    """Encounter ``index`` of the template's Sobol design: (scenario dict, sensor settings).  Its
    geometry is the template's (the same parameter ranges: speeds, angles, miss distance, timing,
    lengths), each draw a coordinate of the point; the sensors: when the target is first reported
    (``detect_after_s``) and the radar's position noise."""
    u = sobol_point(template, index)
    sensors = {"detect_after_s": round(float(DETECT_AFTER_S[0] + u[0] * (DETECT_AFTER_S[1] - DETECT_AFTER_S[0])), 2),
               "radar_position_sigma_m": round(float(RADAR_SIGMA_M[0] + u[1] * (RADAR_SIGMA_M[1] - RADAR_SIGMA_M[0])), 3)}
    sc = _build(template, _PointDraws(u[SENSOR_DIMS:]), f"{template}-s{index}",
                f"encounter template {template!r}, Sobol point {index} (asv_autonomy_tools.experiments.encounters); "
                f"sensors {sensors}")
    return sc, sensors


def encounter_for(generator: str, template: str, seed: int) -> tuple[dict[str, Any], dict[str, float]]:
    """(scenario dict, sensor settings: {} = the simulator's defaults) of a campaign encounter."""
    if generator == "seeded":
        return make_encounter(template, seed), {}
    if generator == "sobol":
        return make_systematic(template, seed)
    raise ValueError(f"unknown encounter generator {generator!r} (known: {', '.join(GENERATORS)})")


def encounter_id(generator: str, template: str, seed: int) -> str:
    return f"{template}-{seed}" if generator == "seeded" else f"{template}-s{seed}"


def unmanoeuvred_geometry(scenario) -> dict[str, float]:
    """Where an encounter lies in its space: for the target that would come closest if the own
    ship sailed the straight line at cruise speed from OWN_DELAY_S on (the targets as scripted,
    routes included): that CPA (m, centre to centre), the own ship's distance along the track
    then, the target's speed and its course relative to the own ship's (deg, -180..180) at the
    CPA.  ``scenario``: a parsed Scenario."""
    v = float(scenario.limits.cruise_speed_mps)
    sx, sy = scenario.start.east_m, scenario.start.north_m
    gx, gy = scenario.goal.east_m - sx, scenario.goal.north_m - sy
    L = math.hypot(gx, gy)
    ts = np.arange(0.0, OWN_DELAY_S + L / v + 30.0, 0.5)
    s = np.clip((ts - OWN_DELAY_S) * v, 0.0, L)
    oe, on = sx + gx * s / L, sy + gy * s / L
    own_course = math.atan2(gx, gy)
    from sim_bridge.traffic import TrafficModel       # the targets' true motion (routes), as simulated
    model = TrafficModel.from_scenario(scenario)
    track = []                                         # per time: [(east, north, course, speed)] per target
    for k in range(len(ts)):
        if k:
            model.advance(float(ts[k] - ts[k - 1]))
        track.append([(t.east_m, t.north_m, t.course_rad, t.speed_mps) for t in model.targets])
    best = None
    for j in range(len(model.targets)):
        d = np.hypot(np.array([x[j][0] for x in track]) - oe, np.array([x[j][1] for x in track]) - on)
        k = int(np.argmin(d))
        if best is None or d[k] < best[0]:
            _, _, course, speed = track[k][j]
            rel = (math.degrees(course - own_course) + 180.0) % 360.0 - 180.0
            best = (float(d[k]), float(s[k]), float(speed), rel)
    if best is None:
        return {}
    return {"cpa0_m": round(best[0], 2), "cpa0_along_m": round(best[1], 1), "target_speed_mps": round(best[2], 3),
            "relative_course_deg": round(best[3], 1)}


def _build(template: str, rng, name: str, description: str) -> dict[str, Any]:
    L = float(rng.uniform(110.0, 150.0))
    land: list = []
    depth: list = []
    if template == "head_on":
        targets = [_head_on(rng, L)]
    elif template in ("crossing_starboard", "crossing_port"):
        targets = [_crossing(rng, L, template == "crossing_starboard")]
    elif template == "overtaking":
        targets = [_overtaking(rng, L)]
    elif template == "overtaken":
        targets = [_overtaken(rng, L)]
    elif template == "turning":
        targets = [_turning(rng, L)]
    elif template == "multi":
        n = int(rng.integers(2, 4))
        makers = [lambda k, t: _head_on(rng, L, k, t), lambda k, t: _crossing(rng, L, True, k, t),
                  lambda k, t: _crossing(rng, L, False, k, t), lambda k, t: _overtaking(rng, L, k, t)]
        picks = rng.choice(len(makers), size=n, replace=False)
        targets = [makers[int(p)](k, f"tgt-{k + 1}") for k, p in enumerate(picks)]
    else:   # channel
        land, depth, _ = _channel_chart(rng, L)
        targets = [_head_on(rng, L)]
        targets[0]["east_m"] = round(float(np.clip(targets[0]["east_m"], -10, 10)), 2)
    e_all = [0.0] + [t["east_m"] for t in targets] + [p[0] for t in targets for p in t.get("route", [])]
    n_all = [0.0, L] + [t["north_m"] for t in targets] + [p[1] for t in targets for p in t.get("route", [])]
    half_w = max(60.0, max(abs(e) for e in e_all) + MARGIN_M)
    bounds = {"east_min_m": -round(half_w, 1), "east_max_m": round(half_w, 1),
              "north_min_m": round(min(-MARGIN_M, min(n_all) - MARGIN_M), 1),
              "north_max_m": round(max(L + MARGIN_M, max(n_all) + MARGIN_M), 1)}
    return {
        "scenario": {"name": name, "description": description},
        "datum": dict(DATUM),
        "bounds": bounds,
        "chart": {"resolution_m": 1.0, "default_depth_m": 10.0, "land": _rounded(land), "depth_area": _rounded(depth)},
        "start": {"east_m": 0.0, "north_m": 0.0, "heading_deg": 0.0, "speed_mps": 0.0},
        "goal": {"east_m": 0.0, "north_m": round(L, 2), "radius_m": 3.0},
        "ownship": dict(OWNSHIP),
        "targets": targets,
        "planner": {"alpha": 0.5},
    }


def campaign(n: int, seed0: int = 0, templates=TEMPLATES) -> list[tuple[str, int, dict]]:
    """n encounters cycling through the templates: (encounter id, seed, scenario dict)."""
    out = []
    for i in range(n):
        tpl = templates[i % len(templates)]
        seed = seed0 + i // len(templates)
        out.append((f"{tpl}-{seed}", seed, make_encounter(tpl, seed)))
    return out


# --------------------------------------------------------------------------- TOML
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write non-finite number {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_table(d: dict, path: str, out: list[str], header: str | None) -> None:
    scalars = {k: v for k, v in d.items() if not isinstance(v, dict)
               and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
    if header is not None:
        out.append(header)
    for k, v in scalars.items():
        if isinstance(v, list) and not v:
            continue      # an empty array of tables is simply absent
        out.append(f"{k} = {_toml_value(v)}")
    out.append("")
    for k, v in d.items():
        sub = f"{path}.{k}" if path else k
        if isinstance(v, dict):
            _toml_table(v, sub, out, f"[{sub}]")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                _toml_table(item, sub, out, f"[[{sub}]]")


def to_toml(scenario: dict, comment: str = "") -> str:
    """A scenario dict as TOML text (the subset the scenario format uses)."""
    out = [f"# {line}" for line in comment.splitlines()] if comment else []
    for k, v in scenario.items():
        if isinstance(v, dict):
            _toml_table(v, k, out, f"[{k}]")
        elif isinstance(v, list):
            for item in v:
                _toml_table(item, k, out, f"[[{k}]]")
        else:
            raise ValueError(f"top-level key {k!r} must be a table")
    return "\n".join(out).rstrip() + "\n"


def write_scenario(scenario: dict, path: str | Path, comment: str = "") -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(to_toml(scenario, comment))
    return p


def soak_scenario(seed: int = 0, legs: int = 200) -> dict[str, Any]:
    """Open water for long runs (``bench soak``): the own ship shuttles between (0, 0) and
    (0, L); three targets shuttle on routes across and along its track, so there is
    always traffic to plan around.  ``legs``: route waypoints per target (ping-pong)."""
    rng = np.random.default_rng([seed, 99])
    L = 150.0
    shuttles = [((70.0, 0.45 * L), (-70.0, 0.45 * L), 1.2),        # crossing
                ((12.0, L + 30.0), (12.0, -30.0), 1.0),            # along the track, offset
                ((-60.0, 0.8 * L), (60.0, 0.2 * L), 1.5)]          # diagonal
    targets = []
    for k, (a, b, v) in enumerate(shuttles):
        route = [b if i % 2 == 0 else a for i in range(legs)]
        c = math.degrees(math.atan2(b[0] - a[0], b[1] - a[1]))
        t = _target(f"shuttle-{k + 1}", k, a[0], a[1], c, v * float(rng.uniform(0.9, 1.1)), rng, route=route)
        targets.append(t)
    return {
        "scenario": {"name": f"soak-{seed}", "description": "own ship shuttling through shuttling traffic (bench soak)"},
        "datum": dict(DATUM),
        "bounds": {"east_min_m": -100.0, "east_max_m": 100.0, "north_min_m": -50.0, "north_max_m": L + 50.0},
        "chart": {"resolution_m": 1.0, "default_depth_m": 10.0, "land": [], "depth_area": []},
        "start": {"east_m": 0.0, "north_m": 0.0, "heading_deg": 0.0, "speed_mps": 0.0},
        "goal": {"east_m": 0.0, "north_m": L, "radius_m": 3.0},
        "ownship": dict(OWNSHIP),
        "targets": targets,
        "planner": {"alpha": 0.5},
    }

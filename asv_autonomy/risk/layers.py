"""Risk layers, composed like Nav2 costmap layers.

Each layer turns the world into BBN evidence *states* (integers) for query
points; the compiled BBN table turns the combined evidence into event
probabilities.  Static layers (shore distance, depth, grounding course) are
rasters computed once per chart; the traffic layer is evaluated per query
point, because it depends on where the targets will be when the own ship is
there and on how the own ship moves.

How time enters (arrival-time-indexed prediction): a query point carries the
plan-clock time ``t_s`` at which the own ship would be there (the planner uses
the tree's distance-to-come divided by the cruise speed; the displayed risk map
uses straight-line distance from the own ship).  Targets are predicted to that
time with constant velocity, and CPA/TCPA/DCPA are computed from the own
ship's velocity at the point (cruise speed along the edge or, for the map,
toward the goal).  A frozen snapshot would make a crossing target a permanent
wall where it happens to be at plan time; this way the planner can pass behind
it, which is what a seaman does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asv_autonomy.world.chart import Chart

N_HEADING_BINS = 16


@dataclass(frozen=True)
class EvidenceSettings:
    """Thresholds that are not BBN states but decide them (documented in README)."""

    collision_course_dcpa_m: float = 20.0   # DCPA inside this, TCPA within horizon -> "on collision course"
    tcpa_horizon_s: float = 20.0            # CPA looked for within this horizon: further encounters are not yet critical
    grounding_lookahead_m: float = 20.0     # "on grounding course": shallow/land within this distance ahead
    grounding_step_m: float = 1.0


@dataclass(frozen=True, eq=False)
class StaticLayers:
    """Per-chart evidence rasters (read-only)."""

    shore_state: np.ndarray          # (ny, nx) int8 state of DistanceToShore
    depth_state: np.ndarray          # (ny, nx) int8 state of Depth (under-keel clearance)
    grounding_state: np.ndarray      # (K, ny, nx) int8 state of VesselOnGroundingCourse per heading bin
    east_min_m: float
    north_min_m: float
    resolution_m: float


def shore_distance_layer(chart: Chart, bbn) -> np.ndarray:
    return bbn.discretise("DistanceToShore", chart.shore_distance_m)


def depth_layer(chart: Chart, bbn) -> np.ndarray:
    ukc = chart.depth_m - chart.draught_m
    return bbn.discretise("Depth", ukc)


def grounding_course_layer(chart: Chart, bbn, settings: EvidenceSettings) -> np.ndarray:
    """(K, ny, nx): is there land or shallow water within the look-ahead on heading bin k?

    "Shallow" is the Depth node's shallowest state (UKC below its first threshold),
    so the two nodes agree on what shallow means.
    """
    shallow_ukc = bbn.thresholds["Depth"][0]
    hazard = chart.land | ((chart.depth_m - chart.draught_m) < shallow_ukc)
    ny, nx = hazard.shape
    res = chart.resolution_m
    steps = np.arange(settings.grounding_step_m, settings.grounding_lookahead_m + 1e-9, settings.grounding_step_m)
    out = np.empty((N_HEADING_BINS, ny, nx), dtype=np.int8)
    yes = bbn.positive_state["VesselOnGroundingCourse"]
    no = 1 - yes
    padded = np.pad(hazard, int(np.ceil(settings.grounding_lookahead_m / res)) + 1, constant_values=False)
    pad = (padded.shape[0] - ny) // 2
    for k in range(N_HEADING_BINS):
        psi = 2.0 * np.pi * k / N_HEADING_BINS
        ahead = np.zeros_like(hazard)
        seen = set()
        for s in steps:
            dc = int(round(s * np.sin(psi) / res))
            dr = int(round(s * np.cos(psi) / res))
            if (dr, dc) in seen or (dr, dc) == (0, 0):
                continue
            seen.add((dr, dc))
            ahead |= padded[pad + dr: pad + dr + ny, pad + dc: pad + dc + nx]
        out[k] = np.where(ahead, yes, no)
    return out


def build_static_layers(chart: Chart, bbn, settings: EvidenceSettings) -> StaticLayers:
    # int8 states: the rasters are read at random positions on the hot path, and 16 heading bins
    # of int64 would be 13 MB for a 160 m chart at 0.5 m (cache misses dominate); int8 is 1.6 MB.
    layers = StaticLayers(
        shore_state=np.ascontiguousarray(shore_distance_layer(chart, bbn), dtype=np.int8),
        depth_state=np.ascontiguousarray(depth_layer(chart, bbn), dtype=np.int8),
        grounding_state=np.ascontiguousarray(grounding_course_layer(chart, bbn, settings), dtype=np.int8),
        east_min_m=chart.bounds.east_min_m,
        north_min_m=chart.bounds.north_min_m,
        resolution_m=chart.resolution_m,
    )
    for a in (layers.shore_state, layers.depth_state, layers.grounding_state):
        a.setflags(write=False)
    return layers


def traffic_arrays(targets, safety_radius_m: float) -> np.ndarray:
    """(T, 6) float64: east, north, v_east, v_north, stamp, hard radius (target hull + own domain
    + any extra berth for a manoeuvring target)."""
    rows = [(t.east_m, t.north_m, *t.velocity_mps, t.stamp_s, t.domain_radius_m(safety_radius_m)) for t in targets]
    arr = np.array(rows, dtype=np.float64).reshape(-1, 6)
    return np.ascontiguousarray(arr)

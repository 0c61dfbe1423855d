"""Plan consistency: with a reference path in the snapshot (the plan being followed), it is
re-joined from where the boat is and refined on the new snapshot, and a fresh path replaces it
only if its cost is lower by more than ``planner.path_hysteresis`` (docs/decisions/217-followed-path.md).
The followed path is judged with the planning margins round targets (margin, growth, time sweep)
only ``planner.keep_target_horizon_s`` ahead, the exact domain beyond: a margin conflict a
constant-velocity prediction puts 30-80 s out moves with every track update, and where it
disqualified the followed path the boat swung between two ways round at almost every replan.

Never relaxed; ``path_hysteresis = 0`` turns it off.  Which candidate the plan takes in the end
is the strategy's one rule (the timed margin round targets may overrule the hysteresis).
"""

from __future__ import annotations

import math

import numpy as np

from asv_autonomy.geo import cumulative_length_m, polyline_distance, project_arc_length
from asv_autonomy.planning.core.path import evaluate_path
from asv_autonomy.planning.post.refine import refine_path
from asv_autonomy.planning.rules.base import Rule

RULE = Rule("followed_path", settings=("path_hysteresis", "keep_target_horizon_s"),
            # target domains carry the planning margins (target_margin_m, growth, time sweep) only up
            # to this long (s) after t0_s, the exact domain beyond; 1e18: the whole prediction
            cfg_fields=(("target_horizon_s", "float", 1e18),), record="217-followed-path")

# How many vertices beyond the rejoin point a re-joined followed path may aim at instead.
REJOIN_MAX_VERTICES = 3


def reference_candidate(snapshot, prep, settings, rng):
    """The path being followed, re-joined from the own ship and refined on the new snapshot:
    (path, J) if it is still valid, else None."""
    ref = snapshot.reference_path_enu_m
    if ref is None or settings.path_hysteresis <= 0.0:
        return None
    ref = np.asarray(ref, dtype=np.float64).reshape(-1, 2)
    if len(ref) < 2 or not np.all(np.isfinite(ref)):
        return None
    if math.hypot(ref[-1, 0] - snapshot.goal.east_m, ref[-1, 1] - snapshot.goal.north_m) > snapshot.goal.radius_m:
        return None     # an escape manoeuvre (it ends short of the goal): nothing to keep
    o = np.array(prep.problem.start_enu_m)
    if float(polyline_distance(o, ref)[0]) > 2.0 * settings.step_m:
        return None     # far off the old path: rejoining it is not "keeping" it
    cfg = prep.cfg._replace(target_horizon_s=float(settings.keep_target_horizon_s))
    for cand in rejoin_candidates(ref, o, settings.step_m):
        if evaluate_path(prep.rd, cfg, cand)[0]:
            path, j = refine_path(prep.rd, cfg, cand, int(settings.refine_iterations), rng)
            return (path, float(j)) if math.isfinite(j) else None
    return None


def preferred(tree_j: float, followed_j: float, settings) -> bool:
    """Is the followed path preferred to a fresh one of cost ``tree_j`` (inf: none)?"""
    return not (tree_j < (1.0 - settings.path_hysteresis) * followed_j)


def rejoin_candidates(ref: np.ndarray, o: np.ndarray, step_m: float):
    """Ways from ``o`` back onto the polyline ``ref``, a step ahead of the closest point (not
    at it: no turn back toward the old track): at that point, then at the vertices beyond it.
    The point alone can leave a leg of centimetres before the next corner of ``ref``, a corner
    no turning circle fits into."""
    s_seg = cumulative_length_m(ref)
    s_ahead = project_arc_length(ref, float(o[0]), float(o[1])) + step_m
    if s_ahead >= s_seg[-1]:
        yield np.ascontiguousarray(np.vstack([o, ref[-1]]))
        return
    k = int(np.searchsorted(s_seg, s_ahead, side="right"))   # ref[k] is the first vertex beyond
    p = ref[k - 1] + (s_ahead - s_seg[k - 1]) / max(s_seg[k] - s_seg[k - 1], 1e-12) * (ref[k] - ref[k - 1])
    yield np.ascontiguousarray(np.vstack([o, p, ref[k:]]))
    for i in range(k, min(k + REJOIN_MAX_VERTICES, len(ref))):
        yield np.ascontiguousarray(np.vstack([o, ref[i:]]))

"""The check itself: a timed track against land clearance and the targets' domains (pure).

* **Land**: at every point (the track densified to ``max_step_m``) the chart's clearance - the
  distance to non-navigable water, land or water shallower than the draught - is at least
  ``land_clearance_m`` plus the chart's lookup margin (half a cell's diagonal: the raster's own
  error).
* **Targets**: at every point's time, each target - predicted at constant velocity from its last
  report, as everywhere in this project - is no nearer than its domain: hull radius + the own
  safety radius + any extra berth the track store gives a target that turned recently.
* Entries into a domain later than ``horizon_s`` from ``from_s`` do not make the track invalid:
  they are reported (``later``) so the caller re-plans now; land is checked to the end.

Relaxations (granted by the node's policy, :mod:`asv_autonomy.safety.policy`):

* **escape from a target**: a plan that starts inside (or at the edge of) a target's domain
  cannot keep it; for the targets named, the track need only keep the separation that holding
  at the start would keep at each moment (``min(domain, |target(t) - start|)``);
* **leaving a shore**: a start closer to land than the clearance asks for; the requirement
  grows from the start's own clearance by ``SHORE_SLOPE`` metres per metre away from it (beyond
  one cell's diagonal), up to the full clearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from asv_autonomy.world.tracks import distance_to_box_m

# Leaving a shore: the clearance asked grows this many metres per metre away from the start.
SHORE_SLOPE = 0.5


@dataclass(frozen=True)
class Relaxations:
    """What the policy grants one track (none by default)."""

    escape_targets: frozenset = field(default_factory=frozenset)   # target ids
    start_enu_m: tuple[float, float] | None = None                  # where the track starts (escape, shore)
    start_clearance_m: float | None = None                          # the start's own clearance (leaving a shore)


@dataclass(frozen=True)
class Verdict:
    valid: bool
    reason: str = ""                    # "", "expired", "land_clearance", "target_domain"
    detail: str = ""
    first_violation_s: float | None = None
    later: str = ""                     # "target_domain_later": a domain entered beyond the horizon
    min_clearance_m: float = math.inf   # least clearance to non-navigable water along the track
    min_margin_m: float = math.inf      # least distance outside any target's domain (negative: inside)


def densify_track(t_s, east_m, north_m, max_step_m: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The track with points added (linear in position and time) so that no two consecutive points
    are more than ``max_step_m`` apart."""
    t = np.asarray(t_s, dtype=float)
    e = np.asarray(east_m, dtype=float)
    n = np.asarray(north_m, dtype=float)
    if len(t) < 2:
        return t, e, n
    seg = np.hypot(np.diff(e), np.diff(n))
    k = np.maximum(1, np.ceil(seg / max_step_m).astype(int))
    f = np.concatenate([np.arange(m) / m for m in k])
    idx = np.repeat(np.arange(len(seg)), k)
    out = [np.concatenate([a[idx] + f * np.diff(a)[idx], a[-1:]]) for a in (t, e, n)]
    return out[0], out[1], out[2]


def check_trajectory(t_s, east_m, north_m, *, chart, targets, safety_radius_m: float, land_clearance_m: float,
                     from_s: float, horizon_s: float | None = None, relaxations: Relaxations = Relaxations(),
                     max_step_m: float = 0.5) -> Verdict:
    """Check the part of a timed track from ``from_s`` on (see the module docstring).  ``targets``:
    :class:`~asv_autonomy.world.tracks.TargetState` (``position_at``, ``domain_radius_m``)."""
    t = np.asarray(t_s, dtype=float)
    e = np.asarray(east_m, dtype=float)
    n = np.asarray(north_m, dtype=float)
    if len(t) == 0 or not t[-1] >= from_s:
        return Verdict(False, "expired", "the track ended before the time checked from")
    if len(t) >= 2 and t[0] < from_s:
        # from the point the track has at from_s on
        j = int(np.searchsorted(t, from_s, side="right"))
        f = (from_s - t[j - 1]) / (t[j] - t[j - 1]) if t[j] > t[j - 1] else 0.0
        t0, e0, n0 = from_s, e[j - 1] + f * (e[j] - e[j - 1]), n[j - 1] + f * (n[j] - n[j - 1])
        t, e, n = np.concatenate([[t0], t[j:]]), np.concatenate([[e0], e[j:]]), np.concatenate([[n0], n[j:]])
    t, e, n = densify_track(t, e, n, max_step_m)

    # land
    clear = np.asarray(chart.clearance_at(e, n), dtype=float)
    need = np.full_like(clear, float(land_clearance_m) + float(chart.lookup_margin_m))
    r = relaxations
    if r.start_clearance_m is not None and r.start_enu_m is not None and r.start_clearance_m < need[0]:
        d = np.hypot(e - r.start_enu_m[0], n - r.start_enu_m[1]) - math.sqrt(2.0) * float(chart.resolution_m)
        need = np.minimum(need, r.start_clearance_m + SHORE_SLOPE * np.maximum(d, 0.0))
    min_clear = float(np.min(clear))
    bad = np.flatnonzero(clear < need)
    if len(bad):
        k = int(bad[0])
        return Verdict(False, "land_clearance", f"{clear[k]:.2f} m from non-navigable water at t = {t[k]:.1f} s "
                       f"({e[k]:.1f}, {n[k]:.1f}); {need[k]:.2f} m needed", float(t[k]), "", min_clear)

    # targets: nearest first by a lower bound on their margin, so that the many a busy harbour
    # holds far away are never walked; the verdict is that of walking them all in the caller's order
    soon = np.ones(len(t), dtype=bool) if horizon_s is None else t <= from_s + float(horizon_s)
    targets = list(targets)
    bound = _margin_bounds(targets, t, e, n, safety_radius_m)
    # (time, caller's index, text) of the first entry per target: the least is the first entry in
    # time, a tie going to the target the caller named first
    soon_entries, later_entries = [], []
    min_margin = math.inf
    for j in np.argsort(bound, kind="stable"):
        if bound[j] > 0.0 and bound[j] >= min_margin:
            break                       # neither inside its domain nor nearer than one walked
        tg = targets[j]
        te, tn = tg.position_at(t)
        dist = np.hypot(te - e, tn - n)
        dom = float(tg.domain_radius_m(safety_radius_m))
        req = np.full_like(dist, dom)
        if tg.track_id in r.escape_targets and r.start_enu_m is not None:
            req = np.minimum(req, np.hypot(te - r.start_enu_m[0], tn - r.start_enu_m[1]))
        min_margin = min(min_margin, float(np.min(dist - dom)))
        inside = dist * dist < req * req - 1e-9
        for mask, entries in ((inside & soon, soon_entries), (inside & ~soon, later_entries)):
            hit = np.flatnonzero(mask)
            if len(hit):
                k = int(hit[0])
                entries.append((float(t[k]), int(j),
                                f"{tg.track_id}: {dist[k]:.2f} m at t = {t[k]:.1f} s, domain {req[k]:.2f} m"))
    first_soon = min(soon_entries, default=None)
    first_later = min(later_entries, default=None)
    if first_soon is not None:
        return Verdict(False, "target_domain", first_soon[2], first_soon[0], "", min_clear, min_margin)
    return Verdict(True, "", first_later[2] if first_later else "", None,
                   "target_domain_later" if first_later else "", min_clear, min_margin)


def _margin_bounds(targets, t, e, n, safety_radius_m: float) -> np.ndarray:
    """Per target, a lower bound on its least margin (distance - domain) over the track: its
    distance at mid-track from the track's bounding box, less the way it can go in half the
    track's duration.  -inf where the target does not say its velocity (walked always)."""
    out = np.full(len(targets), -math.inf)
    if not len(targets) or not len(t):
        return out
    t_mid, half_s = 0.5 * (float(t[0]) + float(t[-1])), 0.5 * (float(t[-1]) - float(t[0]))
    e0, e1, n0, n1 = float(np.min(e)), float(np.max(e)), float(np.min(n)), float(np.max(n))
    for j, tg in enumerate(targets):
        vel = getattr(tg, "velocity_mps", None)
        if vel is None:
            continue
        pe, pn = tg.position_at(t_mid)
        gap = distance_to_box_m(float(pe), float(pn), e0, e1, n0, n1)
        out[j] = gap - math.hypot(*vel) * half_s - float(tg.domain_radius_m(safety_radius_m)) - 1e-6   # rounding
    return out

"""`asv-autonomy bench freeze`: today's planner behaviour as a table of plan digests, to hold a
refactoring against.

    asv-autonomy bench freeze --write results/behaviour/digests.json    # before moving code
    asv-autonomy bench freeze --compare results/behaviour/digests.json  # after: which moments changed

The moments: the shipped scenes at 0 and 20 s (three seeds each), and every encounter template
(five seeds) planned from the start, from 30 % and 55 % of the way to the goal under way at
cruise speed toward it, and 3 s before the closest approach sailing straight for the goal would
make, the targets where the scene has them then - the states where the start cone, turning
circle, passing sides, escape and speed ladder decide.  Every plan is made on an
iteration budget only (no wall-clock termination: the same inputs give the same plan on any
machine), and digested: the smoothed path and the timed trajectory (rounded to 1e-6), the
fallbacks, the speed fraction - or the planning error's code.  A pure move of code keeps every
digest; anything else names the moments it changed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--write", default=None, metavar="FILE", help="write the digests here")
    p.add_argument("--compare", default=None, metavar="FILE", help="compare with digests written before")
    p.add_argument("--seeds", type=int, default=5, help="encounter seeds per template (default 5)")
    p.add_argument("--checks", action="store_true",
                   help="also judge every moment's plan, at its start and 5, 10, 20 s on (the targets moved on), "
                        "by the independent safety check and by the planner's own exact check: how often they agree")


DETERMINISTIC = {"time_budget_s": 1e9, "max_time_s": 1e9, "slow_max_time_s": 1e9}


def moments(n_seeds: int = 5):
    """(name, snapshot, settings dict, seed) of every moment."""
    from asv_autonomy.scenario import load_scenario, parse_scenario
    from asv_autonomy.world.snapshot import OwnShipState
    from asv_autonomy_tools.experiments import encounters as enc
    for scene in ("harbour", "channel", "open_water"):
        sc = load_scenario(scene)
        for t in (0.0, 20.0):
            for seed in range(3):
                yield f"{scene}@{t:g}#{seed}", sc.snapshot(t), dict(sc.planner), seed
    for tpl in enc.TEMPLATES:
        for s in range(n_seeds):
            sc = parse_scenario(enc.make_encounter(tpl, s), f"{tpl}-{s}")
            yield f"{tpl}-{s}@start", sc.snapshot(0.0), dict(sc.planner), s
            d_e, d_n = sc.goal.east_m - sc.start.east_m, sc.goal.north_m - sc.start.north_m
            dist = math.hypot(d_e, d_n)
            v = sc.limits.cruise_speed_mps
            heading = math.atan2(d_e, d_n) % (2 * math.pi)
            for frac in (0.3, 0.55):
                t = frac * dist / v
                snap = sc.snapshot(t)
                own = OwnShipState(sc.start.east_m + frac * d_e, sc.start.north_m + frac * d_n, heading, v, heading, t)
                yield f"{tpl}-{s}@{frac:g}", replace(snap, ownship=own), dict(sc.planner), s
            # 3 s before the closest approach a boat sailing straight for the goal would make: inside
            # or at the edge of a target's domain (the escape rule, the speed ladder)
            ts = np.arange(0.0, dist / v, 0.5)
            pos = np.column_stack([sc.start.east_m + d_e * ts * v / dist, sc.start.north_m + d_n * ts * v / dist])
            near = []
            for tg in sc.targets:
                for i, t in enumerate(ts):
                    st = tg.state_at(float(t))
                    near.append((math.hypot(st.east_m - pos[i, 0], st.north_m - pos[i, 1]), float(t)))
            if near:
                t = max(0.0, min(near)[1] - 3.0)
                k = t * v / dist
                own = OwnShipState(sc.start.east_m + k * d_e, sc.start.north_m + k * d_n, heading, v, heading, t)
                yield f"{tpl}-{s}@cpa-3s", replace(sc.snapshot(t), ownship=own), dict(sc.planner), s


def digest(plan) -> str:
    tr = plan.trajectory
    h = hashlib.sha1()
    for a in (plan.smoothed_enu_m, tr.t_s, tr.east_m, tr.north_m, tr.speed_mps):
        h.update(np.round(np.asarray(a, dtype=float), 6).tobytes())
    h.update(json.dumps([list(plan.fallbacks), round(plan.speed_fraction, 6)]).encode())
    return h.hexdigest()[:16]


def compare_checks(n_seeds: int) -> dict:
    """(safety check, planner exact check) verdict pairs over every moment's plan at 0, 5, 10, 20 s on,
    and with the targets turned 45 or 90 degrees."""
    from collections import Counter
    from asv_autonomy.node.app import plan_checker
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.planning import pipeline
    from asv_autonomy.planning.pipeline import plan as make_plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.planning.types import PlanningError
    from asv_autonomy.risk.model import load_risk_model
    risk = load_risk_model()
    cfg = parse_config({})
    pairs: Counter = Counter()
    examples = []
    for name, snap, planner, seed in moments(n_seeds):
        settings = PlannerSettings.from_dict({**planner, **DETERMINISTIC})
        try:
            p = make_plan(snap, settings, risk, seed=seed, plan_id=name)
        except PlanningError:
            continue
        checker = plan_checker(cfg, risk, settings)
        for dt, turn in ((0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (20.0, 0.0), (5.0, 0.8), (5.0, -0.8), (10.0, 1.6)):
            # the targets as they turned (by ``turn`` rad at the snapshot's time) and moved on: plans
            # that were valid meet them, or not
            turned = [replace(t, course_rad=t.course_rad + turn) for t in snap.targets]
            later = replace(snap, stamp_s=snap.stamp_s + dt, targets=tuple(turned))
            node = checker(p, later, snap.stamp_s + dt)
            planner_view = pipeline.check_plan(p, later, risk, settings, from_time_s=snap.stamp_s + dt,
                                               target_horizon_s=cfg.replan.check_horizon_s)
            key = ("valid" if node.valid else node.reason, "valid" if planner_view.valid else planner_view.reason)
            pairs[key] += 1
            if key[0] != key[1] and len(examples) < 20:
                examples.append(f"{name} +{dt:g} s, targets turned {turn:+g} rad: safety {key[0]} ({node.detail}), "
                                f"planner {key[1]}")
    return {"pairs": {f"{a} | {b}": c for (a, b), c in sorted(pairs.items())}, "disagreements": examples}


def run(n_seeds: int) -> dict:
    from tqdm import tqdm
    from asv_autonomy.planning.pipeline import plan as make_plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.planning.types import PlanningError
    from asv_autonomy.risk.model import load_risk_model
    risk = load_risk_model()
    out = {}
    items = list(moments(n_seeds))
    for name, snap, planner, seed in tqdm(items, desc="bench freeze", unit="plan"):
        settings = PlannerSettings.from_dict({**planner, **DETERMINISTIC})
        try:
            p = make_plan(snap, settings, risk, seed=seed, plan_id=name)
            out[name] = {"digest": digest(p), "length_m": round(float(p.length_m), 3),
                         "fallbacks": list(p.fallbacks), "speed_fraction": round(p.speed_fraction, 3),
                         "escape": "escape" in p.fallbacks}
        except PlanningError as exc:
            out[name] = {"error": exc.code}
    return out


def main(args) -> int:
    if args.checks:
        res = compare_checks(args.seeds)
        total = sum(res["pairs"].values())
        agree = sum(c for k, c in res["pairs"].items() if k.split(" | ")[0] == k.split(" | ")[1])
        sys.stdout.write(f"safety check | planner's exact check, over {total} (plan, time) pairs: "
                         f"{agree} agree ({100.0 * agree / max(total, 1):.1f} %)\n")
        for k, c in res["pairs"].items():
            sys.stdout.write(f"  {k}: {c}\n")
        for line in res["disagreements"]:
            sys.stdout.write(f"  {line}\n")
        return 0
    got = run(args.seeds)
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).resolve().parent).stdout.strip()
    except OSError:
        commit = ""
    doc = {"commit": commit, "moments": got}
    if args.write:
        Path(args.write).parent.mkdir(parents=True, exist_ok=True)
        Path(args.write).write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    errors = sum("error" in v for v in got.values())
    sys.stdout.write(f"{len(got)} moments, {len(got) - errors} plans, {errors} planning errors\n")
    if args.compare:
        before = json.loads(Path(args.compare).read_text())["moments"]
        changed = [k for k in sorted(set(before) | set(got)) if before.get(k) != got.get(k)]
        same = len(got) - len(changed)
        sys.stdout.write(f"against {args.compare}: {same} identical, {len(changed)} changed\n")
        for k in changed:
            sys.stdout.write(f"  {k}: {before.get(k)} -> {got.get(k)}\n")
        return 0 if not changed else 1
    return 0

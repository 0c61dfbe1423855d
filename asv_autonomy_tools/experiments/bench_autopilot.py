"""`asv-autonomy bench autopilot`: the closed loop on each shipped scene, side by side - our
simulator (sim_bridge) against ArduPilot Rover SITL, and each way of commanding the boat
(GUIDED setpoints against AUTO missions).

    asv-autonomy bench autopilot                                  # every scene, sim and SITL, guided
    asv-autonomy bench autopilot --commands guided,mission --autopilots sitl --speedup 4
    asv-autonomy bench autopilot --scenes harbour --seeds 0,1,2 --out out/ap

Each run is the demo (`asv-autonomy demo SCENE [--sitl] --set mavlink.command=C`); its report
goes as one line into OUT/results.jsonl (a run already there is not run again: a stopped bench
resumes) and the table into OUT/bench_autopilot.md: arrival against the plan the boat set off
on, stops under way, mode changes, what went to the autopilot, closest approach to each target
and to land, collisions and groundings, rejected messages.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path

log = logging.getLogger(__name__)


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenes", default="harbour,open_water,channel", help="comma-separated shipped scenes or TOML files")
    p.add_argument("--autopilots", default="sim,sitl",
                   help="sim (our simulator), sitl (ArduPilot Rover SITL, started per run), comma-separated")
    p.add_argument("--commands", default="guided", help="guided, mission (mavlink.command), comma-separated")
    p.add_argument("--seeds", default="0", help="comma-separated seeds")
    p.add_argument("--speedup", type=float, default=4.0, help="simulated seconds per real second (both autopilots)")
    p.add_argument("--sitl", default=None, metavar="PATH", help="SITL binary or start script (default as the demo's)")
    p.add_argument("--timeout-s", type=float, default=300.0)
    p.add_argument("--out", default="out/bench_autopilot", help="results directory (results.jsonl, bench_autopilot.md)")


def _key(scene: str, autopilot: str, command: str, seed: int) -> str:
    return f"{scene}|{autopilot}|{command}|{seed}"


def run_one(scene: str, autopilot: str, command: str, seed: int, speedup: float, timeout_s: float,
            sitl_path: str | None, logs_dir: Path) -> dict:
    from asv_autonomy_tools import demo
    p = argparse.ArgumentParser()
    demo.configure_parser(p)
    argv = [scene, "--speedup", repr(speedup), "--seed", str(seed), "--headless", "--no-monitor",
            "--timeout-s", repr(timeout_s), "--set", f"mavlink.command={command}", "--keep-logs", str(logs_dir)]
    if autopilot == "sitl":
        argv += ["--sitl"] + ([sitl_path] if sitl_path else [])
    logs_dir.mkdir(parents=True, exist_ok=True)
    r = demo.run_demo(p.parse_args(argv), out=open(logs_dir / "progress.txt", "w"))
    return {"key": _key(scene, autopilot, command, seed), "scene": scene, "autopilot": autopilot,
            "command": command, "seed": seed, "speedup": speedup, **{k: r.get(k) for k in KEEP}}


KEEP = ("arrived", "arrival_time_s", "sailed_s", "planned_s", "stops", "path_length_m", "min_distance_target_m",
        "min_hull_margin_m", "min_distance_land_m", "min_clearance_m", "collisions", "groundings", "mode_changes",
        "vehicle_holds", "uploads", "setpoints", "plans_followed", "rejected", "replans", "wall_time_s", "planner")


def table(rows: list[dict]) -> str:
    f = lambda x, nd=1: "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"
    out = ["| scene | autopilot | command | seed | sailed from engaging (s) | the plan set off on (s) | ratio | stops | "
           "mode changes / HOLD | uploads / setpoints | path (m) | closest target, hull margin (m) | land (m) | "
           "collisions / groundings | rejected |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["scene"], r["seed"], r["command"], r["autopilot"])):
        arr, plan = r.get("sailed_s"), r.get("planned_s")
        ratio = arr / plan if r.get("arrived") and arr and plan else None
        margins = r.get("min_hull_margin_m") or {}
        closest = ", ".join(f"{k} {f(v)}" for k, v in sorted(margins.items())) or "-"
        out.append(f"| {r['scene']} | {r['autopilot']} | {r['command']} | {r['seed']} | "
                   f"{f(arr) if r.get('arrived') else 'NO'} | {f(plan)} | {f(ratio, 2)} | {len(r.get('stops') or [])} | "
                   f"{r.get('mode_changes')} / {r.get('vehicle_holds')} | {r.get('uploads')} / {r.get('setpoints')} | "
                   f"{f(r.get('path_length_m'))} | {closest} | {f(r.get('min_distance_land_m'))} | "
                   f"{r.get('collisions')} / {r.get('groundings')} | {sum((r.get('rejected') or {}).values())} |")
    return "\n".join(out) + "\n"


def main(args) -> int:
    from tqdm import tqdm
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = out / "results.jsonl"
    done = {}
    if res.exists():
        for line in res.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                done[r["key"]] = r
    combos = [(sc, ap, cmd, int(seed)) for sc in args.scenes.split(",") for seed in args.seeds.split(",")
              for cmd in args.commands.split(",") for ap in args.autopilots.split(",")]
    for sc, ap, cmd, seed in combos:
        if ap not in ("sim", "sitl") or cmd not in ("guided", "mission"):
            print(f"unknown autopilot {ap!r} or command {cmd!r} (autopilots: sim, sitl; commands: guided, mission)",
                  file=sys.stderr)
            return 2
    todo = [c for c in combos if _key(*c) not in done]
    with open(res, "a") as f:
        for sc, ap, cmd, seed in tqdm(todo, desc="closed-loop runs", unit="run"):
            try:
                r = run_one(sc, ap, cmd, seed, args.speedup, args.timeout_s, args.sitl,
                            out / "logs" / f"{sc}-{ap}-{cmd}-{seed}")
            except Exception as exc:           # one failed run is a row that says so, not the end
                log.exception("run %s failed", _key(sc, ap, cmd, seed))
                r = {"key": _key(sc, ap, cmd, seed), "scene": sc, "autopilot": ap, "command": cmd, "seed": seed,
                     "error": str(exc)[:500]}
            done[r["key"]] = r
            f.write(json.dumps(r) + "\n")
            f.flush()
    rows = [done[_key(*c)] for c in combos if "error" not in done[_key(*c)]]
    text = table(rows)
    errors = [done[_key(*c)] for c in combos if "error" in done[_key(*c)]]
    if errors:
        text += "\nfailed runs: " + "; ".join(f"{e['key']}: {e['error']}" for e in errors) + "\n"
    (out / "bench_autopilot.md").write_text(text)
    sys.stdout.write(text)
    return 0

"""`asv-autonomy bench lockstep`: the lock-step loop beside the wall-clock loop on the same encounters.

    asv-autonomy bench lockstep -n 16 --speedup 2 --out out/bench_lockstep     # run both, in turn
    asv-autonomy bench lockstep --compare LOCKSTEP_DIR WALLCLOCK_DIR           # two campaigns' results

Each encounter runs once in lock-step and once in the wall-clock loop (``bench safety``'s runs,
one after the other, so the machine's load falls on both alike); the table gives the wall time per
run of each (median, and the median of the per-encounter ratio) and what the two loops made of
each encounter: arrival and its time, closest approach (domain distance), violations.  Timing
differs by design - the wall-clock planner's latency is whatever the loaded machine took, K-fold
in simulated time at speed-up K - so small differences are expected; a run that arrives in one
loop and not the other, or violates the domain in one only, is a qualitative difference and is
listed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from asv_autonomy_tools.experiments import bench_safety


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("-n", "--encounters", type=int, default=16, help="seeded encounters (default 16: two per template)")
    p.add_argument("--alphas", default="0.5", help="alphas, comma-separated (default 0.5)")
    p.add_argument("--speedup", type=float, default=2.0, help="the wall-clock loop's speed-up (default 2)")
    p.add_argument("--latency", default=None, metavar="MODEL", help="the lock-step planner latency model")
    p.add_argument("--timeout-s", type=float, default=bench_safety.DEFAULT_TIMEOUT_S)
    p.add_argument("--out", default="out/bench_lockstep", help="results: lockstep/ and wallclock/ campaign directories")
    p.add_argument("--compare", nargs=2, default=None, metavar=("LOCKSTEP_DIR", "WALLCLOCK_DIR"),
                   help="no runs: compare these two campaign directories on the runs both hold")
    p.add_argument("--doc", default=None, metavar="FILE", help="also write the table here (Markdown)")


def _load(d: Path) -> dict[str, dict]:
    return {r["key"]: r for r in bench_safety.load_results(Path(d) / "results.jsonl")}


def _f(x, d=1) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{d}f}"


def compare(lock: dict[str, dict], wall: dict[str, dict]) -> dict:
    """Per common run key: both loops' outcomes; the summary of their differences (pure)."""
    keys = sorted(set(lock) & set(wall))
    rows, qual = [], []
    for k in keys:
        a, b = lock[k], wall[k]
        row = {"key": k, "arrived": (bool(a.get("arrived")), bool(b.get("arrived"))),
               "time_overhead": (a.get("time_overhead"), b.get("time_overhead")),
               "domain_m": (a.get("min_domain_m"), b.get("min_domain_m")),
               "violation": (bool(a.get("collision")), bool(b.get("collision"))),
               "error": (a.get("error"), b.get("error")), "wall_s": (a.get("wall_s"), b.get("wall_s")),
               "holds": (a.get("holds"), b.get("holds")), "replans": (a.get("replans"), b.get("replans"))}
        rows.append(row)
        if row["arrived"][0] != row["arrived"][1] or row["violation"][0] != row["violation"][1] or any(row["error"]):
            qual.append(k)
    dd = [r["domain_m"][0] - r["domain_m"][1] for r in rows if None not in r["domain_m"]]
    dt = [r["time_overhead"][0] - r["time_overhead"][1] for r in rows if None not in r["time_overhead"]]
    ratio = [r["wall_s"][0] / r["wall_s"][1] for r in rows if r["wall_s"][0] and r["wall_s"][1]]
    q = lambda xs, p: float(np.percentile(xs, p)) if xs else math.nan
    return {"rows": rows, "qualitative": qual, "pairs": len(rows),
            "domain_diff_m": {"median": q(dd, 50), "p5": q(dd, 5), "p95": q(dd, 95),
                              "abs_median": q([abs(x) for x in dd], 50)},
            "time_overhead_diff": {"median": q(dt, 50), "abs_median": q([abs(x) for x in dt], 50)},
            "wall_s": {"lockstep_median": q([r["wall_s"][0] for r in rows if r["wall_s"][0]], 50),
                       "wallclock_median": q([r["wall_s"][1] for r in rows if r["wall_s"][1]], 50),
                       "ratio_median": q(ratio, 50)}}


def markdown(c: dict, title: str) -> str:
    w = c["wall_s"]
    lines = [f"# {title}", "",
             f"{c['pairs']} runs in both loops.  Wall time per run (one worker, whole run): lock-step median "
             f"{_f(w['lockstep_median'])} s, wall-clock median {_f(w['wallclock_median'])} s; per-run ratio "
             f"lock-step / wall-clock median {_f(w['ratio_median'], 3)}.", "",
             f"Closest approach (domain distance), lock-step minus wall-clock: median {_f(c['domain_diff_m']['median'])} m "
             f"(p5 {_f(c['domain_diff_m']['p5'])}, p95 {_f(c['domain_diff_m']['p95'])}; median of |difference| "
             f"{_f(c['domain_diff_m']['abs_median'])} m).  Time overhead over the straight line, lock-step minus "
             f"wall-clock: median {_f(100 * c['time_overhead_diff']['median'], 1)} points (median |difference| "
             f"{_f(100 * c['time_overhead_diff']['abs_median'], 1)}).", "",
             "Qualitative differences (arrived in one loop only, violated the domain in one only, or an error): "
             + (", ".join(f"`{k}`" for k in c["qualitative"]) if c["qualitative"] else "none") + ".", "",
             "| run | arrived (lock-step / wall-clock) | time overhead % | domain distance m | violation "
             "| HOLDs en route | replans | wall s |", "|---|---|---|---|---|---|---|---|"]
    yn = lambda b: "yes" if b else "NO"
    pc = lambda x: "-" if x is None else f"{100 * x:.0f}"
    for r in c["rows"]:
        lines.append(f"| {r['key']} | {yn(r['arrived'][0])} / {yn(r['arrived'][1])} "
                     f"| {pc(r['time_overhead'][0])} / {pc(r['time_overhead'][1])} "
                     f"| {_f(r['domain_m'][0])} / {_f(r['domain_m'][1])} "
                     f"| {'YES' if r['violation'][0] else 'no'} / {'YES' if r['violation'][1] else 'no'} "
                     f"| {r['holds'][0]} / {r['holds'][1]} | {r['replans'][0]} / {r['replans'][1]} "
                     f"| {_f(r['wall_s'][0])} / {_f(r['wall_s'][1])} |")
    return "\n".join(lines) + "\n"


def main(args) -> int:
    if args.compare:
        a, b = (Path(x) for x in args.compare)
        missing = [str(d) for d in (a, b) if not (d / "results.jsonl").exists()]
        if missing:
            print(f"error: no results.jsonl in {', '.join(missing)}", file=sys.stderr)
            return 2
        c = compare(_load(a), _load(b))
        md = markdown(c, f"Lock-step ({a}) beside the wall-clock loop ({b})")
    else:
        try:
            alphas = [float(x) for x in str(args.alphas).split(",") if x.strip()]
        except ValueError:
            print(f"error: --alphas {args.alphas!r}: numbers expected", file=sys.stderr)
            return 2
        if args.encounters < 1 or not alphas or not args.speedup > 0:
            print("error: -n must be >= 1, --alphas non-empty, --speedup > 0", file=sys.stderr)
            return 2
        out = Path(args.out)
        lock_dir, wall_dir = out / "lockstep", out / "wallclock"
        # in turn, one run of each: the machine's load falls on both loops alike
        for i in range(args.encounters):
            for mode, d, speedup in (("lockstep", lock_dir, None), ("wallclock", wall_dir, args.speedup)):
                try:
                    bench_safety.run_campaign(i + 1, alphas, out_dir=d, speedup=speedup, timeout_s=args.timeout_s,
                                              jobs=1, progress=False, record_failures=False, mode=mode,
                                              latency=args.latency if mode == "lockstep" else None)
                except ValueError as exc:
                    print(f"error: {exc}", file=sys.stderr)
                    return 2
        c = compare(_load(lock_dir), _load(wall_dir))
        md = markdown(c, f"Lock-step beside the wall-clock loop at speed-up {args.speedup:g}")
        md += (f"\nCommand: `asv-autonomy bench lockstep -n {args.encounters} --alphas {args.alphas} "
               f"--speedup {args.speedup:g}" + (f" --latency {args.latency}" if args.latency else "") + "`\n")
        (out / "compare.json").write_text(json.dumps(c, indent=2, default=str) + "\n")
    if args.doc:
        Path(args.doc).parent.mkdir(parents=True, exist_ok=True)
        Path(args.doc).write_text(md)
    sys.stdout.write(md)
    return 0 if not c["qualitative"] else 1


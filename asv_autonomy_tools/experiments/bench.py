"""`asv-autonomy bench <name>`: the project's own benchmark harness (medians, p95, ratios)."""

from __future__ import annotations

import argparse
import importlib

BENCHES = {
    "paper": ("asv_autonomy_tools.experiments.bench_paper", "the paper's table: alpha sweep, N seeded trials on harbour"),
    "planner": ("asv_autonomy_tools.experiments.bench_planner", "pipeline time and J/J* on the shipped scenes, map throughput"),
    "node": ("asv_autonomy_tools.experiments.bench_node", "end-to-end replanning latency over Zenoh, ingest throughput"),
    "mission": ("asv_autonomy_tools.experiments.bench_mission", "MAVLink mission upload time for 10/50/200 items"),
    "safety": ("asv_autonomy_tools.experiments.bench_safety", "closed-loop Monte Carlo safety campaign"),
    "lockstep": ("asv_autonomy_tools.experiments.bench_lockstep",
                 "the lock-step loop beside the wall-clock loop on the same encounters: wall time per run, outcomes"),
    "soak": ("asv_autonomy_tools.experiments.bench_soak", "continuous demo loop: RSS and planning-time drift"),
    "freeze": ("asv_autonomy_tools.experiments.bench_freeze",
               "plan digests of fixed moments (scenes, encounters under way): hold a refactoring against them"),
    "monitor": ("asv_autonomy_tools.experiments.bench_monitor",
                "web monitor: ingest and build costs, put -> page latency; --link: bytes/s of a page during the demo"),
    "autopilot": ("asv_autonomy_tools.experiments.bench_autopilot",
                  "closed loop per scene: our simulator vs ArduPilot SITL, GUIDED setpoints vs AUTO missions"),
}


# benches that draw figures or show a progress bar: the [bench] extra (tqdm, matplotlib)
NEEDS_BENCH_EXTRA = {"paper", "planner", "safety", "freeze", "autopilot"}
assert NEEDS_BENCH_EXTRA <= set(BENCHES)


def configure_parser(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="bench", metavar="BENCH")
    for name, (mod, help_text) in BENCHES.items():
        sp = sub.add_parser(name, help=help_text, description=help_text,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
        sp.set_defaults(_bench_module=mod)
        try:
            importlib.import_module(mod).configure_parser(sp)
        except ModuleNotFoundError:
            sp.set_defaults(_bench_missing=True)


def main(args) -> int:
    if not getattr(args, "bench", None):
        print("choose a benchmark: " + ", ".join(BENCHES))
        return 2
    if getattr(args, "_bench_missing", False):
        print(f"benchmark {args.bench!r} is not available in this build")
        return 2
    if args.bench in NEEDS_BENCH_EXTRA:
        from asv_autonomy_tools.extras import require
        require(f"asv-autonomy bench {args.bench}", "bench")
    return int(importlib.import_module(args._bench_module).main(args) or 0)

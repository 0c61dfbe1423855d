"""`asv-autonomy`: the product's commands (asv_autonomy.cli) and the tools' - each sub-command
in its own module, imported only when used, so ``asv-autonomy --help`` is instant."""

from __future__ import annotations

import sys

from asv_autonomy import cli as product

# Keep in the order a new user meets them.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("asv_autonomy_tools.demo", "closed-loop demo on loopback: simulator (or ArduPilot SITL) + node + monitor"),
    "plan": ("asv_autonomy_tools.plan_cli", "plan one scenario offline; writes plan.json, plan.geojson, plan.png"),
    "run": product.COMMANDS["run"],
    "sim": ("sim_bridge.cli", "run the SITL-style vessel autopilot and traffic simulator"),
    "monitor": product.COMMANDS["monitor"],
    "command": product.COMMANDS["command"],
    "plot": ("asv_autonomy_tools.experiments.plot", "render a plan / risk snapshot or a recorded run to PNG/SVG"),
    "bench": ("asv_autonomy_tools.experiments.bench",
              "benchmarks: paper | planner | node | mission | safety | lockstep | soak | monitor | autopilot | freeze"),
    "bridge": product.COMMANDS["bridge"],
    "service": product.COMMANDS["service"],
}
assert set(product.COMMANDS) <= set(COMMANDS)

build_parser = lambda only=None: product.build_parser(only, COMMANDS)     # noqa: E731 (tests parse commands)


def main(argv: list[str] | None = None) -> int:
    from asv_autonomy_tools.extras import MissingExtra, message_for
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return product.main(argv, COMMANDS)
    except MissingExtra as exc:
        print(exc, file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        line = message_for(exc, "asv-autonomy " + _command_words(argv))
        if line is None:
            raise
        print(line, file=sys.stderr)
        return 2


def _command_words(argv: list[str]) -> str:
    """``plot``, ``bench safety``: the command a message names."""
    words = [a for a in argv if not a.startswith("-")]
    return " ".join(words[:2] if words[:1] == ["bench"] else words[:1])


if __name__ == "__main__":
    sys.exit(main())

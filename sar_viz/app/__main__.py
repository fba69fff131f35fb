"""`python -m sar_viz.app`: the serve command on its own (`sar-viz serve` is the usual way).

`--backend MODULE` swaps in another mission + scenario source: a module exposing
`load_scenario(name)`, `list_scenarios()` and `make_mission(scenario, seed)` (the app's tests
use their fake mission this way).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from sar_viz.app.server import run_serve
from sar_viz.arguments import add_serve_arguments


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sar_viz.app", description=__doc__)
    add_serve_arguments(parser)
    parser.add_argument("--backend", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--autoplay", action="store_true", help="start playing right away")
    parser.add_argument("--steps-per-s", type=float, default=5.0, help="play speed (5)")
    args = parser.parse_args(argv)
    kwargs: dict[str, object] = {"steps_per_s": args.steps_per_s, "autoplay": args.autoplay}
    factory = None
    if args.backend:
        backend = importlib.import_module(args.backend)
        factory = backend.make_mission
        kwargs |= {"load_scenario": backend.load_scenario,
                   "list_scenarios": backend.list_scenarios}
    try:
        return run_serve(args, mission_factory=factory, **kwargs)
    except Exception as exc:  # a bad scenario: one clear line, no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())

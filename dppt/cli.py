"""The ``dppt`` command line.

Each stage module registers its own subcommand through a ``register(subparsers)`` function
(listed in ``STAGE_COMMANDS``), so a stage's options live beside its code.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: modules that add subcommands (each defines ``register(subparsers)``)
STAGE_COMMANDS = ("dppt.sim.gallery", "dppt.behavior.cli", "dppt.perception.cli",
                  "dppt.experiments.cli", "dppt.experiments.robot_tasks",
                  "dppt.experiments.robot_diagnostics")


def _bench(args: argparse.Namespace) -> int:
    from dppt.bench import run_bench
    from dppt.io import write_json

    results = run_bench(quick=args.quick)
    width = max(len(k) for k in results)
    for key, value in results.items():
        if isinstance(value, float):
            print(f"{key:<{width}}  {value:10.3f}")
        elif not isinstance(value, dict):
            print(f"{key:<{width}}  {value!s:>10}")
    if args.out:
        write_json(args.out, results)
        print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dppt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="speed and sim-to-robot gap benchmarks")
    bench.add_argument("--quick", action="store_true", help="smaller batches")
    bench.add_argument("--out", help="write the figures to this JSON file")
    bench.set_defaults(func=_bench)
    from dppt.reproduce.cli import register as register_reproduce

    register_reproduce(sub)
    for name in STAGE_COMMANDS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:  # a stage still being built
            if err.name != name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())

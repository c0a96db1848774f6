"""The ``dppt`` command line: ``dppt bench``, ``dppt reproduce`` and the per-stage commands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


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


def _reproduce(args: argparse.Namespace) -> int:
    print(f"nothing to reproduce yet (profile={args.profile}): the experiments are not built")
    return 0


def _render_scenes(args: argparse.Namespace) -> int:
    from dppt.sim.gallery import render_scenes

    for path in render_scenes(args.out):
        print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dppt", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="speed and sim-to-robot gap benchmarks")
    bench.add_argument("--quick", action="store_true", help="smaller batches")
    bench.add_argument("--out", help="write the figures to this JSON file")
    bench.set_defaults(func=_bench)
    gal = sub.add_parser("render-scenes", help="PNG pictures of the three task scenes")
    gal.add_argument("--out", default="docs/img")
    gal.set_defaults(func=_render_scenes)
    rep = sub.add_parser("reproduce", help="regenerate every result and report")
    rep.add_argument("--profile", choices=("quick", "paper"), default="paper")
    rep.set_defaults(func=_reproduce)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["build_parser", "main"]

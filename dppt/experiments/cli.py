"""``dppt reaching``: the simulated reaching experiment, Fig. 5 and Table I (issue 5).

Writes under ``--out`` (default ``results/reaching``): ``curves.csv``, ``evaluation.csv``,
``table1.csv``, ``table1.md``, ``references.csv``, ``targets.csv``, ``fig5.png``,
``fig5_extended.png`` and ``provenance.json`` (see :mod:`dppt.experiments.reaching`).
Profiles change sizes only: ``tiny`` (tests), ``quick``, ``paper`` (15 iterations x 25
episodes, 10 trials). The paper's own protocol is ``dppt reaching --trials 3 --variants
faithful``.
"""

from __future__ import annotations

import argparse


def _reaching(args: argparse.Namespace) -> int:
    from dppt.experiments.reaching import run_reaching, table1_markdown

    result = run_reaching(args.profile, trials=args.trials, algorithms=args.algorithms,
                          variants=args.variants, reward_types=args.reward_types, seed=args.seed,
                          out=args.out, progress=not args.no_progress)
    print(table1_markdown(result["table1"], result["references"]))
    print(f"wrote {args.out} in {result['provenance']['duration_seconds']:.0f} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("reaching", help="simulated reaching: Fig. 5 and Table I")
    # no argparse `choices`: run_reaching validates everything and raises a ValueError naming
    # the parameter and its allowed values before any work
    p.add_argument("--profile", default="paper", help="tiny, quick or paper (default)")
    p.add_argument("--trials", type=int, help="independent trials (default: the profile's)")
    p.add_argument("--algorithms", nargs="+", help="trpo vpg reps cem (default: all)")
    p.add_argument("--variants", nargs="+",
                   help="faithful corrected sb3_contrib no_behavior (default: all)")
    p.add_argument("--reward-types", nargs="+", help="continuous discrete (default: both)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/reaching")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_reaching)

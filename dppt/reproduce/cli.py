"""``dppt reproduce``: every stage, then the notebooks, HTML reports and ``reports/index.html``.

    dppt reproduce [--profile tiny|quick|paper] [--only STAGE ...] [--jobs N]
                   [--backend loky|ray] [--ray-address ADDR] [--out DIR] [--no-reports]

Stages: behavior, perception, reaching, robot_tasks (run in that order). Finished trials are
cached (``$DPPT_CACHE/trials``), so an interrupted run resumes where it stopped. Every argument
is checked before any work starts; a bad one exits with status 2 and a message naming it and
the allowed values.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys

STAGE_NAMES = ("behavior", "perception", "reaching", "robot_tasks")
PROFILES = ("tiny", "quick", "paper")
BACKENDS = ("loky", "ray")


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def _main(args: argparse.Namespace) -> int:
    from dppt.reproduce.runner import reproduce

    command = ["dppt", "reproduce", "--profile", args.profile, "--jobs", str(args.jobs),
               "--backend", args.backend]
    command += ["--only", *args.only] if args.only else []
    command += ["--out", args.out] if args.out else []
    command += ["--no-reports"] if args.no_reports else []
    try:
        record = reproduce(args.profile, args.only, args.jobs, args.backend, args.out,
                           reports=not args.no_reports, ray_address=args.ray_address,
                           command=shlex.join(command))
    except ValueError as err:  # invalid parameters: raised before any work
        print(f"dppt reproduce: error: {err}", file=sys.stderr)
        return 2
    for name, stage in record["stages"].items():
        print(f"{name}: {stage['trials']} trials ({stage['cached']} cached) in "
              f"{stage['seconds']:.0f} s")
    for name, reason in record["skipped"].items():
        print(f"{name}: skipped ({reason})")
    where = args.out or "."
    print(f"done in {record['duration_seconds']:.0f} s"
          + ("" if args.no_reports else f"; open {os.path.join(where, 'reports', 'index.html')}"))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``dppt reproduce`` to the command line."""
    rep = sub.add_parser("reproduce", help="regenerate every result and report",
                         description=__doc__.split("\n\n")[0])
    rep.add_argument("--profile", choices=PROFILES, default="paper",
                     help="sizes: tiny (tests), quick (minutes), paper (default)")
    rep.add_argument("--only", nargs="+", choices=STAGE_NAMES, metavar="STAGE",
                     help=f"run only these stages, of {', '.join(STAGE_NAMES)}")
    rep.add_argument("--jobs", type=_positive, default=1,
                     help="trials run in parallel (default 1)")
    rep.add_argument("--backend", choices=BACKENDS, default="loky",
                     help="loky: local processes (joblib); ray: a Ray cluster")
    rep.add_argument("--ray-address", default=os.environ.get("DPPT_RAY_ADDRESS"),
                     help="Ray cluster to join (default $DPPT_RAY_ADDRESS, $RAY_ADDRESS, or a "
                          "local instance with --jobs CPUs)")
    rep.add_argument("--out", help="write results/ and reports/ under this folder "
                                   "(default: the repository)")
    rep.add_argument("--no-reports", action="store_true",
                     help="run the stages only: no notebooks, HTML or index")
    rep.set_defaults(func=_main)

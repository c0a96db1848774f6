"""The ``dppt`` command line: thin wrappers over the library, nothing else.

Each experiment command (``STAGE_COMMANDS``: ``train-behavior``, ``train-perception``,
``reaching``, ``robot-tasks``, ``robot-diagnostics``, ``regimes``, ``draws``,
``behavior-study``) runs its stage
through :func:`dppt.reproduce.run_stage`, with one ``--knob-name`` flag per field of the
stage's protocol (:mod:`dppt.protocols`; unset: the profile's value). Also ``reproduce``
(every stage and the reports), ``runs``, ``verify``, ``bench`` and ``render-scenes``
(``dppt --help``). Outputs go where :func:`dppt.reproduce.runs.default_out` says (docs/design.md
§9, *Where outputs go*); ``--reuse-outputs`` reads a stage's outputs for the protocol asked
instead of recomputing what the cache lacks (:mod:`dppt.reproduce.reading`).

Exit status (:func:`main`): 2 for a bad flag or knob (unknown, ill-typed, ``nan``/``inf``),
before any work; 1 for a folder that cannot be written (``--out``, ``$DPPT_CACHE``: a
:class:`dppt.io.StorageError`, one line), and from ``verify`` when the reproduction disagrees.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import subprocess
import sys
import typing
from collections.abc import Callable, Sequence
from typing import Any

from dppt.hardware import (
    COMPUTE_MODES,
    DEVICES,
    PRECISIONS,
    REFERENCE_CLASS,
    in_reference_environment,
    reference_environment,
    set_requested,
)
from dppt.io import StorageError
from dppt.protocols import PROFILE_NAMES, PROTOCOLS, knob_types, protocol_class

#: experiment commands: (stage, help, fixed knobs)
STAGE_COMMANDS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "train-behavior": ("behavior", "train and evaluate the behaviour VAEs", {}),
    "train-perception": ("perception", "build the perception datasets, train and evaluate the "
                                       "spatial autoencoders", {}),
    "reaching": ("reaching", "simulated reaching: Fig. 6 and Table I", {}),
    "robot-tasks": ("robot_tasks", "grasping and throwing: Fig. 7, Table II and the diagnosis",
                    {}),
    "robot-diagnostics": ("robot_tasks", "which layer limits the robot tasks (the diagnosis "
                                         "part of robot-tasks)", {"parts": ("diagnosis",)}),
    "regimes": ("regimes", "the regime map: placement x budget x step size on the robot tasks, "
                           "training targets x step size on reaching", {}),
    "draws": ("draws", "the model-draw study: Table II's headline cells on several training "
                       "draws of the perception and behaviour models", {}),
    "behavior-study": ("behavior_study", "the behaviour-model study: measures of a family of "
                                         "behaviour models against Table I's reaching in their "
                                         "latent spaces, and the reaching factors", {}),
}
STAGE_NAMES = tuple(PROTOCOLS)
BACKENDS = ("loky", "ray")
REUSE_HELP = ("read a stage's outputs when its output folder holds them for this protocol, "
              "whatever commit or hardware made them (the committed results included), "
              "instead of recomputing what the cache lacks")


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def add_knobs(parser: argparse.ArgumentParser, stage: str, fixed: Sequence[str] = ()) -> None:
    """One flag per field of the stage's protocol (except ``profile`` and ``fixed``)."""
    cls = protocol_class(stage)
    types = knob_types(cls)
    group = parser.add_argument_group(f"{cls.__name__} knobs (default: the profile's value)")
    for f in dataclasses.fields(cls):
        if f.name == "profile" or f.name in fixed:
            continue
        annotation, choices = types[f.name], f.metadata.get("choices")
        default = f.default
        shown = " ".join(map(str, default)) if isinstance(default, tuple) else default
        kwargs: dict[str, Any] = {"default": None, "dest": f.name,
                                  "help": f"{f.metadata.get('help', '')} [default: {shown}]"}
        if typing.get_origin(annotation) is tuple:
            kwargs.update(nargs="+", metavar=f.name.upper())
            if choices:
                kwargs["choices"] = choices
            else:
                kwargs["type"] = typing.get_args(annotation)[0]
        else:
            kwargs["type"] = annotation
            if choices:
                kwargs["choices"] = choices
        group.add_argument("--" + f.name.replace("_", "-"), **kwargs)


def _knobs(args: argparse.Namespace, stage: str) -> dict[str, Any]:
    names = [f.name for f in dataclasses.fields(protocol_class(stage)) if f.name != "profile"]
    return {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}


def _print_stage(stage: str, output: Any) -> None:
    """What each stage prints after it ran: its main table."""
    if stage == "behavior":
        from dppt.behavior.results import summary_line

        for row in output.tables["summary"].to_dict("records"):
            print(summary_line(row) if "coverage_cm_median" in row else row)
    elif stage == "perception":
        print(output.tables["summary"].to_string(index=False, float_format="%.2f"))
    elif stage == "reaching":
        from dppt.reproduce.stages import table1_text

        print(table1_text(output.tables))
    elif stage in ("regimes", "draws", "behavior_study"):
        print((output.out / "reading.md").read_text())
    else:
        from dppt.experiments.robot_diagnostics import summary

        if "table2" in output.tables:
            print(output.tables["table2"].to_string(index=False, float_format="%.2f"))
        if "diagnosis" in output.tables:
            print(summary(output.tables["diagnosis"]).to_string(index=False,
                                                                  float_format="%.2f"))


def _stage_command(stage: str, fixed: dict[str, Any]) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        from dppt.protocols import make_protocol
        from dppt.reproduce import default_out, existing_results, run_stage

        knobs = {**_knobs(args, stage), **fixed}
        try:
            if args.reuse_outputs:
                protocol = make_protocol(stage, args.profile, **knobs)
                found = existing_results(stage, protocol, args.out if args.out is not None
                                         else default_out(stage, protocol))
                if found is not None:
                    print(found.banner + "\n")
                    _print_stage(stage, found)
                    return 0
            output = run_stage(stage, args.profile, args.out, args.jobs, args.backend,
                               not args.no_progress, **knobs)
        except ValueError as err:  # invalid parameters: raised before any work
            print(f"dppt: error: {err}", file=sys.stderr)
            return 2
        _print_stage(stage, output)
        sweep = output.sweep
        print(f"wrote {output.out} ({len(sweep.trials)} trials, {sweep.cached} cached, "
              f"{sweep.wall_seconds:.0f} s)")
        return 0

    return run


def _reproduce(args: argparse.Namespace) -> int:
    from dppt.reproduce.runner import reproduce

    command = ["dppt", "reproduce", "--profile", args.profile, "--jobs", str(args.jobs),
               "--backend", args.backend]
    command += ["--device", args.device] if args.device else []
    command += ["--precision", args.precision] if args.precision else []
    command += ["--compute", args.compute] if args.compute != "native" else []
    command += ["--only", *args.only] if args.only else []
    command += ["--out", args.out] if args.out else []
    command += ["--no-reports"] if args.no_reports else []
    command += ["--reuse-outputs"] if args.reuse_outputs else []
    try:
        record = reproduce(args.profile, args.only, args.jobs, args.backend, args.out,
                           reports=not args.no_reports, ray_address=args.ray_address,
                           command=shlex.join(command), reuse_outputs=args.reuse_outputs)
    except ValueError as err:  # invalid parameters: raised before any work
        print(f"dppt reproduce: error: {err}", file=sys.stderr)
        return 2
    for name, stage in record["stages"].items():
        if "reused" in stage:
            print(f"{name}: read {stage['out']} ({stage['trials']} trials of commit "
                  f"{stage['reused'][:12]}, not recomputed: --reuse-outputs)")
            continue
        print(f"{name}: {stage['trials']} trials ({stage['cached']} cached) in "
              f"{stage['seconds']:.0f} s -> {stage['out']}")
    for name, reason in record["skipped"].items():
        print(f"{name}: skipped ({reason})")
    print(f"done in {record['duration_seconds']:.0f} s"
          + (f"; open {os.path.join(record['reports_dir'], 'index.html')}"
             if "reports_dir" in record else ""))
    return 0


def _runs(args: argparse.Namespace) -> int:
    from dppt.reproduce.runs import list_runs

    frame = list_runs()
    print(frame.to_string(index=False) if len(frame) else "no runs under runs/ yet")
    return 0


def _verify(args: argparse.Namespace) -> int:
    from dppt.analysis.verify import exit_status, format_report
    from dppt.reproduce.report import verify_reproduction

    if args.reference == "paper":  # a finding, never a failure: exit 0
        from dppt.analysis.agreement import format_agreement, verify_paper

        try:
            cells, written = verify_paper(args.dir, args.out)
        except ValueError as err:
            print(f"dppt verify: error: {err}", file=sys.stderr)
            return 2
        print(format_agreement(cells))
        print(f"wrote {written}")
        return 0
    try:
        record, written = verify_reproduction(args.dir, args.reference, args.out,
                                              args.min_agreement)
    except ValueError as err:  # nothing to compare, or a bad threshold: before any file
        print(f"dppt verify: error: {err}", file=sys.stderr)
        return 2
    print(format_report(record))
    print(f"wrote {written}")
    status = exit_status(record, args.expect)
    if status and record["agrees"]:
        print(f"dppt verify: --expect {args.expect}: the outcome is {record['outcome']!r}",
              file=sys.stderr)
    return status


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


def _render_scenes(args: argparse.Namespace) -> int:
    from dppt.sim.gallery import render_scenes

    for path in render_scenes(args.out):
        print(f"wrote {path}")
    return 0


def _execution(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profile", choices=PROFILE_NAMES, default="paper",
                        help="sizes: tiny (tests), quick (minutes), paper (default)")
    parser.add_argument("--jobs", type=_positive, default=1,
                        help="trials run in parallel (default 1)")
    parser.add_argument("--backend", choices=BACKENDS, default="loky",
                        help="loky: local processes (joblib); ray: a Ray cluster")
    parser.add_argument("--device", choices=DEVICES, default=None,
                        help="where networks train and batch inference runs: auto (CUDA if "
                             "present), cpu or cuda (default $DPPT_DEVICE, else auto)")
    parser.add_argument("--precision", choices=PRECISIONS, default=None,
                        help="auto (bf16 where the device has it natively), float32 or bf16 "
                             "(default $DPPT_PRECISION, else auto)")
    parser.add_argument("--compute", choices=COMPUTE_MODES, default="native",
                        help="native: the libraries' widest instruction sets (fast); "
                             f"reference: compute in the reference's class ({REFERENCE_CLASS}: "
                             "float32, torch, oneDNN, MKL and numpy capped to AVX2), which "
                             "regenerates the committed results byte for byte on any x86-64 "
                             "CPU with AVX2 (default native; make reproduce: reference)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dppt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for command, (stage, help_text, fixed) in STAGE_COMMANDS.items():
        cmd = sub.add_parser(command, help=help_text, description=help_text)
        _execution(cmd)
        cmd.add_argument("--out", help="output folder (default: results/<stage> for the paper "
                                       "profile with default knobs, else runs/<stage>/<hash>, "
                                       "in the repository or, installed, the working directory)")
        cmd.add_argument("--no-progress", action="store_true", help="no progress bars")
        cmd.add_argument("--reuse-outputs", action="store_true", help=REUSE_HELP)
        add_knobs(cmd, stage, fixed)
        cmd.set_defaults(func=_stage_command(stage, fixed))

    rep = sub.add_parser("reproduce", help="regenerate every result and report")
    _execution(rep)
    rep.add_argument("--only", nargs="+", choices=STAGE_NAMES, metavar="STAGE",
                     help=f"run only these stages, of {', '.join(STAGE_NAMES)}")
    rep.add_argument("--ray-address", default=os.environ.get("DPPT_RAY_ADDRESS"),
                     help="Ray cluster to join (default $DPPT_RAY_ADDRESS, $RAY_ADDRESS, or a "
                          "local instance with --jobs CPUs)")
    rep.add_argument("--out", help="write results/ and reports/ under this folder (default: "
                                   "the repository, or the working directory when installed, "
                                   "for the paper profile, else runs/ there)")
    rep.add_argument("--no-reports", action="store_true",
                     help="run the stages only: no notebooks, HTML or index")
    rep.add_argument("--reuse-outputs", action="store_true", help=REUSE_HELP)
    rep.set_defaults(func=_reproduce)

    sub.add_parser("runs", help="list the runs under runs/ (ablations, other profiles)") \
        .set_defaults(func=_runs)
    ver = sub.add_parser("verify", help="compare a reproduction with the committed reference, "
                                        "cell by cell (exit status 1 where they disagree)")
    ver.add_argument("dir", nargs="?", default=None, metavar="DIR",
                     help="the reproduction: a results folder, a clone or --out folder, a "
                          "reproduction's reports folder or a stage folder (default: this "
                          "checkout's results/, the working tree)")
    ver.add_argument("--reference", default=None, metavar="DIR|git:REV|paper",
                     help="the reference (default git:HEAD: results/ as committed at HEAD; "
                          "outside a checkout, ./results); paper: every number of the "
                          "paper's Tables I and II beside ours, tested by the paper's own "
                          "protocol (writes paper_agreement.csv; exit 0)")
    ver.add_argument("--out", default=None, metavar="FILE",
                     help="where to write the record (default: DIR's verification.json)")
    ver.add_argument("--min-agreement", type=float, default=None, metavar="X",
                     help="the share of an output's cells that must agree, in [0, 1] "
                          "(default 0.9, dppt.analysis.verify.MIN_AGREEMENT)")
    ver.add_argument("--expect", choices=("identical", "agrees within intervals"),
                     default=None, help="identical: exit 1 unless every compared table equals "
                                        "the reference's byte for byte (a run in the "
                                        "reference's compute class); default: exit 1 only "
                                        "where they disagree")
    ver.set_defaults(func=_verify)
    bench = sub.add_parser("bench", help="speed and sim-to-robot gap benchmarks")
    bench.add_argument("--quick", action="store_true", help="smaller batches")
    bench.add_argument("--out", help="write the figures to this JSON file")
    bench.set_defaults(func=_bench)
    scenes = sub.add_parser("render-scenes", help="PNG pictures of the three task scenes")
    scenes.add_argument("--out", default="docs/img")
    scenes.set_defaults(func=_render_scenes)
    return parser


def _in_reference_class(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """``--compute reference``: run this command again in a child process whose environment caps
    every library to the reference's class (:func:`dppt.hardware.reference_environment`; the caps
    act only when torch and numpy are first imported, which this process has done), and return
    its exit status; 2 where this CPU or the flags cannot compute in that class."""
    try:
        if args.precision not in (None, "auto", "float32") or args.device == "cuda":
            raise ValueError(f"--compute reference computes in {REFERENCE_CLASS}, not with "
                             f"--precision {args.precision} --device {args.device}")
        env = reference_environment()
    except ValueError as err:
        print(f"dppt: error: {err}", file=sys.stderr)
        return 2
    print(f"dppt: computing in the reference's class, {REFERENCE_CLASS} (--compute reference)",
          file=sys.stderr)
    return subprocess.run([sys.executable, "-m", "dppt.cli", *argv], env=env,
                          check=False).returncode


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if getattr(args, "compute", "native") == "reference" and not in_reference_environment():
        return _in_reference_class(args, argv)
    if hasattr(args, "device"):
        try:  # before any work, inherited by workers and notebook kernels
            set_requested(args.device, args.precision)
        except ValueError as err:
            print(f"dppt: error: {err}", file=sys.stderr)
            return 2
    try:
        return int(args.func(args) or 0)
    except StorageError as err:  # a folder that cannot be written: one line, no traceback
        print(f"dppt: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

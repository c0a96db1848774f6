"""Reading a stage's outputs instead of recomputing them, and the banner that says who made them
(docs/design.md §9, *Notebooks*).

**The reading rule.** A folder holds a stage's outputs *for a protocol* when its
``provenance.json`` is that stage's and records that protocol (:func:`matching_provenance`),
whatever commit, device, precision or CPU made them. The notebooks
(:func:`dppt.reproduce.stage_results`) read such outputs and run the stage only when they are
missing or ``rerun`` is asked; ``dppt <stage>`` and ``dppt reproduce`` read them only with
``--reuse-outputs``.

**The banner** (:func:`describe_outputs`, Markdown) names the commit, date, device, precision
and CPU that made the outputs; whether this checkout's code would compute them differently
(:func:`code_changes`, :func:`compare_outputs`: the sweep key this checkout gives the
protocol) or this machine's hardware would (:func:`hardware_differences`: device, precision,
CPU ISA level); and the commands that regenerate them (:func:`regenerate_commands`).
"""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from dppt.analysis.records import read_json, relative
from dppt.fingerprint import _docstring_nodes, closure
from dppt.io import REPO_ROOT, in_checkout, machine
from dppt.protocols import changed_knobs, make_protocol, protocol_hash
from dppt.reproduce.runs import default_out
from dppt.reproduce.stages import get_stage, sweep_key

#: code that assembles every stage's tables from its trials (not part of any trial key): every
#: module of the stages package, the sweep, the tables and the figures
ASSEMBLY_MODULES = ("dppt.reproduce.stages",
                    *(f"dppt.reproduce.stages.{p.stem}" for p in sorted(
                        Path(__file__).with_name("stages").glob("[!_]*.py"))),
                    "dppt.reproduce.sweep", "dppt.analysis.tables", "dppt.experiments.figures")
#: the command-line command of each stage (``dppt <command>``)
COMMANDS = {"behavior": "train-behavior", "perception": "train-perception",
            "reaching": "reaching", "robot_tasks": "robot-tasks", "regimes": "regimes",
            "draws": "draws", "behavior_study": "behavior-study"}
#: files named in the banner before it says "and N more"
SHOWN_FILES = 6


def matching_provenance(name: str, protocol: Any, out: str | Path) -> dict[str, Any] | None:
    """The provenance in ``out`` if it holds stage ``name``'s outputs for ``protocol``, else
    None: the protocol it records, with any knob added to the protocol since at its profile's
    value (a new knob's default is the behaviour it did not have a name for), equals
    ``protocol``; provenance without a protocol matches by its protocol hash.

    Commit, device, precision and CPU do not enter: outputs are read wherever they were made.
    The outputs' integrity is checked when they are read (:func:`dppt.reproduce.read_stage`).
    """
    written = read_json(Path(out) / "provenance.json")
    if not written or written.get("stage") != name:
        return None
    if isinstance(written.get("protocol"), dict):
        try:
            recorded = _protocol(written)
        except ValueError:  # a knob this checkout no longer has, or a value it refuses
            return None
        return written if recorded == protocol else None
    return written if written.get("protocol_hash") == protocol_hash(protocol) else None


def hardware_here() -> dict[str, Any]:
    """What this process would compute on: the resolved ``device`` and ``precision``
    (:func:`dppt.hardware.resolve`, as requested), its compute class
    (:func:`dppt.hardware.compute_class`) and :func:`dppt.io.machine`'s CPU keys."""
    from dppt.hardware import compute_class, resolve

    here, hardware = machine(), resolve()
    return asdict(hardware) | {"compute": compute_class(hardware)} | {
        k: here.get(k) for k in ("cpu_model", "cpu_capability", "bf16_native")}


def hardware_differences(provenance: Mapping[str, Any], here: Mapping[str, Any] | None = None
                         ) -> tuple[list[str], list[str]]:
    """``(differences, unrecorded)`` between the hardware that made the outputs and ``here``
    (default :func:`hardware_here`): device, precision, CPU ISA level and, where both record it,
    the compute class (which also sees numpy's and MKL's instruction sets), each difference as
    ``"precision bf16 there, float32 here"``; ``unrecorded`` names those the provenance lacks
    (outputs made before they were recorded). The CPU model alone is no difference."""
    here = hardware_here() if here is None else here
    made = {**(provenance.get("machine") or {}), **(provenance.get("hardware") or {})}
    differences, unrecorded = [], []
    for key, label in (("device", "device"), ("precision", "precision"),
                       ("cpu_capability", "CPU ISA level")):
        if made.get(key) is None:
            unrecorded.append(label)
        elif made[key] != here.get(key):
            differences.append(f"{label} {made[key]} there, {here.get(key)} here")
    if made.get("compute") and here.get("compute") and made["compute"] != here["compute"] \
            and not differences:
        differences.append(f"compute class {made['compute']} there, {here['compute']} here")
    return differences, unrecorded


def module_files(modules: Iterable[str], follow: bool = True) -> list[str]:
    """The source files of ``modules`` and (``follow``) of every ``dppt`` module they import,
    relative to the repository (files outside it left out)."""
    files = set()
    for module in closure(modules) if follow else modules:
        spec = importlib.util.find_spec(module)
        path = Path(spec.origin).resolve() if spec and spec.origin else None
        if path is not None and path.is_relative_to(REPO_ROOT):
            files.add(path.relative_to(REPO_ROOT).as_posix())
    return sorted(files)


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True,
                              timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


def code_changes(commit: str, modules: Iterable[str]) -> list[str] | None:
    """The files of ``modules``' code (:func:`module_files`, and the tables' assembly,
    :data:`ASSEMBLY_MODULES` themselves) whose code differs between ``commit`` and this
    checkout's working tree: an edit of docstrings, comments or layout alone is no change
    (:func:`same_code`), as for the trial keys (:mod:`dppt.fingerprint`).

    None when that cannot be told: no checkout (an installed ``dppt``), no git, or a commit
    this clone does not have. A ``+dirty`` commit is compared with its base commit.
    """
    sha = str(commit).split("+")[0]
    if not in_checkout() or not sha or _git("cat-file", "-e", f"{sha}^{{commit}}") is None:
        return None
    files = sorted({*module_files(modules), *module_files(ASSEMBLY_MODULES, False)})
    changed = _git("diff", "--name-only", sha, "--", *files)
    if changed is None:
        return None
    return sorted(f for f in changed.split()
                  if not (f.endswith(".py") and same_code(_git("show", f"{sha}:{f}"),
                                                          REPO_ROOT / f)))


def _code_tree(source: str) -> str:
    """A module's syntax tree without its docstrings, dumped (comments are not in the tree)."""
    tree = ast.parse(source)
    docstrings = {id(d) for d in _docstring_nodes(tree)}
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and id(body[0]) in docstrings:
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def same_code(old: str | None, path: Path) -> bool:
    """Whether the source ``old`` and the file ``path`` hold the same code: the same syntax
    tree once docstrings are dropped. False when either side is missing or does not parse."""
    try:
        return old is not None and _code_tree(old) == _code_tree(path.read_text())
    except (OSError, SyntaxError, ValueError):
        return False


@dataclass
class Comparison:
    """Stage outputs beside what this checkout and machine would compute for their protocol."""

    out: Path
    provenance: dict[str, Any]
    key_here: str | None = None  #: the sweep key here (None: it could not be computed)
    code_changed: list[str] | None = None  #: :func:`code_changes` (None: cannot tell)
    hardware: list[str] = field(default_factory=list)  #: :func:`hardware_differences`
    unrecorded: list[str] = field(default_factory=list)
    here: dict[str, Any] = field(default_factory=dict)  #: :func:`hardware_here`
    protocol: Any = None

    @property
    def same_keys(self) -> bool | None:
        """Whether this checkout gives the protocol the sweep key they record (None: unknown)."""
        if self.key_here is None:
            return None
        return self.key_here == self.provenance.get("sweep", {}).get("key")

    @property
    def code_differs(self) -> list[str] | None:
        """The changed files that would make this checkout compute them differently: with the
        same trial keys (the trials' code is byte for byte theirs) only the tables' assembly
        (:data:`ASSEMBLY_MODULES`) counts; else every :func:`code_changes` file. None: unknown
        (no comparable commit, and no trial keys to compare)."""
        if self.same_keys and self.code_changed is None:
            return []
        if self.same_keys:
            assembly = set(module_files(ASSEMBLY_MODULES, follow=False))
            return [f for f in self.code_changed or [] if f in assembly]
        return self.code_changed

    @property
    def current(self) -> bool:
        """Same trial keys, no assembly change and no hardware difference known."""
        return bool(self.same_keys) and not self.code_differs and not self.hardware


def _protocol(provenance: Mapping[str, Any]) -> Any:
    knobs = {k: v for k, v in provenance.get("protocol", {}).items() if k != "profile"}
    return make_protocol(provenance["stage"], provenance.get("profile", "paper"), **knobs)


def compare_outputs(out: str | Path, protocol: Any = None,
                    here: Mapping[str, Any] | None = None) -> Comparison:
    """Compare the stage outputs in ``out`` with what this checkout and machine would compute.

    ``protocol`` defaults to the one their provenance records. The sweep key here is computed
    by planning the protocol and its models' keys, training nothing; a protocol or plan this
    checkout refuses leaves it None. ValueError if ``out`` holds no provenance.
    """
    out = Path(out)
    provenance = read_json(out / "provenance.json")
    if not provenance or "stage" not in provenance:
        raise ValueError(f"no stage outputs in {out} (no provenance.json)")
    stage = get_stage(provenance["stage"])
    modules: list[str] = [m for m in stage.modules if importlib.util.find_spec(m) is not None]
    key = None
    try:
        protocol = protocol if protocol is not None else _protocol(provenance)
        with warnings.catch_warnings():  # a plan's notes on what it would skip: not read here
            warnings.simplefilter("ignore")
            trials, _ = stage.dependencies(stage.plan(protocol))
        key = sweep_key(trials)
        modules += sorted({t.fn.__module__ for t in trials})
    except (ValueError, ImportError, OSError):
        pass
    here = hardware_here() if here is None else dict(here)
    differences, unrecorded = hardware_differences(provenance, here)
    return Comparison(out, provenance, key, code_changes(provenance.get("git_commit", ""),
                                                         dict.fromkeys(modules)),
                      differences, unrecorded, here, protocol)


def regenerate_commands(stage: str, protocol: Any, out: str | Path) -> list[str]:
    """Commands that recompute a stage's outputs for ``protocol`` into ``out`` (Markdown code):
    the notebook with ``rerun``, then, for a protocol of unchanged knobs, ``dppt <stage>`` and
    (default folder) ``dppt reproduce --only <stage>``. Each recomputes what the cache lacks."""
    nb = f"notebooks/{get_stage(stage).notebook}.ipynb"
    if protocol is None:
        return [f"`papermill {nb} out.ipynb -p rerun True` (with this run's parameters)"]
    default = Path(out).resolve() == default_out(stage, protocol).resolve()
    profile = [] if protocol.profile == "paper" else [protocol.profile]
    params = [f"-p profile {p}" for p in profile]
    params += [] if default else [f"-p results_dir {relative(Path(out))}"]
    notebook = f"`{' '.join(['papermill', nb, 'out.ipynb', *params, '-p rerun True'])}`"
    if knobs := changed_knobs(protocol):
        return [f"{notebook} with this run's knobs ({', '.join(knobs)})"]
    flags = [f"--profile {p}" for p in profile]
    where = [] if default else [f"--out {relative(Path(out))}"]
    commands = [notebook, f"`{' '.join(['dppt', COMMANDS[stage], *flags, *where])}`"]
    if default:
        commands.append(f"`{' '.join(['dppt reproduce', *flags, f'--only {stage}'])}`")
    return commands


def _files(files: Sequence[str]) -> str:
    shown = ", ".join(f"`{f}`" for f in files[:SHOWN_FILES])
    return shown + (f" and {len(files) - SHOWN_FILES} more" if len(files) > SHOWN_FILES else "")


def _cpu(record: Mapping[str, Any]) -> str:
    """``AMD EPYC (AVX2, 2 cores)``: a provenance ``machine`` (or :func:`hardware_here`)."""
    model = record.get("cpu_model") or record.get("processor") or "unrecorded"
    details = [record.get("cpu_capability") or "ISA level not recorded"]
    details += [f"{record['cpus']} cores"] if record.get("cpus") else []
    return f"{model} ({', '.join(details)})"


def _code_line(c: Comparison, commit: str) -> str:
    dirty = (f" (they were made with uncommitted changes on top of {commit})"
             if str(c.provenance.get("git_commit", "")).endswith("+dirty") else "")
    files = c.code_differs
    if c.same_keys:
        if files:
            return (f"the same trial keys, but the tables' assembly differs from {commit} "
                    f"({_files(files)}){dirty}: it would assemble them again, maybe "
                    "differently.")
        return "this checkout runs the same trials (the same trial keys: protocol, code, models)."
    if files:
        return (f"this checkout's code for the stage differs from {commit} ({_files(files)})"
                f"{dirty}: it would recompute them, maybe to other numbers.")
    if files is not None:
        if c.same_keys is False:
            why = ("the device and precision are part of the models' keys" if c.hardware
                   else "the models or their data changed")
            return f"the stage's code is that of {commit}, but the trial keys differ ({why})."
        return f"the stage's code is that of {commit}{dirty}."
    known = ("this checkout gives other trial keys (code, models, device or precision)"
             if c.same_keys is False else "the trial keys could not be computed here")
    return f"{known}; commit {commit} cannot be compared with this checkout."


def _hardware_line(c: Comparison) -> str:
    if c.hardware:
        return f"this machine would compute them differently: {'; '.join(c.hardware)}."
    here = c.here
    line = f"the same here ({here.get('device')}, {here.get('precision')}, CPU {_cpu(here)})"
    if c.unrecorded:
        line += (f"; the {' and '.join(c.unrecorded)} that made them "
                 f"{'are' if len(c.unrecorded) > 1 else 'is'} not recorded")
    return line + "."


def describe_outputs(out: str | Path, ran: bool = False, comparison: Comparison | None = None
                     ) -> str:
    """The banner of a stage's outputs in ``out``: Markdown, one paragraph and a list.

    The paragraph says where they are, whether they were read or run now (``ran``), and the
    commit, date (``finished``), device, precision and CPU that made them. The list:
    **Code** (whether this checkout would compute them differently: the stage's code files
    changed since that commit, or other trial keys), **Hardware** (device, precision and CPU
    ISA level here against theirs) and **Regenerate** (:func:`regenerate_commands`).
    ``comparison`` defaults to :func:`compare_outputs` ``(out)``.
    """
    c = comparison or compare_outputs(out)
    prov, commit = c.provenance, str(c.provenance.get("git_commit", "unknown"))
    base = commit.split("+")[0][:12]
    short = base + ("+dirty" if commit.endswith("+dirty") else "")
    hardware, sweep = prov.get("hardware") or {}, prov.get("sweep") or {}
    action = ("**Run now** (its outputs were missing, or `rerun` was asked)" if ran
              else "**Read, not recomputed**")
    return "\n".join([
        f"{action}: the {prov.get('stage')} outputs in `{relative(c.out)}` "
        f"({prov.get('profile')} profile, {sweep.get('trials', '?')} trials), made by commit "
        f"`{short}` on {prov.get('finished', 'an unrecorded date')}, on "
        f"{hardware.get('device', 'an unrecorded device')} in "
        f"{hardware.get('precision', 'an unrecorded precision')}, CPU "
        f"{_cpu(prov.get('machine') or {})}.", "",
        f"- **Code:** {_code_line(c, f'`{base}`')}",
        f"- **Hardware:** {_hardware_line(c)}",
        f"- **Regenerate:** {' or '.join(regenerate_commands(prov['stage'], c.protocol, c.out))}"
        " (each recomputes what the cache lacks)."])


__all__ = ["Comparison", "compare_outputs", "describe_outputs", "hardware_differences",
           "hardware_here", "matching_provenance", "module_files", "regenerate_commands",
           "same_code"]

"""Reading what exists: notebooks read a protocol's outputs wherever they were made, say what made
them (the banner), and run only when the outputs are missing or ``rerun`` is asked; the machine
keys every provenance records (CPU model, ISA level, native bf16).

Outputs "made elsewhere" are the committed ``results/behavior`` copied with their provenance
edited (bf16, another ISA level and CPU model): ``provenance.json`` is not among the outputs it
digests, so they still read back intact. Running is proved absent by a cache that stays empty,
or by ``run_stage`` replaced with one that raises.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from dppt.io import REPO_ROOT, machine
from dppt.reproduce import runner
from dppt.reproduce.reading import (
    code_changes,
    compare_outputs,
    describe_outputs,
    hardware_differences,
    matching_provenance,
    same_code,
)

COMMITTED = REPO_ROOT / "results" / "behavior"
#: a commit of the project's history followed by a change to dppt/stats.py (8742883)
OLD_COMMIT = "5c5f824dee146a0d244edae56baea1c9c4792788"
FAKE_CPU = "Intel(R) Xeon(R) Fake 9999"


class Ran(RuntimeError):
    """Raised by a ``run_stage`` stand-in: the stage would have run."""


def no_run(*args, **kwargs):
    raise Ran(f"run_stage{args}")


def other_isa() -> str:
    return "AVX2" if machine()["cpu_capability"] == "AVX512" else "AVX512"


@pytest.fixture
def elsewhere(tmp_path, monkeypatch) -> Path:
    """The committed behaviour outputs, as if made in bf16 on another CPU (and ISA level)."""
    if not (COMMITTED / "provenance.json").exists():
        pytest.skip("needs the committed results/behavior")
    monkeypatch.setenv("DPPT_PRECISION", "float32")
    out = tmp_path / "behavior"
    shutil.copytree(COMMITTED, out)
    provenance = json.loads((out / "provenance.json").read_text())
    provenance["hardware"] = {"device": "cpu", "precision": "bf16"}
    provenance["sweep"]["key"] = "0123456789abcdef"  # bf16 models: other model and trial keys
    provenance["machine"] |= {"cpu_model": FAKE_CPU, "cpu_capability": other_isa(),
                              "bf16_native": True}
    (out / "provenance.json").write_text(json.dumps(provenance, indent=2))
    return out


# ------------------------------------------------------------------------ machine provenance
def test_machine_records_cpu_model_isa_level_and_native_bf16():
    import torch

    from dppt.hardware import bf16_supported

    record = machine()
    assert record["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert record["bf16_native"] is bf16_supported("cpu")
    assert isinstance(record["cpu_model"], str) and record["cpu_model"]
    cpuinfo = Path("/proc/cpuinfo")
    names = [line.partition(":")[2].strip() for line in
             (cpuinfo.read_text().splitlines() if cpuinfo.exists() else [])
             if line.partition(":")[0].strip() == "model name"]
    if names:
        assert record["cpu_model"] == names[0]


def test_cpu_model_falls_back_without_proc_cpuinfo(monkeypatch):
    import platform

    import dppt.io

    def unreadable(*args, **kwargs):
        raise OSError("no /proc here")

    monkeypatch.setattr(dppt.io, "open", unreadable, raising=False)
    assert dppt.io.cpu_model() == (platform.processor() or platform.machine())


def test_isa_level_is_the_one_torch_runs_at():
    """``$ATEN_CPU_CAPABILITY`` lowers the level torch's kernels use: the record follows it."""
    code = "from dppt.io import machine; print(machine()['cpu_capability'])"
    env = {**os.environ, "ATEN_CPU_CAPABILITY": "default", "PYTHONPATH": str(REPO_ROOT)}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "DEFAULT"


# ----------------------------------------------------------------------------- reading rule
def test_outputs_made_elsewhere_are_read_not_run(elsewhere, monkeypatch):
    monkeypatch.setattr(runner, "run_stage", no_run)
    results = runner.stage_results("behavior", "paper", elsewhere)
    assert not results.ran
    pd.testing.assert_frame_equal(results.tables["summary"],
                                  pd.read_csv(COMMITTED / "summary.csv"))
    assert results.provenance["hardware"]["precision"] == "bf16"


def test_the_header_is_the_banner_then_the_profile_and_the_changed_knobs(elsewhere,
                                                                           monkeypatch):
    """What a notebook shows first, in one display: who made the outputs, then what they are."""
    from dppt.reproduce.outputs import StageResults

    monkeypatch.setattr(runner, "run_stage", no_run)
    results = runner.stage_results("behavior", "paper", elsewhere)
    banner, summary = results.header.rsplit("\n\n", 1)
    assert banner == results.banner
    trials = results.provenance["sweep"]["trials"]
    assert summary.startswith(f"Profile **paper**: {trials} trial(s) (")
    assert f"`{elsewhere.resolve()}`" in summary
    assert summary.endswith("Knobs changed from the profile's values: none.")
    changed = {**results.provenance, "protocol": {**results.protocol, "epochs": 3}}
    assert StageResults("behavior", elsewhere, changed).summary.endswith(
        "Knobs changed from the profile's values: `epochs = 3`.")


def test_missing_outputs_another_protocol_or_rerun_run(elsewhere, tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "run_stage", no_run)
    with pytest.raises(Ran):  # missing
        runner.stage_results("behavior", "paper", tmp_path / "empty")
    with pytest.raises(Ran):  # asked
        runner.stage_results("behavior", "paper", elsewhere, rerun=True)
    with pytest.raises(Ran):  # a changed knob is another protocol
        runner.stage_results("behavior", "paper", elsewhere, epochs=3)
    with pytest.raises(Ran):  # another profile
        runner.stage_results("behavior", "tiny", elsewhere)


def test_altered_outputs_are_an_error_naming_the_file_not_a_silent_run(elsewhere, monkeypatch):
    monkeypatch.setattr(runner, "run_stage", no_run)
    with open(elsewhere / "summary.csv", "a") as f:
        f.write("grasp,1,2,3\n")
    with pytest.raises(runner.OutputError, match=r"summary\.csv.*rerun=True"):
        runner.stage_results("behavior", "paper", elsewhere)
    # --reuse-outputs: the stage runs again (and rewrites them), with a warning naming the file
    from dppt.protocols import make_protocol

    with pytest.warns(RuntimeWarning, match=r"summary\.csv"):
        assert runner.existing_results("behavior", make_protocol("behavior"), elsewhere) is None


def test_matching_is_by_stage_and_protocol_only(elsewhere):
    from dppt.protocols import make_protocol

    assert matching_provenance("behavior", make_protocol("behavior"), elsewhere) is not None
    assert matching_provenance("perception", make_protocol("perception"), elsewhere) is None
    assert matching_provenance("behavior", make_protocol("behavior", epochs=3), elsewhere) is None


def test_notebook_reading_parameter_is_checked_in_the_kernel_namespace():
    from dppt.reproduce.notebooks import declared_parameters

    namespace = {k: v for k, (_, v) in declared_parameters("reaching").items()}
    with pytest.raises(ValueError, match=r"'rerun' of reaching\.ipynb must be True or False"):
        runner.notebook_stage("reaching", {**namespace, "rerun": "yes"})
    injected = {**namespace, "rerun": True, "max_klx": 1.0,
                "_ih": ["", "# Parameters\nrerun = True\nmax_klx = 1.0\n"]}
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['max_klx'\].*'rerun'\]"):
        runner.notebook_stage("reaching", injected)


# -------------------------------------------------------------------------------- the banner
def test_banner_names_what_made_them_and_what_differs_here(elsewhere):
    provenance = json.loads((elsewhere / "provenance.json").read_text())
    comparison = compare_outputs(elsewhere)
    assert comparison.hardware == ["precision bf16 there, float32 here",
                                   f"CPU ISA level {other_isa()} there, "
                                   f"{machine()['cpu_capability']} here"]
    assert not comparison.current
    banner = describe_outputs(elsewhere, comparison=comparison)
    first = banner.splitlines()[0]
    assert first.startswith("**Read, not recomputed**")
    for shown in (provenance["git_commit"][:12], provenance["finished"], "on cpu in bf16",
                  FAKE_CPU, other_isa(), f"{provenance['sweep']['trials']} trials"):
        assert shown in first, shown
    assert "- **Hardware:** this machine would compute them differently: precision bf16 " \
           "there, float32 here; CPU ISA level" in banner
    assert "- **Code:** " in banner
    assert ("- **Regenerate:** `papermill notebooks/behavior_models.ipynb out.ipynb "
            f"-p results_dir {elsewhere} -p rerun True` or `dppt train-behavior --out "
            f"{elsewhere}`") in banner


def test_banner_of_outputs_made_here_with_the_same_keys(tmp_path, monkeypatch):
    """Outputs of this checkout's keys, made on this machine: the same trials, the same
    hardware; the ISA level of older provenance is said to be unrecorded."""
    out = tmp_path / "behavior"
    shutil.copytree(COMMITTED, out)
    provenance = json.loads((out / "provenance.json").read_text())
    here = {"device": "cpu", "precision": "float32", "cpu_model": "AMD EPYC",
            "cpu_capability": "AVX2", "bf16_native": False}
    comparison = compare_outputs(out, here=here)
    provenance["sweep"]["key"] = comparison.key_here
    provenance["hardware"] = {"device": "cpu", "precision": "float32"}
    provenance["machine"].pop("cpu_capability", None)
    provenance["git_commit"] = "unknown"  # no commit to compare: the keys decide
    (out / "provenance.json").write_text(json.dumps(provenance))
    comparison = compare_outputs(out, here=here)
    assert comparison.same_keys and comparison.hardware == [] and comparison.current
    assert comparison.unrecorded == ["CPU ISA level"]
    banner = describe_outputs(out, comparison=comparison)
    assert "- **Code:** this checkout runs the same trials" in banner
    assert ("- **Hardware:** the same here (cpu, float32, CPU AMD EPYC (AVX2)); the CPU ISA "
            "level that made them is not recorded.") in banner
    if git_available(OLD_COMMIT):  # the same trials, but stages.py changed since (8742883)
        provenance["git_commit"] = OLD_COMMIT
        (out / "provenance.json").write_text(json.dumps(provenance))
        comparison = compare_outputs(out, here=here)
        assert "dppt/reproduce/stages/reaching.py" in comparison.code_differs
        assert not comparison.current
        banner = describe_outputs(out, comparison=comparison)
        assert ("- **Code:** the same trial keys, but the tables' assembly differs from "
                "`5c5f824dee14` (") in banner and "`dppt/reproduce/stages/" in banner


def test_hardware_differences_name_device_precision_and_isa_level():
    made = {"hardware": {"device": "cuda", "precision": "bf16"},
            "machine": {"cpu_capability": "AVX512", "cpu_model": "X"}}
    here = {"device": "cpu", "precision": "float32", "cpu_capability": "AVX2", "cpu_model": "Y"}
    assert hardware_differences(made, here) == (
        ["device cuda there, cpu here", "precision bf16 there, float32 here",
         "CPU ISA level AVX512 there, AVX2 here"], [])
    assert hardware_differences({"hardware": made["hardware"]}, here)[1] == ["CPU ISA level"]
    assert hardware_differences({}, here) == ([], ["device", "precision", "CPU ISA level"])
    # torch capped to AVX2 but numpy not: the same three keys, another compute class
    mixed = "cpu/float32/mixed(aten=AVX2,onednn=AVX2,mkl=AVX2,numpy=AVX512)"
    same = {"hardware": {"device": "cpu", "precision": "float32", "compute": mixed},
            "machine": {"cpu_capability": "AVX2"}}
    assert hardware_differences(same, here | {"compute": "cpu/float32/AVX2"})[0] == [
        f"compute class {mixed} there, cpu/float32/AVX2 here"]
    assert hardware_differences(same, here | {"compute": mixed}) == ([], [])


def git_available(commit: str) -> bool:
    return shutil.which("git") is not None and subprocess.run(
        ["git", "cat-file", "-e", f"{commit}^{{commit}}"], cwd=REPO_ROOT,
        capture_output=True).returncode == 0


def test_code_changes_name_the_stage_files_changed_since_the_commit():
    if not git_available(OLD_COMMIT):
        pytest.skip("needs git and the project's history")
    assert "dppt/stats.py" in code_changes(OLD_COMMIT, ["dppt.stats"])
    assert code_changes(OLD_COMMIT + "+dirty", ["dppt.stats"]) == \
        code_changes(OLD_COMMIT, ["dppt.stats"])
    assert code_changes("0" * 40, ["dppt.stats"]) is None  # not in this clone
    assert code_changes("dppt==0.1.0", ["dppt.stats"]) is None  # an installed dppt's record
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()
    files = ["dppt/__init__.py", "dppt/fingerprint.py", "dppt/reproduce/stages",
             "dppt/reproduce/sweep.py"]
    if subprocess.run(["git", "diff", "--quiet", "HEAD", "--", *files], cwd=REPO_ROOT).returncode:
        pytest.skip("those files have uncommitted changes")
    assert code_changes(head, ["dppt.fingerprint"]) == []


def test_a_prose_edit_is_no_code_change(tmp_path):
    """Docstrings, comments and layout are not code; a constant, a name or a statement is."""
    old = 'def f(x):\n    """Old words."""\n    return x + 1  # one\n'
    path = tmp_path / "m.py"
    for same in ('def f(x):\n    """New words,\n    two lines."""\n\n    return x + 1\n',
                 '"""A module docstring."""\n'
                 'def f(x):\n    return (x +\n            1)  # other\n'):
        path.write_text(same)
        assert same_code(old, path)
    for other in ('def f(x):\n    """Old words."""\n    return x + 2\n',
                  'def f(y):\n    """Old words."""\n    return y + 1\n',
                  'def f(x):\n    """Old words."""\n    print(x)\n    return x + 1\n',
                  'def f(x):\n    "Old words."\n    "a string statement is code"\n'
                  '    return x + 1\n'):
        path.write_text(other)
        assert not same_code(old, path)
    assert not same_code(None, path) and not same_code("def (:", path)
    assert not same_code(old, tmp_path / "missing.py")


# ------------------------------------------------------------- notebooks and command line
def execute(name: str, output: Path, parameters: dict):
    papermill = pytest.importorskip("papermill")
    nbformat = pytest.importorskip("nbformat")
    from dppt.reproduce.notebooks import kernel_name

    papermill.execute_notebook(REPO_ROOT / "notebooks" / f"{name}.ipynb", output,
                               parameters=parameters, kernel_name=kernel_name(),
                               cwd=str(output.parent), progress_bar=False)
    return nbformat.read(output, as_version=4)


def test_notebook_reads_outputs_made_elsewhere_with_no_work(elsewhere, tmp_path, monkeypatch):
    """The paper profile's committed outputs, made in bf16 on another CPU: the notebook reads
    them with an empty cache (nothing is trained, no trial runs) and opens with the banner."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("DPPT_CACHE", str(cache))
    written = {p.name: p.stat().st_mtime_ns for p in elsewhere.iterdir()}
    start = time.perf_counter()
    nb = execute("behavior_models", tmp_path / "read.ipynb", {"results_dir": str(elsewhere)})
    assert time.perf_counter() - start < 60
    assert not [o for c in nb.cells for o in c.get("outputs", []) if o.output_type == "error"]
    setup = next(c for c in nb.cells if "notebook_stage(" in c.source)
    banner = setup.outputs[0]["data"]["text/markdown"]  # the notebook's first output
    assert banner.startswith("**Read, not recomputed**")
    assert FAKE_CPU in banner and "precision bf16 there, float32 here" in banner
    assert "-p rerun True" in banner
    assert [c for c in nb.cells if "behavior_summary" in c.metadata.get("tags", [])][0].outputs
    assert not (cache / "trials").exists() and not list(cache.glob("behavior/*.pt"))
    assert {p.name: p.stat().st_mtime_ns for p in elsewhere.iterdir()} == written


def test_notebook_rerun_runs_the_stage(elsewhere, tmp_path, monkeypatch):
    """``-p rerun True`` goes to run_stage: with a cache that cannot be written it stops there,
    before any work, naming the cache (a real rerun of the paper profile takes an hour)."""
    papermill = pytest.importorskip("papermill")
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("")
    monkeypatch.setenv("DPPT_CACHE", str(blocked))
    with pytest.raises(papermill.PapermillExecutionError, match="cannot write in"):
        execute("behavior_models", tmp_path / "rerun.ipynb",
                {"results_dir": str(elsewhere), "rerun": True})


def test_stage_command_reads_with_reuse_outputs_only(elsewhere, monkeypatch, capsys):
    from dppt import cli

    monkeypatch.setattr(runner, "run_stage", no_run)
    monkeypatch.setattr("dppt.reproduce.run_stage", no_run)
    assert cli.main(["train-behavior", "--reuse-outputs", "--out", str(elsewhere)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("**Read, not recomputed**") and FAKE_CPU in printed
    assert "grasp" in printed  # the stage's table
    with pytest.raises(Ran):
        cli.main(["train-behavior", "--out", str(elsewhere)])


def test_reproduce_recomputes_unless_asked_to_reuse_outputs(elsewhere, tmp_path, monkeypatch):
    root = tmp_path / "repro"
    (root / "results").mkdir(parents=True)
    shutil.move(elsewhere, root / "results" / "behavior")
    monkeypatch.setattr(runner, "run_stage", no_run)
    with pytest.raises(Ran):  # make reproduce: recomputes what the cache lacks
        runner.reproduce("paper", ["behavior"], out=root, reports=False, progress=False)
    record = runner.reproduce("paper", ["behavior"], out=root, reports=False, progress=False,
                              reuse_outputs=True)
    made = json.loads((root / "results" / "behavior" / "provenance.json").read_text())
    assert record["stages"]["behavior"]["reused"] == made["git_commit"]
    assert record["stages"]["behavior"]["trials"] == 2

"""Integrity: a corrupt artefact is never used, outputs are checked when read, bad input fails
before any work (docs/design.md §10).

Everything runs at the ``tiny`` profile with its own ``DPPT_CACHE`` and output folders under the
test's temporary directory. The stage-level tests share one small reaching run (TRPO, faithful,
one trial: three trials in all).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import typing
import warnings
from pathlib import Path

import pytest

from dppt.io import REPO_ROOT
from dppt.protocols import PROTOCOLS, make_protocol

SMALL = {"algorithms": ["trpo"], "variants": ["faithful"], "trials": 1}
TABLES = ("curves.csv", "evaluation.csv", "table1.csv", "references.csv", "targets.csv")


def flip_byte(path: Path, offset: int | None = None) -> None:
    """Flip one byte of a file in place (by default in its middle), keeping its size."""
    data = bytearray(path.read_bytes())
    data[len(data) // 2 if offset is None else offset] ^= 0x01
    path.write_bytes(bytes(data))


def env(cache: Path, **extra: str) -> dict[str, str]:
    return {**os.environ, "DPPT_CACHE": str(cache), "MUJOCO_GL": "egl", **extra}


#: a refusal comes before any work: alone it takes about 3 s (interpreter and imports), on a
#: loaded 2-core machine up to 6 s; the tiny stage's work alone takes about 27 s. The bound
#: tells the two apart without timing the refusal itself.
BEFORE_WORK_S = 15


def dppt(*args: str, cache: Path, timeout: float = 60) -> tuple[subprocess.CompletedProcess,
                                                                 float]:
    """Run the command line in a subprocess; its result and wall seconds."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "dppt.cli", *args], env=env(cache),
                          capture_output=True, text=True, timeout=timeout)
    return done, time.perf_counter() - start


# ------------------------------------------------------------------ knobs: finite, in range
def float_knobs() -> list[tuple[str, str, bool]]:
    """Every float knob of every protocol: (stage, name, whether it is a list of floats)."""
    found = []
    for stage, cls in PROTOCOLS.items():
        for name, annotation in typing.get_type_hints(cls).items():
            if annotation is float:
                found.append((stage, name, False))
            elif typing.get_origin(annotation) is tuple and typing.get_args(annotation)[0] \
                    is float:
                found.append((stage, name, True))
    return found


def test_every_protocol_has_float_knobs_to_check():
    stages = {stage for stage, _, _ in float_knobs()}
    # the model-draw study's protocol has counts and names only
    assert stages == set(PROTOCOLS) - {"draws"} and len(float_knobs()) >= 15
    assert ("regimes", "max_kls", True) in float_knobs()


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan")],
                         ids=["inf", "-inf", "nan"])
@pytest.mark.parametrize(("stage", "name", "listed"), float_knobs(),
                         ids=[f"{s}.{n}" for s, n, _ in float_knobs()])
def test_non_finite_float_knobs_are_refused_naming_the_knob(stage, name, listed, value):
    from dppt.protocols import ZERO_ALLOWED

    bound = ">= 0" if name in ZERO_ALLOWED else "> 0"
    with pytest.raises(ValueError) as err:
        make_protocol(stage, "tiny", **{name: [value] if listed else value})
    assert str(err.value) == f"{name} must be a finite number {bound}, got {value!r}"
    # a negative one names the same range
    with pytest.raises(ValueError, match=rf"^{name} must be {bound}, got -1.0$"):
        make_protocol(stage, "tiny", **{name: [-1.0] if listed else -1.0})


def test_config_json_is_strict_json(tmp_path):
    from dppt.reproduce.stages import write_config

    def strict(text: str):
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))

    for stage in PROTOCOLS:
        path = write_config(tmp_path / stage, make_protocol(stage, "tiny"), stage)
        assert strict(path.read_text())["stage"] == stage
    bad = dataclasses.replace(make_protocol("reaching", "tiny"), max_kl=float("inf"))
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        write_config(Path("/nonexistent-never-written"), bad, "reaching")


@pytest.mark.parametrize(("flag", "value"), [("--max-kl", "inf"), ("--init-std", "-inf"),
                                             ("--vpg-learning-rate", "nan")])
def test_cli_refuses_non_finite_knobs_in_one_line(flag, value, tmp_path):
    done, seconds = dppt("reaching", "--profile", "tiny", f"{flag}={value}", "--out",
                         str(tmp_path / "out"), cache=tmp_path / "cache")
    name = flag.lstrip("-").replace("-", "_")
    assert done.returncode == 2 and seconds < BEFORE_WORK_S
    assert done.stderr == f"dppt: error: {name} must be a finite number > 0, got {value}\n"
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


# ----------------------------------------------------------------- folders: writable first
@pytest.mark.parametrize("which", ["out", "cache"])
def test_unwritable_out_or_cache_fails_fast_in_one_line(which, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out, cache = tmp_path / "out", tmp_path / "cache"
    if which == "out":
        out = blocker / "out"
    else:
        cache = blocker / "cache"
    for command in (["reaching", "--profile", "tiny", "--out", str(out)],
                    ["reproduce", "--profile", "tiny", "--only", "reaching", "--no-reports",
                     "--out", str(out)]):
        done, seconds = dppt(*command, cache=cache)
        assert done.returncode == 1 and seconds < BEFORE_WORK_S, done.stderr
        lines = done.stderr.splitlines()
        assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
        assert lines[0].startswith(f"dppt: error: cannot write in {blocker}/")
        assert lines[0].endswith("a component of the path is not a directory (ENOTDIR)")
        assert ("the output folder" if which == "out" else "the cache, $DPPT_CACHE") in lines[0]
    assert not (tmp_path / "cache" / "trials").exists()


@contextlib.contextmanager
def mounted_tmpfs(mount: Path, options: str):
    """A 64 KiB tmpfs at ``mount`` with mount ``options`` (root only); skip where it cannot be
    mounted."""
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"{options},size=64k", "tmpfs",
                           str(mount)], capture_output=True, text=True)
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=False)


@pytest.fixture
def tmpfs(tmp_path):
    """A writable 64 KiB tmpfs."""
    with mounted_tmpfs(tmp_path / "tmpfs", "rw") as mount:
        yield mount


def fill(folder: Path) -> None:
    """Write into ``folder`` until its file system is full."""
    with open(folder / "filler", "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
                f.flush()
        except OSError as err:
            assert err.errno == errno.ENOSPC


def test_a_full_disk_is_one_line_naming_the_folder(tmpfs, tmp_path):
    from dppt.io import StorageError, atomic_write, remove_stale_temporaries, write_artefact

    cache = tmpfs / "cache"
    cache.mkdir()
    fill(tmpfs)
    done, seconds = dppt("reaching", "--profile", "tiny", "--out", str(tmp_path / "out"),
                         cache=cache)
    assert done.returncode == 1 and seconds < BEFORE_WORK_S
    assert done.stderr == (f"dppt: error: cannot write in {cache} (the cache, $DPPT_CACHE): "
                           "no space left on device (ENOSPC)\n")
    # a write that fills the disk mid-way: a StorageError naming the folder, no temp file left
    (tmpfs / "filler").unlink()
    target = tmpfs / "cache" / "behavior" / "big.npz"
    for write in (lambda p: p.write_bytes(b"x" * 200_000), b"x" * 200_000):
        with pytest.raises(StorageError, match=rf"^cannot write in {re.escape(str(target.parent))}"
                                               r": no space left on device \(ENOSPC\)$"):
            if callable(write):
                atomic_write(target, write)
            else:
                write_artefact(target, write)
        assert list(target.parent.iterdir()) == []
    assert remove_stale_temporaries(target.parent) == []


def test_a_read_only_cache_is_one_line(tmp_path):
    with mounted_tmpfs(tmp_path / "ro", "ro") as mount:
        done, seconds = dppt("reaching", "--profile", "tiny", "--out", str(tmp_path / "out"),
                             cache=mount / "cache")
    assert done.returncode == 1 and seconds < BEFORE_WORK_S
    assert done.stderr == (f"dppt: error: cannot write in {mount / 'cache'} (the cache, "
                           "$DPPT_CACHE): read-only file system (EROFS)\n")


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EACCES, errno.EROFS, errno.ENOTDIR])
def test_storage_errors_in_words_simulated(code, tmp_path, monkeypatch, capsys):
    """Wherever a write fails for lack of space or permission (simulated here: as root, no
    folder refuses a write), the command line prints one line naming the folder."""
    import dppt.reproduce
    from dppt.cli import main
    from dppt.io import STORAGE_ERRNOS, StorageError, atomic_write

    def failing(path: Path) -> None:
        path.write_bytes(b"partial")
        raise OSError(code, os.strerror(code))

    with pytest.raises(StorageError) as err:
        atomic_write(tmp_path / "folder" / "table.csv", failing)
    assert err.value.errno == code and err.value.filename == str(tmp_path / "folder")
    assert str(err.value) == (f"cannot write in {tmp_path / 'folder'}: {STORAGE_ERRNOS[code]} "
                              f"({errno.errorcode[code]})")
    assert list((tmp_path / "folder").iterdir()) == []  # the partial temp file is gone

    def run_stage(*args, **kwargs):
        raise err.value

    monkeypatch.setattr(dppt.reproduce, "run_stage", run_stage)
    assert main(["reaching", "--profile", "tiny", "--out", str(tmp_path / "out")]) == 1
    assert capsys.readouterr().err == f"dppt: error: {err.value}\n"


# ------------------------------------------------------------------ a small reaching stage
needs_reaching = pytest.mark.skipif(importlib.util.find_spec("dppt.experiments.reaching") is None,
                                    reason="the reaching stage is not installed")


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> Path:
    """A cache with the tiny grasp VAE (what reaching loads), trained once."""
    path = tmp_path_factory.mktemp("models")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(path))
        from dppt.behavior.model import load_behavior

        load_behavior("grasp", "tiny", progress=False)
    return path


@pytest.fixture(scope="module")
def clean(models, tmp_path_factory) -> dict:
    """One clean small reaching run: its cache, output folder and the bytes of its tables."""
    from dppt.reproduce import run_stage

    root = tmp_path_factory.mktemp("clean")
    cache, out = root / "cache", root / "out"
    shutil.copytree(models, cache)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DPPT_CACHE", str(cache))
        output = run_stage("reaching", "tiny", out, progress=False, **SMALL)
    return {"cache": cache, "out": out, "trials": len(output.sweep.trials),
            "tables": {n: (out / n).read_bytes() for n in TABLES}}


@pytest.fixture
def copy(clean, tmp_path, monkeypatch) -> tuple[Path, Path]:
    """A copy of the clean run's cache (set as ``DPPT_CACHE``) and output folder."""
    cache, out = tmp_path / "cache", tmp_path / "out"
    shutil.copytree(clean["cache"], cache)
    shutil.copytree(clean["out"], out)
    monkeypatch.setenv("DPPT_CACHE", str(cache))
    return cache, out


@needs_reaching
def test_provenance_lists_every_output_with_its_digest_and_shape(clean):
    from dppt.io import file_digest
    from dppt.reproduce import read_stage

    out = clean["out"]
    provenance = json.loads((out / "provenance.json").read_text())
    listed = provenance["outputs"]
    written = {p.name for p in out.iterdir()} - {"provenance.json"}
    assert set(listed) == written
    assert {"table1.csv", "fig6_reaching_curves.png", "config.json"} <= written
    assert all(listed[n]["sha256"] == file_digest(out / n) for n in listed)
    stage = read_stage("reaching", out)
    table = stage.tables["table1"]
    assert listed["table1.csv"] == {"sha256": file_digest(out / "table1.csv"),
                                    "rows": len(table), "columns": list(table.columns)}
    assert len(table) >= 2 and set(stage.tables) == {Path(n).stem for n in TABLES}


@needs_reaching
@pytest.mark.parametrize("damage", ["flipped byte", "cut at a row", "missing"])
def test_an_altered_or_incomplete_output_is_refused_then_rewritten(damage, clean, copy):
    from dppt.reproduce import OutputError, read_stage, run_stage

    _, out = copy
    csv = out / "table1.csv"
    lines = csv.read_bytes().splitlines(keepends=True)
    if damage == "flipped byte":
        data = bytearray(csv.read_bytes())
        data[data.index(b".", len(lines[0])) + 1] ^= 0x01  # a digit of a value: still a table
        csv.write_bytes(bytes(data))
    elif damage == "cut at a row":
        csv.write_bytes(b"".join(lines[:2]))  # a well-formed table of one row
    else:
        csv.unlink()
    message = {"flipped byte": rf"{csv} was altered or is incomplete",
               "cut at a row": rf"{csv} was altered or is incomplete",
               "missing": rf"{csv} is missing"}[damage]
    with pytest.raises(OutputError, match=message):
        read_stage("reaching", out)
    # the next run (every trial cached) finds it and writes the outputs again
    with pytest.warns(RuntimeWarning, match=rf"rewriting the outputs in {out}"):
        again = run_stage("reaching", "tiny", out, progress=False, **SMALL)
    assert again.sweep.cached == clean["trials"]
    assert {n: (out / n).read_bytes() for n in TABLES} == clean["tables"]
    read_stage("reaching", out)


@needs_reaching
def test_a_table_cut_at_a_row_is_refused_by_its_shape_even_without_digests(copy):
    """The shape check alone (rows, columns from the provenance) also refuses a cut table."""
    from dppt.reproduce import OutputError, check_outputs

    _, out = copy
    provenance = json.loads((out / "provenance.json").read_text())
    for entry in provenance["outputs"].values():
        entry.pop("sha256")
    csv = out / "table1.csv"
    csv.write_bytes(b"".join(csv.read_bytes().splitlines(keepends=True)[:2]))
    rows = provenance["outputs"]["table1.csv"]["rows"]
    with pytest.raises(OutputError, match=rf"{csv} has 1 rows and columns .*, expected {rows} "
                                          "rows"):
        check_outputs(out, provenance)


@needs_reaching
def test_a_corrupt_model_and_trial_file_are_rebuilt_to_the_clean_tables(clean, copy):
    from dppt.behavior.model import behavior_model, checkpoint_stem
    from dppt.reproduce import run_stage
    from dppt.reproduce.sweep import trials_dir

    cache, _ = copy
    out = cache.parent / "again"
    pt = checkpoint_stem(behavior_model("grasp", "tiny")).with_suffix(".pt")
    flip_byte(pt)
    trial = sorted(trials_dir("reaching").glob("*.pkl"))[0]
    flip_byte(trial)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = run_stage("reaching", "tiny", out, progress=False, **SMALL)
    said = "\n".join(str(w.message) for w in caught)
    assert f"corrupt or truncated cache file {pt}" in said
    assert f"unreadable trial file {trial}" in said
    assert again.sweep.ran >= 1
    assert {n: (out / n).read_bytes() for n in TABLES} == clean["tables"]


@needs_reaching
def test_trials_record_their_models_digest_and_rerun_when_it_changes(clean, copy):
    import torch

    from dppt.behavior.model import behavior_model, checkpoint_stem
    from dppt.behavior.vae import TrajectoryVAE
    from dppt.checkpoint import read_metadata, save_checkpoint
    from dppt.io import file_digest
    from dppt.reproduce import run_stage
    from dppt.reproduce.runner import plan_stage

    cache, out = copy
    stage, _, trials = plan_stage("reaching", "tiny", **SMALL)
    ready, _ = stage.prepare(trials)
    spec = behavior_model("grasp", "tiny")
    stem = checkpoint_stem(spec)
    assert {t.models["vae"] for t in ready} == {file_digest(stem.with_suffix(".pt"))}
    # the model is rebuilt with other weights (a valid file, a new digest, the same key)
    model = TrajectoryVAE(spec.vae)
    meta = read_metadata(stem)
    model.load_state_dict(torch.load(stem.with_suffix(".pt"), weights_only=True))
    with torch.no_grad():
        next(model.parameters()).add_(0.01)
    save_checkpoint(stem, model, kind=meta["kind"], config=spec.vae,
                    data_hash=meta["data_hash"], extra=meta["extra"])
    with pytest.warns(RuntimeWarning, match=r"computed with models .*a model was rebuilt"):
        again = run_stage("reaching", "tiny", out, progress=False, **SMALL)
    assert again.sweep.ran == clean["trials"] and again.sweep.cached == 0


@needs_reaching
def test_the_readme_writer_refuses_an_altered_table(copy):
    from dppt.reproduce import OutputError
    from dppt.reproduce.readme import block

    _, out = copy
    assert "| reference: initial policy |" in block("table1", {"reaching": out})
    flip_byte(out / "references.csv", len((out / "references.csv").read_bytes()) - 3)
    with pytest.raises(OutputError, match=rf"{out / 'references.csv'} was altered"):
        block("table1", {"reaching": out})


@needs_reaching
def test_a_notebook_on_a_cut_table_fails_naming_it(clean, copy, tmp_path):
    """The reaching notebook run by hand with papermill on results whose Table I was cut at a
    row boundary stops with the file's name; it draws no partial table."""
    papermill = pytest.importorskip("papermill")
    from dppt.reproduce.notebooks import kernel_name

    _, out = copy
    csv = out / "table1.csv"
    csv.write_bytes(b"".join(csv.read_bytes().splitlines(keepends=True)[:2]))
    with pytest.raises(papermill.PapermillExecutionError,
                       match=rf"OutputError: {csv} was altered or is incomplete"):
        papermill.execute_notebook(REPO_ROOT / "notebooks" / "reaching.ipynb",
                                   tmp_path / "out.ipynb", kernel_name=kernel_name(),
                                   parameters={"profile": "tiny", "results_dir": str(out),
                                               **SMALL},
                                   cwd=str(tmp_path), progress_bar=False)


# ------------------------------------------------------------------------ killed writes
WRITER = """
import sys, time
from pathlib import Path
from dppt.io import atomic_write

def slow(path):
    with open(path, "wb") as f:
        while True:
            f.write(b"x" * 1_000_000)
            f.flush()
            time.sleep(0.01)

atomic_write(Path(sys.argv[1]) / "fig6_reaching_curves_all_variants.png", slow)
"""


@needs_reaching
def test_no_temp_file_survives_a_killed_write(clean, copy):
    from dppt.io import TEMP_PATTERN, _locked_temp, remove_stale_temporaries
    from dppt.reproduce import run_stage

    _, out = copy
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(WRITER), str(out)],
                            env=env(out.parent / "unused"))
    try:
        deadline = time.monotonic() + 60
        pattern = ".fig6_reaching_curves_all_variants.png.*.png"
        while not [p for p in out.glob(pattern) if p.stat().st_size]:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        (tmp,) = out.glob(".fig6_reaching_curves_all_variants.png.*.png")
        assert TEMP_PATTERN.match(tmp.name)
        # a write in progress is never taken for a stale one
        assert remove_stale_temporaries(out) == [] and tmp.exists()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert tmp.exists()  # SIGKILL: no clean-up ran
    live = _locked_temp(out / "table1.md")  # another writer, alive: its file is kept
    try:
        again = run_stage("reaching", "tiny", out, progress=False, **SMALL)
        assert not tmp.exists() and Path(live[1]).exists()
    finally:
        os.close(live[0])
        os.unlink(live[1])
    assert again.sweep.cached == clean["trials"]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


# ------------------------------------------------------------------- the committed results
STAGE_DIRS = sorted(p.parent.name for p in (REPO_ROOT / "results").glob("*/provenance.json"))


@pytest.mark.parametrize("stage", STAGE_DIRS)
def test_committed_results_pass_the_output_check(stage):
    from dppt.reproduce import read_stage

    out = REPO_ROOT / "results" / stage
    provenance = json.loads((out / "provenance.json").read_text())
    if "outputs" not in provenance:
        pytest.skip(f"results/{stage}/provenance.json lists no output digests yet (written "
                    "before they were recorded); the next reference run records them")
    results = read_stage(stage, out)
    assert set(provenance["outputs"]) >= {f"{n}.csv" for n in results.tables}

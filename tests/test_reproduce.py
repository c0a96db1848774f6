"""``dppt reproduce``: resumable sweeps, fail-fast validation, Ray, notebooks, reports, runs.

Every test uses the ``tiny`` profile, its own ``DPPT_CACHE`` and an output folder under the
test's temporary directory: the repository's ``results/`` and ``reports/`` are never touched.
The tiny grasp VAE is trained once per session and copied into each test's cache.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from dppt.io import REPO_ROOT, TEMP_PATTERN, write_artefact
from dppt.protocols import make_protocol
from dppt.reproduce import STAGES, run_stage
from dppt.reproduce.stages import ReachingStage

REACHING_TABLES = ("curves.csv", "evaluation.csv", "table1.csv", "table1.md",
                   "references.csv", "targets.csv")

needs_reaching = pytest.mark.skipif(
    ReachingStage().missing() is not None, reason=f"reaching stage: {ReachingStage().missing()}")


# ----------------------------------------------------------------------------------- fixtures
def fresh_cache(model_cache: Path, path: Path) -> Path:
    """A cache with the trained models (conftest's ``model_cache``) and no finished trials."""
    shutil.copytree(model_cache, path)
    return path


@pytest.fixture
def cache(model_cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = fresh_cache(model_cache, tmp_path / "cache")
    monkeypatch.setenv("DPPT_CACHE", str(path))
    return path


def dppt_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "dppt.cli", "reproduce", "--profile", "tiny", *args]


def run_env(cache: Path) -> dict[str, str]:
    return {**os.environ, "DPPT_CACHE": str(cache), "MUJOCO_GL": "egl"}


def run_dppt(cache: Path, *args: str) -> subprocess.CompletedProcess:
    done = subprocess.run(dppt_command(*args), env=run_env(cache), capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def tables(out: Path) -> dict[str, bytes]:
    return {name: (out / "results" / "reaching" / name).read_bytes() for name in REACHING_TABLES}


@pytest.fixture(scope="module")
def clean_tables(model_cache: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Reaching tables of one clean, uninterrupted run (``--jobs 1``, local)."""
    root = tmp_path_factory.mktemp("clean")
    run_dppt(fresh_cache(model_cache, root / "cache"), "--only", "reaching", "--no-reports",
             "--out", str(root / "out"))
    return tables(root / "out")


# ------------------------------------------------------------------------------ sweep runner
@dataclass(frozen=True)
class Square:
    x: int


def square(config: Square) -> int:
    return config.x ** 2


def must_not_run(config: Square) -> int:
    raise AssertionError(f"trial {config} ran again although it was finished")


def test_sweep_caches_each_trial_and_skips_finished_ones(tmp_path, monkeypatch):
    from dppt.reproduce.sweep import Trial, run_trials, trials_dir

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    first = run_trials([Trial("unit", square, Square(x)) for x in range(4)], progress=False)
    assert first.results == [0, 1, 4, 9] and first.cached == 0
    assert len(list(trials_dir("unit").glob("*.pkl"))) == 4
    # same stage and configs: loaded, never run again, in plan order
    again = run_trials([Trial("unit", must_not_run, Square(x)) for x in (3, 1)], progress=False)
    assert again.results == [9, 1] and again.cached == 2 and again.ran == 0
    # a trial whose models changed (other deps) is not finished
    changed = run_trials([Trial("unit", square, Square(3), deps={"vae": "new"})], progress=False)
    assert changed.results == [9] and changed.ran == 1
    # parallel (loky) runs give the same results in plan order
    parallel = run_trials([Trial("unit2", square, Square(x)) for x in range(5)], jobs=2,
                          progress=False)
    assert parallel.results == [0, 1, 4, 9, 16]


def test_a_repeated_trial_runs_once_and_counts_as_cached_once_finished(tmp_path, monkeypatch):
    from dppt.reproduce.sweep import Trial, run_trials

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    first = run_trials([Trial("unit", square, Square(x)) for x in (3, 3, 1)], progress=False)
    assert first.results == [9, 9, 1] and first.ran == 3 and first.cached == 0
    again = run_trials([Trial("unit", must_not_run, Square(x)) for x in (3, 3, 1)],
                       progress=False)
    assert again.results == [9, 9, 1] and again.ran == 0 and again.cached == 3


def test_a_lone_trial_leaves_this_process_threads_as_they_were(tmp_path, monkeypatch):
    """With two jobs and one trial to run, the trial runs here without the workers' settings:
    the thread count the driver's next ``f_p`` training uses is unchanged."""
    import torch

    from dppt.reproduce.sweep import Trial, run_trials

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        result = run_trials([Trial("unit", square, Square(5))], jobs=2, progress=False)
        after = torch.get_num_threads(), os.environ.get("OMP_NUM_THREADS")
    finally:
        torch.set_num_threads(threads)
    assert result.results == [25] and after == (2, None)


def test_sweep_rejects_a_trial_file_of_another_config(tmp_path, monkeypatch):
    from dppt.reproduce.sweep import Trial, run_trials

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    trial = Trial("unit", square, Square(2))
    run_trials([trial], progress=False)
    record = pickle.loads(trial.path.read_bytes())
    # a well-formed file (with its digest) of another config: an error
    write_artefact(trial.path, pickle.dumps({**record, "config": Square(3)}))
    with pytest.raises(ValueError, match="holds Square"):
        run_trials([trial], progress=False)
    trial.path.write_bytes(b"truncated")  # unreadable: warned about and run again
    with pytest.warns(RuntimeWarning, match="unreadable trial file"):
        assert run_trials([trial], progress=False).results == [4]


def flip_byte(path: Path, offset: int | None = None) -> None:
    """Flip one byte of a file in place (by default in its middle), keeping its size."""
    data = bytearray(path.read_bytes())
    offset = len(data) // 2 if offset is None else offset
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def test_a_trial_file_with_a_flipped_byte_is_reported_deleted_and_rerun(tmp_path, monkeypatch):
    from dppt.io import digest_path
    from dppt.reproduce.sweep import Trial, run_trials

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    trial = Trial("unit", square, Square(7))
    run_trials([trial], progress=False)
    assert digest_path(trial.path).exists()  # written with its digest
    # a flip inside the pickled result: the file still unpickles, to a wrong result
    data = trial.path.read_bytes()
    offset = data.index(b"K1", data.index(b"result")) + 1  # BININT1 49, its value byte
    flip_byte(trial.path, offset)
    assert pickle.loads(trial.path.read_bytes())["result"] != 49
    with pytest.warns(RuntimeWarning, match=rf"unreadable trial file {trial.path} .*sha256"):
        again = run_trials([trial], progress=False)
    assert again.results == [49] and again.ran == 1
    assert run_trials([Trial("unit", must_not_run, Square(7))], progress=False).results == [49]
    # with verification off (to measure its cost), the altered file is read as it is
    flip_byte(trial.path, offset)
    monkeypatch.setenv("DPPT_VERIFY", "0")
    assert run_trials([Trial("unit", must_not_run, Square(7))],
                      progress=False).results != [49]


def test_a_trial_whose_models_digest_changed_is_rerun(tmp_path, monkeypatch):
    from dppt.reproduce.sweep import Trial, run_trials

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path))
    deps = {"vae": "vae-grasp-0123"}
    first = run_trials([Trial("unit", square, Square(3), deps, models={"vae": "aa" * 32})],
                       progress=False)
    assert first.ran == 1
    same = run_trials([Trial("unit", must_not_run, Square(3), deps, models={"vae": "aa" * 32})],
                      progress=False)
    assert same.cached == 1  # same key, same model content: loaded
    # same key (same configs, code and model cache key) but the model's content changed
    rebuilt = Trial("unit", square, Square(3), deps, models={"vae": "bb" * 32})
    assert rebuilt.key == first.trials[0].key
    with pytest.warns(RuntimeWarning, match=r"computed with models .* \(a model was rebuilt\)"):
        again = run_trials([rebuilt], progress=False)
    assert again.ran == 1 and again.results == [9]
    assert run_trials([Trial("unit", must_not_run, Square(3), deps, models={"vae": "bb" * 32})],
                      progress=False).cached == 1


# --------------------------------------------------------------------------- resumability
@needs_reaching
def test_killed_reproduction_resumes_to_identical_tables(model_cache, tmp_path, clean_tables):
    cache, out = fresh_cache(model_cache, tmp_path / "cache"), tmp_path / "out"
    trials = cache / "trials" / "reaching"
    args = ("--only", "reaching", "--no-reports", "--out", str(out))
    proc = subprocess.Popen(dppt_command(*args, "--jobs", "2"), env=run_env(cache),
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)

    def finished_trials() -> int:  # not the temp file of a write the kill interrupted
        return sum(not TEMP_PATTERN.match(p.name) for p in trials.glob("*.pkl"))

    try:
        deadline = time.monotonic() + 300
        while finished_trials() < 3:
            assert proc.poll() is None, "the reproduction ended before it could be killed"
            assert time.monotonic() < deadline, "no trial finished in 300 s"
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its loky workers
        proc.wait()
    finished = finished_trials()
    total = len(ReachingStage().plan(make_protocol("reaching", "tiny")))
    assert 3 <= finished < total
    assert not (out / "results" / "reaching" / "provenance.json").exists()
    resumed = run_dppt(cache, *args)  # killed with 2 loky workers, resumed with 1
    assert f"reaching: {total} trials ({finished} cached)" in resumed.stdout
    assert tables(out) == clean_tables
    provenance = json.loads((out / "results" / "reaching" / "provenance.json").read_text())
    assert provenance["sweep"]["cached"] == finished
    with pytest.MonkeyPatch.context() as mp:  # nothing left to do: all cached, nothing rewritten
        mp.setenv("DPPT_CACHE", str(cache))
        again = run_stage("reaching", "tiny", out / "results" / "reaching", progress=False)
    assert again.sweep.cached == total
    assert json.loads((out / "results" / "reaching" / "provenance.json").read_text()) == \
        provenance


@needs_reaching
def test_the_stage_command_is_the_same_path_as_reproduce(model_cache, tmp_path, clean_tables):
    """``dppt reaching`` runs the stage runner: exactly the tables of ``dppt reproduce``."""
    cache, out = fresh_cache(model_cache, tmp_path / "cache"), tmp_path / "direct"
    done = subprocess.run([sys.executable, "-m", "dppt.cli", "reaching", "--profile", "tiny",
                           "--no-progress", "--out", str(out)], env=run_env(cache),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "| TRPO |" in done.stdout and f"wrote {out}" in done.stdout
    assert {n: (out / n).read_bytes() for n in REACHING_TABLES} == clean_tables
    config = json.loads((out / "config.json").read_text())
    assert config["protocol"]["profile"] == "tiny" and config["changed"] == {}
    assert not config["reference"]


@needs_reaching
def test_runs_never_overwrite_results_and_leave_git_clean(cache, tmp_path):
    """Without ``--out``, a tiny run goes to ``runs/<stage>/<hash>/`` (git-ignored)."""
    from dppt.reproduce import default_out, list_runs

    def status() -> str:
        return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"],
                              cwd=REPO_ROOT, capture_output=True, text=True).stdout

    if subprocess.run(["git", "rev-parse"], cwd=REPO_ROOT, capture_output=True).returncode:
        pytest.skip("not a git checkout")
    assert default_out("reaching", make_protocol("reaching")) == REPO_ROOT / "results" / \
        "reaching"
    protocol = make_protocol("reaching", "tiny", algorithms=["trpo"], variants=["faithful"],
                             trials=1, max_kl=0.02)
    out = default_out("reaching", protocol)
    assert out.parent == REPO_ROOT / "runs" / "reaching"
    before = status()
    try:
        output = run_stage("reaching", "tiny", progress=False, algorithms=["trpo"],
                           variants=["faithful"], trials=1, max_kl=0.02)
        assert output.out == out and (out / "table1.csv").exists()
        assert json.loads((out / "config.json").read_text())["changed"]["max_kl"] == 0.02
        assert status() == before
        assert out.name in set(list_runs().run)
    finally:
        shutil.rmtree(out, ignore_errors=True)


@needs_reaching
def test_ray_backend_gives_the_same_tables(model_cache, tmp_path, clean_tables):
    pytest.importorskip("ray", reason="ray is an optional extra (pip install -e '.[ray]')")
    cache, out = fresh_cache(model_cache, tmp_path / "cache"), tmp_path / "out"
    env = {k: v for k, v in run_env(cache).items() if k not in ("RAY_ADDRESS",
                                                                "DPPT_RAY_ADDRESS")}
    done = subprocess.run(dppt_command("--only", "reaching", "--no-reports", "--backend", "ray",
                                       "--jobs", "2", "--out", str(out)),
                          env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert tables(out) == clean_tables


# ------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(("args", "message"), [
    (["--profile", "huge"], r"--profile: invalid choice: 'huge' \(choose from .*'tiny'"),
    (["--only", "fig9"], r"--only: invalid choice: 'fig9' \(choose from .*'reaching'"),
    (["--backend", "dask"], r"--backend: invalid choice: 'dask' \(choose from .*'ray'"),
    (["--jobs", "0"], r"--jobs: must be a positive integer, got '0'"),
    (["--jobs", "two"], r"--jobs: must be a positive integer, got 'two'"),
])
def test_bad_arguments_fail_before_any_work(args, message, tmp_path, monkeypatch, capsys):
    from dppt.cli import main

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path / "cache"))
    with pytest.raises(SystemExit) as exit_:
        main(["reproduce", *args, "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2
    assert re.search(message, capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []  # no cache, no results, no reports


@needs_reaching
@pytest.mark.parametrize(("options", "message"), [
    ({"reaching": {"algorithms": ["ppo"]}}, r"algorithms must be among \('trpo', 'vpg'"),
    ({"reaching": {"trials": 0}}, r"trials must be > 0, got 0"),
    ({"reaching": {"trials": "3"}}, r"trials must be an int, got '3'"),
    ({"reaching": {"trails": 3}}, r"unknown parameter\(s\) \['trails'\].*allowed \[.*'trials'"),
    ({"reachin": {}}, r"stage must be one of \('behavior', 'perception', 'reaching'"),
])
def test_bad_stage_options_fail_before_any_work(options, message, tmp_path, monkeypatch):
    from dppt.reproduce import reproduce

    monkeypatch.setenv("DPPT_CACHE", str(tmp_path / "cache"))
    with pytest.raises(ValueError, match=message):
        reproduce("tiny", only=["reaching"], out=tmp_path / "out", stage_knobs=options,
                  progress=False)
    assert list(tmp_path.iterdir()) == []


def test_bad_notebook_parameters_fail_before_the_kernel_starts(tmp_path):
    from dppt.reproduce.notebooks import execute_notebook

    reports = tmp_path / "reports"
    with pytest.raises(ValueError, match=r"reaching.ipynb: trials must be an int, got 'three'"):
        execute_notebook("reaching", {"profile": "tiny", "trials": "three"}, reports)
    with pytest.raises(ValueError, match=r"reaching.ipynb: algorithms must be a str, got 1"):
        execute_notebook("reaching", {"algorithms": [1]}, reports)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['trial'\] .*'trials'"):
        execute_notebook("reaching", {"trial": 3}, reports)
    with pytest.raises(ValueError, match=r"notebook must be one of \['behavior_models'"):
        execute_notebook("fig9", {}, reports)
    assert not reports.exists()


def test_cli_names_match_the_library():
    from dppt import cli, protocols
    from dppt.reproduce import sweep

    assert cli.STAGE_NAMES == tuple(STAGES) == tuple(protocols.PROTOCOLS)
    assert set(cli.PROFILE_NAMES) == set(protocols.PROFILES)
    assert cli.BACKENDS == sweep.BACKENDS


def test_robot_tasks_assembly_and_table2_beside_the_paper(tmp_path):
    """Table II and Fig. 7 from synthetic runs (no simulation): adapter, view and index."""
    pd = pytest.importorskip("pandas")
    robot_tasks = pytest.importorskip("dppt.experiments.robot_tasks")
    from dppt.reproduce.report import write_index
    from dppt.reproduce.stages import RobotTasksStage
    from dppt.reproduce.sweep import SweepResult, Trial

    protocol = make_protocol("robot_tasks", "tiny", seeds=2, trained_in=["robot"],
                             perception_variants=["paper"], parts=["table2"])
    stage, runs = RobotTasksStage(), robot_tasks.plan(protocol)
    results = []
    for i, c in enumerate(runs):
        key = pd.DataFrame([c.key])
        curves = key.merge(pd.DataFrame({"iteration": [0, 1], "mean_reward": [0.1 * i, 0.5],
                                         "std_reward": 0.1, "policy_std": 1.0, "kl": 0.01}),
                           how="cross")
        rows = [{"distractors": d, "attempt": a, "scene_seed": a, "reward": 2.0 * (a % 2),
                 "success": bool(a % 2)} for d in ("none", "known", "unknown") for a in range(4)]
        evaluation = key.merge(pd.DataFrame(rows), how="cross")
        results.append(robot_tasks.RunResult(c, curves, evaluation, 1.0))
    trials = [Trial(stage.name, robot_tasks.run, c) for c in runs]
    output = stage.assemble(SweepResult(trials, results, [1.0] * len(runs), 0, 2.0), protocol,
                            {})
    out = tmp_path / "results" / "robot_tasks"
    stage.write(output, out)
    assert sorted(p.name for p in out.iterdir()) == sorted(stage.expected_files(output))
    table = pd.read_csv(out / "table2.csv")
    assert set(table.task) == {"grasp", "throw"} and (table.mean_reward == 1.0).all()
    index = write_index(tmp_path / "results", tmp_path / "reports").read_text()
    assert "ball throwing" in index and "1.58" in index and "0.61" in index
    assert "1.00 [1.00, 1.00]" in index  # ours, with the interval over 2 seeds
    assert '<img src="../results/robot_tasks/fig7_robot_curves.png"' in index
    # the paper agreement from the seeds of this one draw: reward 1.0 on every seed, so an
    # interval of width 0 that none of the paper's six values lies in
    assert "Table II, whole region" in index and "0 of 6" in index


# ------------------------------------------------------------------- notebooks and reports
#: tagged output cells every executed notebook must show: tag -> mime type
EXPECTED_OUTPUTS = {
    "behavior_models": {"behavior_summary": "text/html", "figures": "image/png"},
    "perception": {"perception_summary": "text/html", "fig8": "image/png",
                   "dataset": "image/png"},
    "reaching": {"table1": "text/html", "fig6": "image/png", "distance": "text/html"},
    "robot_tasks": {"table2": "text/html", "fig7": "image/png", "success": "text/html",
                    "diagnosis": "text/html"},
    "regimes": {"robot_map": "image/png", "reaching_map": "image/png",
                "reading": "text/markdown"},
    "draws": {"spread": "text/html", "layers": "text/html", "reading": "text/markdown"},
    "behavior_study": {"family": "text/markdown", "correlations": "image/png",
                       "factors": "text/html", "reading": "text/markdown"},
}


def tagged_outputs(nb, tag: str) -> list[dict]:
    cells = [c for c in nb.cells if tag in c.get("metadata", {}).get("tags", [])]
    assert len(cells) == 1, tag
    return cells[0].outputs


@needs_reaching
def test_tiny_reproduction_writes_notebooks_reports_and_index(tiny_reproduction):
    """conftest's shared tiny reproduction: every stage's notebook, report and the index."""
    import nbformat

    out, record, caught = tiny_reproduction
    skipping = any(s.missing() for s in STAGES.values())
    assert skipping == any(issubclass(w.category, RuntimeWarning)
                           and "skipping stage" in str(w.message) for w in caught)
    ran = [name for name in STAGES if name in record["stages"]]
    assert ran == [n for n in STAGES if not STAGES[n].missing()]
    assert set(record["skipped"]) == {n for n in STAGES if STAGES[n].missing()}
    reports = out / "reports"
    for name in ran:
        notebook = STAGES[name].notebook
        nb = nbformat.read(reports / f"{notebook}.ipynb", as_version=4)
        assert not [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
                    if o.output_type == "error"]
        for tag, mime in EXPECTED_OUTPUTS[notebook].items():
            shown = [o for o in tagged_outputs(nb, tag) if mime in o.get("data", {})]
            assert shown, f"{notebook}.ipynb: no {mime} output in the {tag!r} cell"
            if mime == "text/html":
                assert "<table" in shown[0]["data"][mime]
        page = (reports / f"{notebook}.html").read_text()
        assert "data:image/png;base64," in page  # figures embedded
        assert "notebook_stage(" not in page  # code hidden
    reaching_nb = nbformat.read(reports / "reaching.ipynb", as_version=4)
    table1 = tagged_outputs(reaching_nb, "table1")[0]["data"]["text/html"]
    assert "paper" in table1 and "0.57" in table1 and "-1.12" in table1  # beside the paper's

    index = (reports / "index.html").read_text()
    assert "Table I" in index and "Table II" in index and "0.57" in index
    sources = re.findall(r'<img src="([^"]+)"', index)
    figures = sorted((out / "results").glob("*/*.png"))
    assert len(sources) == len(figures) >= 4
    assert all((reports / s).resolve() in figures for s in sources)  # relative, displayable
    for link in re.findall(r'<a href="([^"]+\.html)"', index):
        assert (reports / link).exists()
    assert record["profile"] == "tiny" and record["git_commit"]
    assert json.loads((reports / "provenance.json").read_text())["stages"].keys() == set(ran)
    if STAGES["robot_tasks"].missing():
        assert "table2.csv not available" in index
    else:  # the diagnosis beside Table II, as a table
        part = index[index.index("Which layer limits Table II"):]
        assert "oracle" not in part[:50] and "TRPO on the true object position" in part
        assert part.index("<table") < part.index("Fig. 6")


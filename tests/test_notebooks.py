"""The four report notebooks: parameters derived from the protocols, stored clean, ablations.

The notebooks in ``notebooks/`` are the source of truth. Their ``parameters`` cell declares the
common parameters and every knob of the stage's protocol (``dppt.protocols``); nbstripout keeps
them in git without outputs (``.gitattributes``, the Makefile's ``nbstripout-filter``); an
unknown or ill-typed parameter fails before any work; and the ablation of the README runs.
"""

from __future__ import annotations

import ast
import dataclasses
import re
import shutil
import subprocess
import sys
import typing
from pathlib import Path

import pytest

from dppt.io import REPO_ROOT
from dppt.protocols import PROTOCOLS, knob_types
from dppt.reproduce.notebooks import COMMON_PARAMETERS, allowed_parameters, stage_of
from dppt.reproduce.runner import READING_PARAMETERS
from dppt.reproduce.stages import STAGES

nbformat = pytest.importorskip("nbformat")

NOTEBOOKS = REPO_ROOT / "notebooks"
NAMES = [s.notebook for s in STAGES.values()]
OPTIONAL_IMPORT = "from typing import Optional  # papermill's inspection reads Optional[...]"
COMMON = {"profile": ("str", "paper"), "results_dir": ("Optional[str]", None),
          "jobs": ("int", 1), "backend": ("str", "loky"), "device": ("Optional[str]", None),
          "precision": ("Optional[str]", None)}
#: tagged cells each notebook has (the outputs a reader and the HTML reports look for)
TAGS = {
    "behavior_models": ["parameters", "behavior_summary", "kl_per_dim", "figures", "provenance"],
    "perception": ["parameters", "perception_summary", "error_by_task", "fig8", "dataset",
                   "convergence", "benchmark", "provenance"],
    "reaching": ["parameters", "table1", "fig6", "fig6_all_variants", "distance", "provenance"],
    "robot_tasks": ["parameters", "table2", "fig7", "success", "diagnosis", "efficiency",
                    "provenance"],
    "regimes": ["parameters", "robot_map", "robot_curves", "reaching_map", "reading",
                "provenance"],
    "draws": ["parameters", "spread", "layers", "reading", "provenance"],
    "behavior_study": ["parameters", "family", "correlations", "factors", "reading",
                       "provenance"],
}
METADATA = {"kernelspec": {"display_name": "Python 3 (ipykernel)", "language": "python",
                           "name": "python3"},
            "language_info": {"name": "python"}}


def read(name: str):
    return nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)


def parameters_cell(nb) -> str:
    cells = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(cells) == 1
    return cells[0].source


def annotation(t) -> str:
    if typing.get_origin(t) is tuple:
        return f"list[{typing.get_args(t)[0].__name__}]"
    return t.__name__


# ------------------------------------------------------------------------------- parameters
def test_every_stage_has_its_notebook():
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == sorted(NAMES)
    assert not (REPO_ROOT / "scripts" / "make_notebooks.py").exists()  # the notebooks are it


@pytest.mark.parametrize("name", NAMES)
def test_parameters_cell_declares_the_protocol(name):
    """Exactly the allowed parameters, in order: the common ones, then every knob of the
    stage's protocol in field order, ``Optional[<field type>] = None`` with its help text."""
    source = parameters_cell(read(name))
    lines = source.splitlines()
    assert lines[0] == OPTIONAL_IMPORT
    cls = PROTOCOLS[stage_of(name)]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = knob_types(cls)
    body = ast.parse(source).body
    declared = [n for n in body if isinstance(n, ast.AnnAssign)]
    # the import, the declarations, then the reading parameters: plain assignments, which
    # the protocol's checks (declared_parameters) do not see
    assert len(declared) == len(body) - 1 - len(READING_PARAMETERS)
    reading = body[len(body) - len(READING_PARAMETERS):]
    assert [ast.unparse(n) for n in reading] == [f"{k} = False" for k in READING_PARAMETERS]
    assert lines[-1].startswith("rerun = False  # True: run the stage even if its outputs exist")
    assert tuple(n.target.id for n in declared) == allowed_parameters(name)
    assert allowed_parameters(name)[:len(COMMON_PARAMETERS)] == COMMON_PARAMETERS
    for node in declared:
        key, value = node.target.id, ast.literal_eval(node.value)
        if key in COMMON:
            assert (ast.unparse(node.annotation), value) == COMMON[key], key
            continue
        assert ast.unparse(node.annotation) == f"Optional[{annotation(hints[key])}]", key
        assert value is None, key
        line = lines[node.lineno - 1]
        assert line.endswith(f"  # {fields[key].metadata['help']} (None: the profile's value)")
    knobs = [n.target.id for n in declared if n.target.id not in COMMON]
    assert knobs == [f for f in fields if f != "profile"]


@pytest.mark.parametrize("name", NAMES)
def test_papermill_infers_the_declared_parameters(name):
    papermill = pytest.importorskip("papermill")

    inferred = papermill.inspect_notebook(str(NOTEBOOKS / f"{name}.ipynb"))
    assert tuple(inferred) == (*allowed_parameters(name), *READING_PARAMETERS)
    assert inferred["rerun"]["default"] == "False"
    assert inferred["profile"]["default"] == '"paper"'
    hints = knob_types(PROTOCOLS[stage_of(name)])
    for key in allowed_parameters(name):
        expected = COMMON[key][0] if key in COMMON else f"Optional[{annotation(hints[key])}]"
        assert inferred[key]["inferred_type_name"] == expected, key
        if key not in COMMON:
            assert inferred[key]["default"] == "None", key


@pytest.mark.parametrize("name", NAMES)
def test_notebook_body_reads_the_stage_through_notebook_stage(name):
    nb = read(name)
    setup = next(c for c in nb.cells[2:] if c.cell_type == "code")
    assert 'os.environ.setdefault("MUJOCO_GL", "egl")' in setup.source
    assert (f'stage = notebook_stage("{name}", globals())\n'
            "display(Markdown(stage.header))") in setup.source  # the banner comes first
    assert "out = stage.out" in setup.source
    tags = [t for c in nb.cells for t in c.metadata.get("tags", [])]
    assert tags == TAGS[name]
    text = "\n".join(c.source for c in nb.cells)
    assert "run_stage(" not in text and "stage.sweep" not in text
    assert not re.search(r"\bSPEC\b|\.\./shared", text)
    assert not re.search(r"\bissues?\s*#?\d", text, re.IGNORECASE)
    assert "docs/design.md" in nb.cells[0].source
    assert f"papermill notebooks/{name}.ipynb" in nb.cells[0].source  # how to ablate


# ------------------------------------------------------------------------- stored clean
def nbstripout(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nbstripout", *args], cwd=cwd,
                          capture_output=True, text=True)


def extra_keys() -> list[str]:
    """The metadata keys the Makefile tells nbstripout to strip besides its defaults."""
    text = (REPO_ROOT / "Makefile").read_text().replace("\\\n", " ")
    match = re.search(r"^NB_EXTRA_KEYS\s*:=\s*(.+)$", text, re.MULTILINE)
    assert match, "Makefile: NB_EXTRA_KEYS"
    return match.group(1).split()


def unclean(paths: list[Path]) -> list[str]:
    """The notebooks nbstripout would change (``--dry-run``), and a check that its output
    (``--textconv``) is byte for byte the files themselves when there are none."""
    keys, files = " ".join(extra_keys()), [str(p) for p in paths]
    dry = nbstripout("--dry-run", "--extra-keys", keys, *files, cwd=paths[0].parent)
    assert dry.returncode == 0, dry.stderr
    changed = sorted(Path(line.split()[-1]).name for line in dry.stdout.splitlines()
                     if line.startswith("Dry run: would have stripped"))
    if not changed:
        verify = nbstripout("--verify", "--extra-keys", keys, *files, cwd=paths[0].parent)
        assert verify.returncode == 0, verify.stdout + verify.stderr
        stripped = nbstripout("--textconv", "--extra-keys", keys, *files, cwd=paths[0].parent)
        assert stripped.returncode == 0, stripped.stderr
        assert stripped.stdout == "".join(p.read_text(encoding="utf-8") for p in paths)
    return changed


def jupyter_saved(name: str, path: Path) -> Path:
    """A committed notebook as Jupyter saves it after a run: outputs, execution counts,
    the kernel's language_info, widget state, cell execution timings, collapsed, scrolled."""
    nb = read(name)
    nb.metadata.language_info = {
        "codemirror_mode": {"name": "ipython", "version": 3}, "file_extension": ".py",
        "mimetype": "text/x-python", "name": "python", "nbconvert_exporter": "python",
        "pygments_lexer": "ipython3", "version": "3.11.9"}
    nb.metadata.widgets = {"application/vnd.jupyter.widget-state+json": {"state": {},
                                                                        "version_major": 2}}
    count = 0
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        count += 1
        cell.execution_count = count
        cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="hello\n"),
                        nbformat.v4.new_output("execute_result", data={"text/plain": "42"},
                                               execution_count=count)]
        cell.metadata.execution = {"iopub.execute_input": "2025-01-01T00:00:00.000Z",
                                   "shell.execute_reply": "2025-01-01T00:00:01.000Z"}
        cell.metadata.collapsed = False
        cell.metadata.scrolled = True
    nbformat.write(nb, path)
    return path


def test_committed_notebooks_are_clean():
    pytest.importorskip("nbstripout")
    for name in NAMES:
        nb = read(name)
        nbformat.validate(nb)
        assert nb.metadata == METADATA, name
        assert [c.id for c in nb.cells] == [str(i) for i in range(len(nb.cells))], name
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(not c.outputs and c.execution_count is None for c in code), name
    assert unclean([NOTEBOOKS / f"{name}.ipynb" for name in NAMES]) == []


def test_a_notebook_saved_by_jupyter_is_stripped_to_the_committed_form(tmp_path):
    pytest.importorskip("nbstripout")
    paths = [jupyter_saved(name, tmp_path / f"{name}.ipynb") for name in NAMES]
    assert unclean(paths) == sorted(p.name for p in paths)
    done = nbstripout("--extra-keys", " ".join(extra_keys()), *map(str, paths), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert unclean(paths) == []
    for name, path in zip(NAMES, paths, strict=True):
        assert path.read_bytes() == (NOTEBOOKS / f"{name}.ipynb").read_bytes(), name


def test_git_filter_commits_the_clean_form(tmp_path):
    """The Makefile's nbstripout-filter registers the filter (twice: idempotent), and
    ``git add`` of a notebook saved by Jupyter stages exactly the committed file."""
    pytest.importorskip("nbstripout")
    if not (shutil.which("git") and shutil.which("make")):
        pytest.skip("needs git and make")
    repo = tmp_path / "clone"
    (repo / "notebooks").mkdir(parents=True)
    shutil.copy(REPO_ROOT / ".gitattributes", repo / ".gitattributes")
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    make = ["make", "--no-print-directory", "-f", str(REPO_ROOT / "Makefile"), "-C", str(repo),
            f"BIN={Path(sys.executable).parent}", "nbstripout-filter"]
    for _ in range(2):
        subprocess.run(make, check=True, capture_output=True)
        assert (repo / ".gitattributes").read_bytes() == \
            (REPO_ROOT / ".gitattributes").read_bytes()
    config = subprocess.run(["git", "config", "--get-regexp", "filter.nbstripout|diff.ipynb"],
                            cwd=repo, capture_output=True, text=True, check=True).stdout
    assert "filter.nbstripout.clean" in config and "diff.ipynb.textconv" in config
    assert " ".join(extra_keys()) in config
    jupyter_saved("reaching", repo / "notebooks" / "reaching.ipynb")
    subprocess.run(["git", "add", "notebooks/reaching.ipynb"], cwd=repo, check=True)
    staged = subprocess.run(["git", "show", ":notebooks/reaching.ipynb"], cwd=repo,
                            capture_output=True, check=True).stdout
    assert staged == (NOTEBOOKS / "reaching.ipynb").read_bytes()
    (tmp_path / "plain").mkdir()  # outside a git checkout the target does nothing
    subprocess.run([*make[:5], str(tmp_path / "plain"), *make[6:]], check=True,
                   capture_output=True)
    assert list((tmp_path / "plain").iterdir()) == []


# ------------------------------------------------------------------ parameters fail fast
BAD = [({"max_klx": 0.05}, r"unknown parameter\(s\) \['max_klx'\].*allowed \[.*'max_kl'"),
       ({"max_kl": "big"}, r"max_kl must be .*'big'"),
       ({"max_kl": float("inf")}, r"max_kl must be a finite number > 0, got inf")]


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan")])
@pytest.mark.parametrize(("name", "knob"), [("reaching", "init_std"),
                                            ("regimes", "max_kls")])
def test_non_finite_parameters_are_one_line_errors_before_a_kernel(name, knob, value):
    from dppt.reproduce.notebooks import check_parameters

    with pytest.raises(ValueError) as err:
        check_parameters(name, {"profile": "tiny", knob: [value] if knob == "max_kls"
                                else value})
    assert str(err.value) == (f"notebook {name}.ipynb: {knob} must be a finite number > 0, "
                              f"got {value!r}")


@pytest.mark.parametrize("values, message", BAD)
def test_check_parameters_rejects_before_a_kernel(values, message):
    from dppt.reproduce.notebooks import check_parameters

    with pytest.raises(ValueError, match=message):
        check_parameters("reaching", {"profile": "tiny", **values})


def execute(name: str, output: Path, parameters: dict, cwd: Path):
    import papermill

    from dppt.reproduce.notebooks import kernel_name

    papermill.execute_notebook(NOTEBOOKS / f"{name}.ipynb", output, parameters=parameters,
                               kernel_name=kernel_name(), cwd=str(cwd), progress_bar=False)
    return nbformat.read(output, as_version=4)


@pytest.mark.parametrize("values, message", BAD)
def test_notebook_rejects_a_bad_parameter_before_any_work(values, message, tmp_path,
                                                          monkeypatch):
    """Run by hand with papermill (no static check), the setup cell stops on the name papermill
    injected that the notebook does not declare, or on the ill-typed value: nothing ran."""
    papermill = pytest.importorskip("papermill")

    cache, results = tmp_path / "cache", tmp_path / "results"
    monkeypatch.setenv("DPPT_CACHE", str(cache))
    with pytest.raises(papermill.PapermillExecutionError, match=message):
        execute("reaching", tmp_path / "out.ipynb",
                {"profile": "tiny", "results_dir": str(results), **values}, tmp_path)
    assert not (cache / "trials").exists()
    assert not results.exists()


# -------------------------------------------------------------------------------- ablation
def test_readme_ablation_changes_table1(tmp_path, monkeypatch, model_cache):
    """The README's ablation at the tiny profile: TRPO (faithful) with max_kl = 0.05 against
    the default step size, each into its own results_dir, one cache (the session's tiny VAE,
    copied: the kernels run trials, they train no model)."""
    pytest.importorskip("papermill")
    pytest.importorskip("dppt.experiments.reaching")
    import pandas as pd

    monkeypatch.setenv("DPPT_CACHE", str(shutil.copytree(model_cache, tmp_path / "cache")))
    common = {"profile": "tiny", "algorithms": ["trpo"], "variants": ["faithful"]}
    tables, shown = {}, {}
    for label, knobs in (("ablation", {"max_kl": 0.05}), ("default", {})):
        results = tmp_path / label
        nb = execute("reaching", tmp_path / f"{label}.ipynb",
                     {**common, **knobs, "results_dir": str(results)}, tmp_path)
        assert not [o for c in nb.cells for o in c.get("outputs", [])
                    if o.output_type == "error"]
        table1 = [o for c in nb.cells if "table1" in c.metadata.get("tags", [])
                  for o in c.outputs if "text/html" in o.get("data", {})]
        assert table1 and "<table" in table1[0]["data"]["text/html"]
        shown_md = [o["data"]["text/markdown"] for c in nb.cells for o in
                    c.get("outputs", []) if "text/markdown" in o.get("data", {})]
        banner, shown[label] = shown_md[0].rsplit("\n\n", 1)  # one display: the header
        assert banner.startswith("**Run now**") and str(results) in banner  # missing: run
        assert shown[label].startswith("Profile **tiny**")
        assert str(results) in shown[label]  # read back from where it was written
        tables[label] = pd.read_csv(results / "table1.csv")
        assert set(tables[label].algorithm) == {"trpo"}
        assert set(tables[label].variant) == {"faithful"}
    assert "`max_kl = 0.05`" in shown["ablation"] and "max_kl" not in shown["default"]
    # as ``dppt reproduce`` calls it: results_dir holds this protocol's outputs, so they are
    # read, not run or written again
    written = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "ablation").iterdir()}
    nb = execute("reaching", tmp_path / "again.ipynb",
                 {**common, "max_kl": 0.05, "results_dir": str(tmp_path / "ablation")}, tmp_path)
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "ablation").iterdir()} == written
    assert [c for c in nb.cells if "table1" in c.metadata.get("tags", [])][0].outputs
    setup = next(c for c in nb.cells if "notebook_stage(" in c.source)
    banner = setup.outputs[0]["data"]["text/markdown"]
    assert banner.startswith("**Read, not recomputed**") and "the same trial keys" in banner
    assert not tables["ablation"].equals(tables["default"])
    assert (tables["ablation"].mean_reward != tables["default"].mean_reward).any()

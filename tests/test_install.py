"""dppt used as a library: installed outside a checkout, from a researcher's own code.

The package is installed non-editable from a copy of this checkout into a temporary folder
(``pip install --no-deps --target``, reusing this environment's dependencies: seconds, offline),
and every example of ``docs/api.md`` runs against that copy, each in a fresh interpreter, from
an empty working directory, with a fake home so the user's cache directory is a temporary one.
Nothing may be written inside the installed package, the cache must land in the user cache
directory (or ``$DPPT_CACHE``), and a script that renders and exits prints nothing on stderr,
with or without ``close()``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

from dppt.io import REPO_ROOT, in_checkout, workspace_root

API_DOC = REPO_ROOT / "docs" / "api.md"
#: what a source install needs: the package and the files pyproject.toml names
SOURCES = ("dppt", "pyproject.toml", "README.md")
#: the entry points docs/api.md must show, each in at least one example
ENTRY_POINTS = ("make_task", "make_scenes", "observe", "execute", "with make_task", "Episodes",
                "train_policy", "make_algorithm", "LinearBandit", "load_behavior", "decode",
                "load_perception", "DeepPredictivePolicy", "evaluate(", "make_protocol",
                "run_stage", "out=", "cache_dir")


def python_blocks(text: str) -> list[tuple[str, str]]:
    """``(section heading, code)`` of every ```` ```python ```` block of a markdown text."""
    blocks, heading = [], "top"
    for match in re.finditer(r"^(#+ [^\n]*)$|^```python\n(.*?)^```$", text, re.M | re.S):
        if match.group(1):
            heading = match.group(1).lstrip("# ").strip()
        else:
            blocks.append((heading, match.group(2)))
    return blocks


BLOCKS = python_blocks(API_DOC.read_text())


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:40]


@dataclass
class Installed:
    """A non-editable copy of dppt in ``target`` and a fake home for its users."""

    target: Path
    home: Path

    @property
    def cache(self) -> Path:
        return self.home / ".cache" / "dppt"

    def env(self, **extra: str) -> dict[str, str]:
        """A new user's environment: this interpreter's dependencies, the installed copy
        first on the path, no ``DPPT_CACHE``, a fake home, no bytecode written."""
        env = {k: v for k, v in os.environ.items()
               if k not in ("DPPT_CACHE", "XDG_CACHE_HOME", "PYTHONPATH")}
        env.update(PYTHONPATH=str(self.target), HOME=str(self.home), MUJOCO_GL="egl",
                   PYTHONDONTWRITEBYTECODE="1", PYTHONNOUSERSITE="1", MPLBACKEND="Agg")
        env.update(extra)
        return env

    def run(self, code: str, cwd: Path, **extra: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=self.env(**extra),
                              capture_output=True, text=True, timeout=300)


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``root`` with its size and modification time."""
    return {p.relative_to(root).as_posix(): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in root.rglob("*") if p.is_file() or p.is_symlink()}


def changes(before: dict, after: dict) -> list[str]:
    return sorted([f"new {k}" for k in after.keys() - before.keys()]
                  + [f"removed {k}" for k in before.keys() - after.keys()]
                  + [f"changed {k}" for k in before.keys() & after.keys()
                     if before[k] != after[k]])


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    """``pip install`` (not editable) of a copy of the checkout into a temporary folder.

    The copy keeps the build (``build/``, ``*.egg-info``) out of the checkout.
    """
    root = tmp_path_factory.mktemp("install")
    source, target, home = root / "source", root / "site-packages", root / "home"
    source.mkdir()
    home.mkdir()
    for name in SOURCES:
        if (REPO_ROOT / name).is_dir():
            shutil.copytree(REPO_ROOT / name, source / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy(REPO_ROOT / name, source / name)
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--no-index", "--no-cache-dir", "--disable-pip-version-check", "--target", str(target),
         str(source)], capture_output=True, text=True, timeout=300,
        env={**os.environ, "PIP_NO_INPUT": "1"})
    assert done.returncode == 0, done.stdout + done.stderr
    assert (target / "dppt" / "sim" / "assets" / "pr2_scene.xml").is_file()  # package data
    assert (target / "dppt" / "reproduce" / "templates" / "index.html.j2").is_file()
    return Installed(target, home)


# ------------------------------------------------------------------------- where files go
def test_a_checkout_keeps_its_folders():
    """In this checkout (or an editable install of it) outputs stay in the repository."""
    from dppt.protocols import make_protocol
    from dppt.reproduce.runs import default_out, runs_dir

    assert in_checkout()
    assert workspace_root() == REPO_ROOT
    assert runs_dir() == REPO_ROOT / "runs"
    assert default_out("behavior", make_protocol("behavior", "paper")) == \
        REPO_ROOT / "results" / "behavior"


OUTSIDE = """
import json, os, sys
from pathlib import Path
import dppt, dppt.io
from dppt.protocols import make_protocol
from dppt.reproduce.runs import default_out, list_runs, runs_dir
record = {"file": dppt.__file__, "in_checkout": dppt.io.in_checkout(),
          "cache": str(dppt.io.cache_dir()), "workspace": str(dppt.io.workspace_root()),
          "reference_out": str(default_out("behavior", make_protocol("behavior", "paper"))),
          "tiny_out": str(default_out("behavior", make_protocol("behavior", "tiny"))),
          "runs": str(runs_dir()), "commit": dppt.io.git_commit(), "listed": len(list_runs())}
errors = {}
from dppt.reproduce.runner import validate
from dppt.reproduce.readme import update_readme
for name, call in (("reproduce_reports", lambda: validate("tiny", reports=True)),
                   ("update_readme", update_readme)):
    try:
        call()
    except ValueError as err:
        errors[name] = str(err)
validate("tiny", reports=False)  # the stages alone need no checkout
record["errors"] = errors
print(json.dumps(record))
"""


def test_installed_copy_uses_the_user_cache_and_the_working_directory(installed, tmp_path):
    import json

    done = installed.run(OUTSIDE, tmp_path)
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)
    assert Path(record["file"]).is_relative_to(installed.target), record["file"]  # not the clone
    assert record["in_checkout"] is False
    assert Path(record["cache"]) == installed.cache
    assert Path(record["workspace"]) == tmp_path
    assert Path(record["reference_out"]) == tmp_path / "results" / "behavior"
    assert Path(record["tiny_out"]).parent == tmp_path / "runs" / "behavior"
    assert Path(record["runs"]) == tmp_path / "runs" and record["listed"] == 0
    assert record["commit"].startswith("dppt==")  # not the commit of a repository around it
    assert "notebooks" in record["errors"]["reproduce_reports"]
    assert "README" in record["errors"]["update_readme"]
    assert done.stderr == ""


def test_installed_cache_follows_xdg_and_dppt_cache(installed, tmp_path):
    code = "import dppt.io; print(dppt.io.cache_dir())"
    xdg = installed.run(code, tmp_path, XDG_CACHE_HOME=str(tmp_path / "xdg"))
    assert Path(xdg.stdout.strip()) == tmp_path / "xdg" / "dppt", xdg.stderr
    relative = installed.run(code, tmp_path, XDG_CACHE_HOME="relative/ignored")
    assert Path(relative.stdout.strip()) == installed.cache, relative.stderr
    chosen = installed.run(code, tmp_path, DPPT_CACHE=str(tmp_path / "mine"),
                           XDG_CACHE_HOME=str(tmp_path / "xdg"))
    assert Path(chosen.stdout.strip()) == tmp_path / "mine", chosen.stderr


# ------------------------------------------------------------------------ docs/api.md
def test_api_doc_shows_every_entry_point():
    code = "\n".join(block for _, block in BLOCKS)
    missing = [name for name in ENTRY_POINTS if name not in code]
    assert not missing, f"docs/api.md has no example using {missing}"
    assert len(BLOCKS) >= 8


@pytest.mark.parametrize("heading,code", BLOCKS,
                         ids=[f"{i}-{slug(h)}" for i, (h, _) in enumerate(BLOCKS)])
def test_api_example_runs_against_the_installed_copy(installed, tmp_path, heading, code):
    """Each example runs in a fresh interpreter from an empty folder; it prints nothing on
    stderr (no warning, no error at exit) and writes nothing inside the installed package.

    The examples share the fake user cache, so models trained by one are loaded by the next
    (in the file's order; any one alone trains what it needs)."""
    before = snapshot(installed.target)
    done = installed.run(code, tmp_path)
    assert done.returncode == 0, f"{heading}:\n{done.stdout}\n{done.stderr}"
    assert done.stderr == "", f"{heading}: stderr:\n{done.stderr}"
    written = changes(before, snapshot(installed.target))
    assert not written, f"{heading} wrote inside the installed package: {written}"
    if "load_behavior" in code:
        assert list((installed.cache / "behavior").glob("vae-grasp-*.pt")), \
            f"no behaviour checkpoint in the user cache {installed.cache}"
    if "load_perception" in code:
        assert list((installed.cache / "perception").glob("sae-paper-*.pt"))
    if "run_stage" in code:
        assert (tmp_path / "my-perception-run" / "provenance.json").is_file()
        assert list((installed.cache / "trials" / "perception").glob("*.pkl"))


# ------------------------------------------------------------------------ lifecycle
LIFECYCLE = {
    "close": "t = make_task('grasp', 'robot'); t.observe(t.make_scenes([0])[0]); t.close()",
    "no-close": "t = make_task('grasp', 'robot'); t.observe(t.make_scenes([0])[0])",
    "with": "with make_task('grasp', 'robot') as t:\n    t.observe(t.make_scenes([0])[0])",
    "no-close-all-resources": textwrap.dedent("""
        t = make_task('grasp', 'robot', nthread=2)
        s = t.make_scenes([0, 1])
        t.observe(s[0]); t.render(s[1], segmentation=True)
        t.execute(np.zeros((2, 20, 7)), s)
        kept = [t, make_task('throw', 'sim')]
        kept[1].observe(kept[1].make_scene(3))"""),
}


@pytest.mark.parametrize("case", LIFECYCLE)
def test_a_script_that_renders_exits_silently(tmp_path, case):
    """No ``eglGetCurrentContext`` error (or anything else) on stderr at interpreter exit,
    whether the script closes its task, uses ``with`` or forgets both."""
    code = "import numpy as np\nimport dppt\nfrom dppt.sim.tasks import make_task\n" \
        + LIFECYCLE[case]
    env = {**os.environ, "MUJOCO_GL": "egl", "DPPT_CACHE": str(tmp_path / "cache"),
           "PYTHONDONTWRITEBYTECODE": "1"}
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr == "", done.stderr


def test_open_resources_are_tracked_and_closed_at_exit():
    """A task's renderer and thread pool are in the exit hook's registry while open, and out of
    it once closed; ``close_all`` closes whatever is left (and may run twice)."""
    import numpy as np

    from dppt.sim import lifecycle
    from dppt.sim.tasks import make_task

    with make_task("reach", "sim", nthread=2) as task:
        task.observe(task.make_scene(0))
        task.execute(np.zeros((1, 20, 7)), task.make_scenes([0]))
        camera, executor = task._camera, task._executor
        assert {id(camera), id(executor)} <= {id(r) for r in lifecycle.live()}
    assert not {id(camera), id(executor)} & {id(r) for r in lifecycle.live()}
    assert task._camera is None and task._executor is None

    left = make_task("reach", "sim")
    left.observe(left.make_scene(1))
    lifecycle.close_all()
    assert left._camera._renderer is None and not lifecycle.live()
    lifecycle.close_all()
    left.observe(left.make_scene(1))  # still usable: a new renderer, tracked again
    assert left._camera in lifecycle.live()
    left.close()

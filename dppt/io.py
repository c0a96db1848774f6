"""Small I/O helpers shared by every stage: atomic writes, config hashing, cache and provenance.

Every result file is written atomically (temp file + ``os.replace``) so an interrupted run never
leaves a half-written table (design.md §10). Trained artefacts live in a cache outside git, keyed
by a hash of their config, data and code (docs/design.md §9).

Where files go depends on whether this copy of ``dppt`` runs from a checkout of its repository
(:func:`in_checkout`) or was installed (``pip install``) into a researcher's own environment.
In a checkout the cache is ``<repo>/.cache`` and outputs go under the repository
(:func:`workspace_root`); installed, the cache is the user's cache directory
(``$XDG_CACHE_HOME/dppt`` or ``~/.cache/dppt``) and outputs go under the current working
directory, so nothing is ever written inside the installed package. ``$DPPT_CACHE`` overrides
the cache in both cases.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import pickle
import platform
import subprocess
import tempfile
import tomllib
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

#: the folder that holds the ``dppt`` package: the repository in a checkout (or an editable
#: install of one), ``site-packages`` (or a ``--target`` folder) when installed
REPO_ROOT = Path(__file__).resolve().parent.parent


#: what reading a truncated or corrupt cache file (npz, torch, pickle, json) raises
CORRUPT_FILE_ERRORS = (OSError, EOFError, ValueError, KeyError, RuntimeError, zipfile.BadZipFile,
                       pickle.UnpicklingError, json.JSONDecodeError)


def discard_corrupt(path: str | Path, error: BaseException, *others: str | Path) -> None:
    """Warn that a cache file is unreadable (naming it) and delete it (and ``others``) so the
    caller rebuilds it, as a truncated trial file is re-run."""
    warnings.warn(f"corrupt or truncated cache file {path} ({type(error).__name__}: {error}); "
                  "deleting it and rebuilding", RuntimeWarning, stacklevel=3)
    for p in (path, *others):
        Path(p).unlink(missing_ok=True)


@functools.cache
def in_checkout() -> bool:
    """Whether this ``dppt`` runs from a checkout of its repository (or an editable install).

    True when the folder above the package holds a ``pyproject.toml`` that names the project
    ``dppt``: a clone or an unpacked source archive, with or without ``.git``. An installed copy
    sits in ``site-packages`` (or a ``pip install --target`` folder), which has none.
    """
    try:
        project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text()).get("project", {})
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False
    return project.get("name") == "dppt"


def workspace_root() -> Path:
    """Where outputs go by default: the repository in a checkout, else the working directory.

    In a checkout the committed ``results/`` and ``reports/`` and the git-ignored ``runs/`` are
    the repository's (the reproduction writes them); an installed ``dppt`` writes ``results/``,
    ``runs/`` and ``reports/`` under the current working directory instead, never inside the
    installed package. ``out`` arguments (``--out``) override both.
    """
    return REPO_ROOT if in_checkout() else Path.cwd()


def user_cache_dir() -> Path:
    """The user's cache directory for ``dppt`` (XDG): ``$XDG_CACHE_HOME/dppt`` or
    ``~/.cache/dppt``. A relative ``$XDG_CACHE_HOME`` is ignored, as the XDG rule says."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "dppt"


def cache_dir() -> Path:
    """Where checkpoints, datasets and finished trials are cached (created if missing).

    ``$DPPT_CACHE`` if set; else ``<repo>/.cache`` in a checkout (git-ignored) and the user's
    cache directory (:func:`user_cache_dir`) for an installed ``dppt``, so a read-only or
    shared environment still works and nothing is written inside the installed package.
    """
    if os.environ.get("DPPT_CACHE"):
        path = Path(os.environ["DPPT_CACHE"])
    else:
        path = REPO_ROOT / ".cache" if in_checkout() else user_cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    return path


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {k: _jsonable(v) for k, v in dataclasses.asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def config_hash(*parts: Any, length: int = 16) -> str:
    """A stable hex digest of dataclasses / dicts / arrays, used as a cache key."""
    h = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            h.update(np.ascontiguousarray(part).tobytes())
        else:
            h.update(json.dumps(_jsonable(part), sort_keys=True).encode())
    return h.hexdigest()[:length]


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` then atomically move the temp file to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; results are ordinary files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json(path: str | Path, obj: Any) -> Path:
    """Atomically write ``obj`` as indented JSON."""
    text = json.dumps(_jsonable(obj), indent=2, sort_keys=False) + "\n"
    return atomic_write(path, lambda p: p.write_text(text))


def write_csv(path: str | Path, frame: Any) -> Path:
    """Atomically write a pandas DataFrame as CSV (no index, fixed float format)."""
    return atomic_write(path, lambda p: frame.to_csv(p, index=False, float_format="%.6g"))


def git_commit() -> str:
    """The current git commit (with ``+dirty`` if tracked code has changes), or ``unknown``.

    Changes under ``results/`` and ``reports/`` and to the README's tables do not count: a
    reproduction rewrites them itself, and its last records would otherwise call their own
    commit dirty. An installed ``dppt`` (not a checkout) gives ``dppt==<version>``: git is not
    asked, since the folder around ``site-packages`` may be the user's own repository.
    """
    if not in_checkout():
        from dppt import __version__

        return f"dppt=={__version__}"
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":(exclude)results", ":(exclude)reports",
                                ":(exclude)README.md"],
                               cwd=REPO_ROOT, capture_output=True, text=True).stdout.strip()
        return sha + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine() -> dict[str, Any]:
    """A short description of this machine for provenance records."""
    return {"platform": platform.platform(), "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count()}


def library_versions() -> dict[str, str]:
    """Versions of the libraries a result depends on (optional peers only when installed)."""
    import importlib
    import importlib.util

    import mujoco
    import torch

    versions = {"torch": torch.__version__, "mujoco": mujoco.__version__}
    for name in ("sb3_contrib", "stable_baselines3", "gymnasium"):
        if importlib.util.find_spec(name) is not None:
            versions[name] = getattr(importlib.import_module(name), "__version__", "?")
    return versions


#: library progress bars inside trials: on only for in-process runs (``dppt.reproduce`` sets it)
_PROGRESS = {"enabled": False}


def progress_enabled() -> bool:
    """Whether code running inside a trial should show its own progress bars."""
    return _PROGRESS["enabled"]


def set_progress(enabled: bool) -> None:
    _PROGRESS["enabled"] = bool(enabled)


def bundle_files(fn: Callable[..., Any], **kwargs: Any) -> dict[str, Any]:
    """Run ``fn(**kwargs, out=tmp)``; return its record and the bytes of every file it wrote.

    A trial that draws figures returns them this way, so a finished trial holds its whole
    output and only the stage's assembly writes into the results folder.
    """
    with tempfile.TemporaryDirectory(prefix="dppt-trial-") as tmp:
        record = fn(**kwargs, out=Path(tmp))
        files = {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir()) if p.is_file()}
    return {"record": record, "files": files}

"""Small I/O helpers shared by every stage: atomic writes, digests, cache, workspace, provenance.

- Every file is written atomically (:func:`atomic_write`: temp file + ``os.replace``), so an
  interrupted run never leaves a half-written file (docs/design.md §10). A write that fails for
  lack of space or permission raises :class:`StorageError` naming the folder;
  :func:`remove_stale_temporaries` deletes the temp files of killed writes.
- Every cached artefact is written by :func:`write_artefact` with its SHA-256 beside it
  (``<file>.sha256``) and read through :func:`verify_digest` or :func:`read_verified`, which
  raise :class:`CorruptArtefact` naming the file on a mismatch (``$DPPT_VERIFY=0`` skips the
  check). docs/design.md §9, *Cache, checkpoints*.
- Where files go (docs/design.md §9, *Where outputs go*): :func:`workspace_root` (the repository
  in a checkout, :func:`in_checkout`; else the working directory) and :func:`cache_dir`
  (``$DPPT_CACHE``, else ``<repo>/.cache`` or the user's XDG cache directory).
- Keys and provenance: :func:`config_hash`, :func:`git_commit`, :func:`machine`,
  :func:`cpu_model`, :func:`library_versions`.
"""

from __future__ import annotations

import dataclasses
import errno
import functools
import hashlib
import json
import os
import pickle
import platform
import re
import subprocess
import tempfile
import time
import tomllib
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

try:
    import fcntl
except ImportError:  # not POSIX: stale temp files are recognised by age instead
    fcntl = None  # type: ignore[assignment]

#: the folder that holds the ``dppt`` package: the repository in a checkout (or an editable
#: install of one), ``site-packages`` (or a ``--target`` folder) when installed
REPO_ROOT = Path(__file__).resolve().parent.parent


#: what reading a truncated or corrupt cache file (npz, torch, pickle, json) raises
CORRUPT_FILE_ERRORS = (OSError, EOFError, ValueError, KeyError, RuntimeError, zipfile.BadZipFile,
                       pickle.UnpicklingError, json.JSONDecodeError)


def discard_corrupt(path: str | Path, error: BaseException, *others: str | Path) -> None:
    """Warn that a cache file is unreadable (naming it) and delete it (and ``others``, and
    their digests) so the caller rebuilds it, as a truncated trial file is re-run."""
    warnings.warn(f"corrupt or truncated cache file {path} ({type(error).__name__}: {error}); "
                  "deleting it and rebuilding", RuntimeWarning, stacklevel=3)
    for p in (path, *others):
        Path(p).unlink(missing_ok=True)
        digest_path(p).unlink(missing_ok=True)


# ------------------------------------------------------------------------------ storage errors
#: what an errno of a failed write means, in words (the errors a full or locked disk gives)
STORAGE_ERRNOS = {errno.ENOSPC: "no space left on device", errno.EDQUOT: "disk quota exceeded",
                  errno.EACCES: "permission denied", errno.EPERM: "operation not permitted",
                  errno.EROFS: "read-only file system",
                  errno.ENOTDIR: "a component of the path is not a directory",
                  errno.EEXIST: "a file of that name exists (not a directory)"}


class StorageError(OSError):
    """A folder ``dppt`` must write to cannot be written: full, read-only, not permitted, or
    not a directory. ``str()`` is one line naming the folder and the errno's meaning; ``errno``
    is the errno and ``filename`` the folder. The command line prints it without a traceback.
    """

    def __str__(self) -> str:
        return str(self.strerror)


def storage_error(err: OSError, folder: str | Path, role: str = "") -> OSError:
    """``err`` as a :class:`StorageError` naming ``folder`` (and its ``role``, e.g. "the
    cache") when its errno is one of :data:`STORAGE_ERRNOS`; otherwise ``err`` unchanged."""
    if isinstance(err, StorageError) or err.errno not in STORAGE_ERRNOS:
        return err
    name = errno.errorcode.get(err.errno, str(err.errno))
    where = f"{folder}" + (f" ({role})" if role else "")
    return StorageError(err.errno, f"cannot write in {where}: {STORAGE_ERRNOS[err.errno]} "
                                   f"({name})", str(folder))


def _reraise(err: OSError, folder: str | Path, role: str = "") -> None:
    """Raise ``err``, as a :class:`StorageError` if it is one (:func:`storage_error`)."""
    new = storage_error(err, folder, role)
    if new is err:
        raise err
    raise new from err


def ensure_writable(folder: str | Path, role: str = "") -> Path:
    """Create ``folder`` (and its parents) and check a file can be written in it (a probe file,
    written and deleted). Returns the folder; raises :class:`StorageError` naming it (and its
    ``role``) if it cannot be created or written."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".dppt-probe-")
        try:
            os.write(fd, b"probe")
        finally:
            os.close(fd)
            os.unlink(probe)
    except FileExistsError as err:  # a regular file where the folder should be
        raise StorageError(errno.ENOTDIR, f"cannot write in {folder}"
                           + (f" ({role})" if role else "") + ": it is a file, not a directory",
                           str(folder)) from err
    except OSError as err:
        _reraise(err, folder, role)
    return folder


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


def cache_location() -> Path:
    """Where the cache is (:func:`cache_dir`), without creating it."""
    if os.environ.get("DPPT_CACHE"):
        return Path(os.environ["DPPT_CACHE"])
    return REPO_ROOT / ".cache" if in_checkout() else user_cache_dir()


def cache_dir() -> Path:
    """Where checkpoints, datasets and finished trials are cached (created if missing).

    ``$DPPT_CACHE`` if set; else ``<repo>/.cache`` in a checkout (git-ignored) and the user's
    cache directory (:func:`user_cache_dir`) for an installed ``dppt``, so a read-only or
    shared environment still works and nothing is written inside the installed package.
    Raises :class:`StorageError` naming it when it cannot be created.
    """
    path = cache_location()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError as err:
        raise StorageError(errno.ENOTDIR, f"cannot write in {path} (the cache, $DPPT_CACHE): "
                           "it is a file, not a directory", str(path)) from err
    except OSError as err:
        _reraise(err, path, "the cache, $DPPT_CACHE")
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


# ----------------------------------------------------------------------------- atomic writes
#: a temp file of :func:`atomic_write`: ``.<name>.<8 random characters><suffix of name>``
TEMP_PATTERN = re.compile(r"^\.(?P<name>.+)\.[a-z0-9_]{8}(?P<suffix>\.[^.]*)?$")


def _locked_temp(path: Path) -> tuple[int, str]:
    """A new temp file beside ``path``, open and ``flock``-ed while it is written (a killed
    writer's lock goes with it: :func:`remove_stale_temporaries` may then delete the file)."""
    while True:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
        if fcntl is None:
            return fd, tmp
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:  # a file system without locks: the file stays unlocked
            return fd, tmp
        try:  # a cleaner may have deleted it between mkstemp and flock: then take another
            if os.stat(tmp).st_ino == os.fstat(fd).st_ino:
                return fd, tmp
        except FileNotFoundError:
            pass
        os.close(fd)


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` then atomically move the temp file to ``path``.

    The temp file (``.<name>.<random><suffix>`` beside ``path``) is deleted on any exception.
    A write that fails for lack of space or permission raises :class:`StorageError` naming
    the folder.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = _locked_temp(path)
    except OSError as err:
        _reraise(err, path.parent)
    try:
        write(Path(tmp))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; results are ordinary files
        os.replace(tmp, path)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        _reraise(err, path.parent)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        os.close(fd)  # releases the lock
    return path


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Delete the temp files of :func:`atomic_write` in ``folder`` whose writer is gone
    (killed mid-write: its ``flock`` was released); files still being written are kept.
    Returns the deleted paths (none if ``folder`` does not exist)."""
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return removed
    for tmp in entries:
        match = TEMP_PATTERN.match(tmp.name)
        if not match or (match["suffix"] or "") != Path(match["name"]).suffix:
            continue
        try:
            fd = os.open(tmp, os.O_RDONLY)
        except OSError:  # gone already, or not readable
            continue
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # held by a live writer: skip
            elif time.time() - os.fstat(fd).st_mtime < 600:
                continue
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
        except OSError:  # BlockingIOError: held by a live writer; or no locks, or not ours
            pass
        finally:
            os.close(fd)
    return removed


# --------------------------------------------------------------------------------- checksums
#: the content digest of cached artefacts and stage outputs
DIGEST = "sha256"


class CorruptArtefact(ValueError):
    """A file whose content does not match its recorded digest (or has none): ``path`` names
    it. A cache reader deletes it and rebuilds (:func:`discard_corrupt`); an output reader
    refuses it."""

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = Path(path), reason

    def __reduce__(self) -> tuple[type, tuple[Path, str]]:  # raised in a worker, re-raised here
        return type(self), (self.path, self.reason)


def verification_enabled() -> bool:
    """Whether digests are checked on load: yes unless ``$DPPT_VERIFY`` is ``0`` (or ``false``,
    ``no``, ``off``), the switch that measures their cost. Digests are always written."""
    return os.environ.get("DPPT_VERIFY", "1").strip().lower() not in ("0", "false", "no", "off")


def digest_path(path: str | Path) -> Path:
    """Where the digest of ``path`` is kept: ``<path>.sha256`` beside it."""
    path = Path(path)
    return path.with_name(f"{path.name}.{DIGEST}")


def file_digest(path: str | Path) -> str:
    """The hex SHA-256 of a file's content (read in chunks, constant memory)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, DIGEST).hexdigest()


def bytes_digest(data: bytes) -> str:
    """The hex SHA-256 of ``data``."""
    return hashlib.new(DIGEST, data).hexdigest()


def stored_digest(path: str | Path) -> str | None:
    """The digest recorded for ``path`` (from its ``.sha256`` file, not recomputed), or None."""
    try:
        return digest_path(path).read_text().split()[0]
    except (OSError, IndexError, UnicodeDecodeError):
        return None


def write_artefact(path: str | Path, data: bytes | Callable[[Path], None]) -> str:
    """Write a cached artefact and its digest; return the digest.

    ``data`` is the file's bytes, or a writer ``write(tmp_path)`` as for :func:`atomic_write`.
    The digest (``<path>.sha256``: ``<hex>  <name>``, ``sha256sum``'s format) is written
    first, then the file, each atomically: a new artefact appears only once its digest is in
    place, and an interrupted overwrite leaves a pair that fails :func:`verify_digest` (so it is
    rebuilt), never a file that passes with other content. Raises :class:`StorageError` when
    the folder cannot be written.
    """
    path = Path(path)
    if isinstance(data, bytes | bytearray | memoryview):
        digest = bytes_digest(bytes(data))
        atomic_write(digest_path(path), lambda p: p.write_text(f"{digest}  {path.name}\n"))
        try:
            atomic_write(path, lambda p: p.write_bytes(data))
        except BaseException:  # no digest without its file (an old file is then rebuilt)
            digest_path(path).unlink(missing_ok=True)
            raise
        return digest
    holder: dict[str, str] = {}

    def write_both(tmp: Path) -> None:
        data(tmp)
        holder["digest"] = file_digest(tmp)
        atomic_write(digest_path(path),
                     lambda p: p.write_text(f"{holder['digest']}  {path.name}\n"))

    atomic_write(path, write_both)
    return holder["digest"]


def verify_digest(path: str | Path) -> str | None:
    """Check that ``path``'s content matches its recorded digest; return the digest.

    Raises :class:`CorruptArtefact` naming the file when the digest differs or is missing, and
    FileNotFoundError when the file is. With ``$DPPT_VERIFY=0`` nothing is read or checked
    and the recorded digest (or None) is returned.
    """
    path = Path(path)
    expected = stored_digest(path)
    if not verification_enabled():
        return expected
    actual = file_digest(path)
    if expected is None:
        raise CorruptArtefact(path, f"no {DIGEST} digest beside it ({digest_path(path).name})")
    if actual != expected:
        raise CorruptArtefact(path, f"content does not match its {DIGEST} digest (recorded "
                                    f"{expected[:12]}..., found {actual[:12]}...)")
    return actual


def read_verified(path: str | Path) -> bytes:
    """The bytes of ``path`` after checking them against its recorded digest.

    Raises :class:`CorruptArtefact` (naming the file) on a mismatch or a missing digest,
    FileNotFoundError when the file is absent. ``$DPPT_VERIFY=0`` skips the check.
    """
    path = Path(path)
    data = path.read_bytes()
    if verification_enabled():
        expected = stored_digest(path)
        if expected is None:
            raise CorruptArtefact(path, f"no {DIGEST} digest beside it "
                                        f"({digest_path(path).name})")
        if (actual := bytes_digest(data)) != expected:
            raise CorruptArtefact(path, f"content does not match its {DIGEST} digest "
                                        f"(recorded {expected[:12]}..., found {actual[:12]}...)")
    return data


def write_json(path: str | Path, obj: Any, allow_nan: bool = True) -> Path:
    """Atomically write ``obj`` as indented JSON (``allow_nan=False``: a non-finite float is
    a ValueError instead of the non-JSON ``NaN``/``Infinity``)."""
    text = json.dumps(_jsonable(obj), indent=2, sort_keys=False, allow_nan=allow_nan) + "\n"
    return atomic_write(path, lambda p: p.write_text(text))


def write_csv(path: str | Path, frame: Any) -> Path:
    """Atomically write a pandas DataFrame as CSV (no index, fixed float format)."""
    return atomic_write(path, lambda p: frame.to_csv(p, index=False, float_format="%.6g"))


def git_commit() -> str:
    """The current git commit (with ``+dirty`` if tracked code has changes), or ``unknown``.

    Changes under ``results/`` and ``reports/``, to ``README.md`` and to the Markdown pages
    directly in ``docs/`` do not count: a reproduction rewrites them itself, and its
    last records would otherwise call their own commit dirty. An installed ``dppt`` (not a
    checkout) gives ``dppt==<version>``: git is not asked, since the folder around
    ``site-packages`` may be the user's own repository.
    """
    if not in_checkout():
        from dppt import __version__

        return f"dppt=={__version__}"
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":(exclude)results", ":(exclude)reports",
                                ":(exclude)README.md", ":(exclude,glob)docs/*.md"],
                               cwd=REPO_ROOT, capture_output=True, text=True).stdout.strip()
        return sha + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def cpu_model() -> str:
    """The CPU's model name: ``/proc/cpuinfo``'s first ``model name`` (Linux, x86), else
    :func:`platform.processor`, else the architecture (:func:`platform.machine`)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as cpuinfo:
            for line in cpuinfo:
                key, sep, value = line.partition(":")
                if sep and key.strip() == "model name" and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict[str, Any]:
    """A short description of this machine for provenance records (imports torch).

    ``platform``, ``python``, ``processor`` (the architecture), ``cpus`` (cores), and what
    decides a network's float results on the CPU: ``cpu_model`` (:func:`cpu_model`),
    ``cpu_capability`` (the ISA level torch's kernels use, e.g. ``AVX2`` or ``AVX512``, as
    ``torch.backends.cpu.get_cpu_capability()`` reports it: ``$ATEN_CPU_CAPABILITY`` lowers it)
    and ``bf16_native`` (whether the CPU computes bf16 natively,
    :func:`dppt.hardware.bf16_supported`); ``dppt verify`` reads these three keys.
    ``cpu_isa`` (:func:`dppt.hardware.cpu_isa`) is the CPU's own ISA level, which an emulation
    of a smaller CPU leaves.
    """
    import torch

    from dppt.hardware import bf16_supported, cpu_isa

    return {"platform": platform.platform(), "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "cpu_model": cpu_model(), "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "bf16_native": bf16_supported("cpu"), "cpu_isa": cpu_isa()}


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

"""Checkpoints that carry their config and are validated on load (docs/design.md §10).

A checkpoint is a pair of files: ``<stem>.pt`` (the ``state_dict``) and ``<stem>.json`` (metadata:
kind, config, data hash, package version, parameter shapes). ``load_checkpoint`` refuses a file
whose kind, config or shapes differ from what the caller expects, with an error naming the field.
Both files are written with their SHA-256 digests (:func:`dppt.io.write_artefact`) and checked
against them on load: a truncated or altered file is a :class:`CorruptCheckpoint` naming it,
which the model caches delete and retrain.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import torch

from dppt import __version__
from dppt.io import CORRUPT_FILE_ERRORS, _jsonable, read_verified, write_artefact


class CheckpointError(ValueError):
    """A checkpoint does not match what the caller expects."""


class CorruptCheckpoint(CheckpointError):
    """A checkpoint file that cannot be read (truncated, corrupt): rebuild it."""

    def __init__(self, path: Path, error: BaseException) -> None:
        super().__init__(f"cannot read checkpoint file {path}: {type(error).__name__}: {error}")
        self.path = path


def save_checkpoint(stem: str | Path, module: torch.nn.Module, *, kind: str,
                    config: Any, data_hash: str = "", extra: dict | None = None) -> Path:
    """Write ``module``'s weights and metadata, each atomically with its digest; returns the
    ``.pt`` path. Raises :class:`dppt.io.StorageError` when the folder cannot be written."""
    stem = Path(stem)
    state = {k: v.detach().cpu().clone() for k, v in module.state_dict().items()}
    meta = {"kind": kind, "config": _jsonable(config), "data_hash": data_hash,
            "version": __version__, "shapes": {k: list(v.shape) for k, v in state.items()},
            "extra": _jsonable(extra or {})}
    buffer = io.BytesIO()  # in memory: a full disk is an OSError of the write, not torch's
    torch.save(state, buffer)
    pt = stem.with_suffix(".pt")
    write_artefact(pt, buffer.getvalue())
    write_artefact(stem.with_suffix(".json"), (json.dumps(meta, indent=2) + "\n").encode())
    return pt


def read_metadata(stem: str | Path) -> dict:
    """The JSON metadata of a checkpoint, checked against its digest (:class:`CorruptCheckpoint`
    naming the file if it does not match)."""
    path = Path(stem).with_suffix(".json")
    if not path.exists():
        raise CheckpointError(f"checkpoint metadata {path} does not exist")
    try:
        return json.loads(read_verified(path).decode())
    except (OSError, UnicodeDecodeError, ValueError) as err:  # CorruptArtefact, JSONDecodeError
        raise CorruptCheckpoint(path, err) from err


def load_checkpoint(stem: str | Path, module: torch.nn.Module, *, kind: str,
                    config: Any = None, data_hash: str | None = None) -> dict:
    """Load weights into ``module`` after validating kind, config, data hash and shapes.

    Returns the metadata. Raises :class:`CheckpointError` naming the first mismatch, and
    :class:`CorruptCheckpoint` naming a file that is truncated or does not match its digest.
    """
    stem = Path(stem)
    meta = read_metadata(stem)
    if meta.get("kind") != kind:
        raise CheckpointError(f"checkpoint {stem} has kind={meta.get('kind')!r}, expected {kind!r}")
    if config is not None:
        want, got = _jsonable(config), meta.get("config") or {}
        if want != got:
            diff = sorted(k for k in set(want) | set(got) if got.get(k) != want.get(k))
            raise CheckpointError(f"checkpoint {stem} config differs in {diff}: "
                                  f"saved {[got.get(k) for k in diff]}, "
                                  f"expected {[want.get(k) for k in diff]}")
    if data_hash is not None and meta.get("data_hash") != data_hash:
        raise CheckpointError(f"checkpoint {stem} was trained on data {meta.get('data_hash')!r}, "
                              f"expected {data_hash!r}")
    pt = stem.with_suffix(".pt")
    try:
        state = torch.load(io.BytesIO(read_verified(pt)), map_location="cpu",
                           weights_only=True)
    except CORRUPT_FILE_ERRORS as err:  # truncated or altered: torch names no file in its error
        raise CorruptCheckpoint(pt, err) from err
    expected = {k: list(v.shape) for k, v in module.state_dict().items()}
    got_shapes = {k: list(v.shape) for k, v in state.items()}
    if expected != got_shapes:
        bad = sorted(k for k in set(expected) | set(got_shapes)
                     if expected.get(k) != got_shapes.get(k))
        raise CheckpointError(f"checkpoint {stem} parameter shapes differ for {bad}: saved "
                              f"{[got_shapes.get(k) for k in bad]}, model "
                              f"{[expected.get(k) for k in bad]}")
    module.load_state_dict(state)
    return meta

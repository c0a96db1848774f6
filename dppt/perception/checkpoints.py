"""Saving and loading spatial autoencoders with their config (via ``dppt.checkpoint``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dppt.checkpoint import CheckpointError, load_checkpoint, read_metadata, save_checkpoint
from dppt.perception.spatial_autoencoder import SpatialAutoencoder, SpatialAutoencoderConfig

KIND = "spatial_autoencoder"


def save_spatial_autoencoder(stem: str | Path, model: SpatialAutoencoder, *, data_hash: str = "",
                             extra: dict[str, Any] | None = None) -> Path:
    """Write ``<stem>.pt`` + ``<stem>.json`` (kind, model config, data hash); returns the .pt."""
    return save_checkpoint(stem, model, kind=KIND, config=model.config, data_hash=data_hash,
                           extra=extra)


def load_spatial_autoencoder(stem: str | Path, config: SpatialAutoencoderConfig | None = None,
                             data_hash: str | None = None) -> SpatialAutoencoder:
    """Load a model in eval mode, validated against ``config`` (and ``data_hash`` if given).

    Without ``config`` the architecture is rebuilt from the checkpoint's own metadata; the
    weights' shapes are still checked. Raises :class:`dppt.checkpoint.CheckpointError` naming
    the mismatching field.
    """
    if config is None:
        meta = read_metadata(stem)
        if meta.get("kind") != KIND:
            raise CheckpointError(f"checkpoint {stem} has kind={meta.get('kind')!r}, "
                                  f"expected {KIND!r}")
        try:
            config = SpatialAutoencoderConfig.from_dict(meta.get("config") or {})
        except (TypeError, ValueError) as err:
            raise CheckpointError(f"checkpoint {stem} has an invalid spatial autoencoder "
                                  f"config: {err}") from err
    model = SpatialAutoencoder(config)
    load_checkpoint(stem, model, kind=KIND, config=config, data_hash=data_hash)
    return model.eval()

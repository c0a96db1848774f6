"""Perception super-layer ``f_p``: a deep spatial autoencoder (paper Sec. II-A, III-A)."""

from dppt.perception.checkpoints import load_spatial_autoencoder, save_spatial_autoencoder
from dppt.perception.readout import (
    LinearReadout,
    draw_feature_points,
    feature_pixels,
    feature_points_figure,
    fit_readout,
    readout_error_cm,
)
from dppt.perception.spatial_autoencoder import (
    SpatialAutoencoder,
    SpatialAutoencoderConfig,
    encode_images,
    spatial_soft_argmax,
)
from dppt.perception.speed import measure_train_ratio
from dppt.perception.train import PerceptionTrainConfig, train_spatial_autoencoder

__all__ = [
    "LinearReadout", "PerceptionTrainConfig", "SpatialAutoencoder", "SpatialAutoencoderConfig",
    "draw_feature_points", "encode_images", "feature_pixels", "feature_points_figure",
    "fit_readout", "load_spatial_autoencoder", "measure_train_ratio", "readout_error_cm",
    "save_spatial_autoencoder", "spatial_soft_argmax", "train_spatial_autoencoder",
]

"""The perception super-layer: a deep spatial autoencoder (paper Sec. II-A, III-A; docs/design.md
§6, *Network*).

:class:`SpatialAutoencoder` (shape: :class:`SpatialAutoencoderConfig`), after Finn et al.
(2016): mean-centred RGB images ``[B, 3, 200, 200]`` → four valid-padded conv layers (batch norm
+ ReLU after the first three; 8×8/4 with 16 filters, then 3×3 with 32, 16 and 8) → 8 response
maps of 43×43 → :func:`spatial_soft_argmax` with a learned temperature α → ``f_p(o)``, 16
numbers in [-1, 1] ordered ``(x0, y0, x1, y1, ...)`` (x the column, y the row). A fully
connected decoder (16 → 500 → 2000 → 3600, ReLU, linear output) reconstructs the 60×60
grayscale *clean* image from the points alone. ``pixel_extent`` maps the points back to input
pixels. The first three layers are ours, chosen for CPU cost (docs/design.md §6).

bf16 training on the CPU keeps the last conv layer, the soft-argmax and the decoder in float32
and may feed the first layer its inputs as space-to-depth blocks (:class:`SpaceToDepthConv2d`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn


def spatial_soft_argmax(features: Tensor, temperature: Tensor | float) -> Tensor:
    """Expected image position of each response map under a spatial softmax (paper Sec. II-A).

    ``s_ij^c = exp(sigma_ij^c / alpha) / sum exp(sigma^c / alpha)`` and the point is
    ``(sum s^c x, sum s^c y)``, with x the column and y the row of the map, both spanning
    [-1, 1] from the first to the last cell centre.

    Args:
        features: response maps ``[B, C, H, W]``.
        temperature: ``alpha``, a positive scalar or one value per channel ``[C]``.

    Returns:
        ``[B, 2C]`` ordered ``(x0, y0, x1, y1, ...)``.
    """
    if features.dim() != 4:
        raise ValueError(f"features must be [B, C, H, W], got shape {tuple(features.shape)}")
    b, c, h, w = features.shape
    alpha = torch.as_tensor(temperature, dtype=features.dtype, device=features.device)
    if alpha.dim() == 1:
        alpha = alpha.view(1, c, 1)
    probs = torch.softmax(features.reshape(b, c, h * w) / alpha, dim=-1).view(b, c, h, w)
    xs = torch.linspace(-1.0, 1.0, w, dtype=features.dtype, device=features.device)
    ys = torch.linspace(-1.0, 1.0, h, dtype=features.dtype, device=features.device)
    x = (probs.sum(dim=2) * xs).sum(dim=-1)  # marginal over rows, then E[column]
    y = (probs.sum(dim=3) * ys).sum(dim=-1)  # marginal over columns, then E[row]
    return torch.stack((x, y), dim=-1).reshape(b, 2 * c)


class SpaceToDepthConv2d(nn.Conv2d):
    """A strided convolution that can also take its input as space-to-depth blocks.

    A valid ``k×k`` convolution with stride ``s`` (``s`` dividing ``k``) equals a stride-1
    ``(k/s)×(k/s)`` convolution over the image regrouped into ``s×s`` blocks (``s²·C`` channels)
    with its weights regrouped alike: the same products, summed in another order. bf16 training on
    the CPU stores its images in that form once (:meth:`to_blocks`) and calls
    :meth:`forward_blocks` (docs/design.md §6, *Training*). Parameters are the plain convolution's
    (same ``weight``, ``bias``, checkpoints) and ``forward`` is unchanged.
    """

    @property
    def block(self) -> int | None:
        """The block side ``s`` where the layer has a block form, else None."""
        (k, k2), (s, s2) = self.kernel_size, self.stride
        plain = self.padding == (0, 0) and self.dilation == (1, 1) and self.groups == 1
        return s if plain and k == k2 and s == s2 and s > 1 and k % s == 0 else None

    def to_blocks(self, images: Tensor) -> Tensor:
        """``[B, C, H, W]`` → ``[B, s²·C, H/s, W/s]``, channels-last (rows and columns that no
        window reaches are dropped). Pixel ``(i, j)`` of a block, channel ``ch``, becomes
        channel ``(i·s + j)·C + ch``, so the NHWC copy moves runs of ``s·C`` values."""
        s = self.block
        if s is None:
            raise ValueError(f"a {self.kernel_size} convolution with stride {self.stride}, "
                             f"padding {self.padding} has no space-to-depth form")
        b, c, h, w = images.shape
        h, w = h // s, w // s
        return (images.permute(0, 2, 3, 1)[:, :h * s, :w * s]
                .reshape(b, h, s, w, s * c).transpose(2, 3)
                .reshape(b, h, w, s * s * c).permute(0, 3, 1, 2))

    def forward_blocks(self, blocks: Tensor) -> Tensor:
        """The layer's output from :meth:`to_blocks`'s form (equal to ``forward(images)``)."""
        s = self.block
        o, c, k, _ = self.weight.shape
        n = k // s
        weight = (self.weight.reshape(o, c, n, s, n, s).permute(0, 3, 5, 1, 2, 4)
                  .reshape(o, s * s * c, n, n))
        return nn.functional.conv2d(blocks, weight, self.bias)


@dataclass(frozen=True)
class SpatialAutoencoderConfig:
    """Shape of the spatial autoencoder; defaults are the paper's values where it gives them.

    Paper-given (Sec. III-A): 200×200 RGB input, four conv layers with 8 filters last (16
    features), a learned softmax temperature, decoder FC 500 → 2000 → 60·60 grayscale. Ours
    (docs/design.md §6): the first three layers' filters, kernels and strides. The smoothness
    penalty is a training-loss term (:class:`dppt.perception.train.PerceptionTrainConfig`).

    ``initial_temperature``: α at the start (learned afterwards), > 0. The trained models start at
    ``PerceptionProtocol.initial_temperature`` (0.05); with α = 1 the initial softmax is nearly
    uniform and training stalls (docs/design.md §6; docs/decisions.md, *Spatial autoencoder*).
    """

    image_size: int = 200
    in_channels: int = 3
    conv_channels: tuple[int, ...] = (16, 32, 16, 8)
    conv_kernels: tuple[int, ...] = (8, 3, 3, 3)
    conv_strides: tuple[int, ...] = (4, 1, 1, 1)
    batch_norm: bool = True
    initial_temperature: float = 0.1
    decoder_hidden: tuple[int, ...] = (500, 2000)
    recon_size: int = 60

    def __post_init__(self) -> None:
        n = len(self.conv_channels)
        if not (len(self.conv_kernels) == len(self.conv_strides) == n) or n == 0:
            raise ValueError("conv_channels, conv_kernels and conv_strides must be non-empty and "
                             f"of equal length, got {n}, {len(self.conv_kernels)}, "
                             f"{len(self.conv_strides)}")
        if self.initial_temperature <= 0:
            raise ValueError(f"initial_temperature must be > 0, got {self.initial_temperature}")
        if self.feature_map_size < 2:
            raise ValueError(f"image_size={self.image_size} is too small for the conv layers "
                             f"(final map {self.feature_map_size}×{self.feature_map_size})")

    @property
    def n_features(self) -> int:
        """Length of ``f_p``: two coordinates per filter of the last layer (16 in the paper)."""
        return 2 * self.conv_channels[-1]

    @property
    def feature_map_size(self) -> int:
        """Side of the last response map (valid padding)."""
        size = self.image_size
        for k, s in zip(self.conv_kernels, self.conv_strides, strict=True):
            size = (size - k) // s + 1
        return size

    @property
    def pixel_extent(self) -> tuple[float, float]:
        """Input-image pixel centres of the last map's first and last cell.

        Feature coordinate -1 maps to the first value and +1 to the second (same for rows and
        columns); used to draw feature points on the input image (Fig. 8).
        """
        centre, jump = 0.0, 1
        for k, s in zip(self.conv_kernels, self.conv_strides, strict=True):
            centre += (k - 1) / 2 * jump
            jump *= s
        return centre, centre + (self.feature_map_size - 1) * jump

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SpatialAutoencoderConfig:
        """Rebuild a config from its JSON form (lists back to tuples), e.g. checkpoint metadata."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown SpatialAutoencoderConfig fields {unknown}; "
                             f"allowed: {sorted(names)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


class SpatialAutoencoder(nn.Module):
    """Conv encoder → spatial soft-argmax (``f_p``) → FC decoder to a 60×60 grayscale image."""

    def __init__(self, config: SpatialAutoencoderConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or SpatialAutoencoderConfig()
        layers: list[nn.Module] = []
        channels = config.in_channels
        last = len(config.conv_channels) - 1
        for i, (out, k, s) in enumerate(zip(config.conv_channels, config.conv_kernels,
                                            config.conv_strides, strict=True)):
            layers.append(SpaceToDepthConv2d(channels, out, k, s,
                                             bias=not (config.batch_norm and i < last)))
            if i < last:  # the last layer's raw responses feed the softmax
                if config.batch_norm:
                    layers.append(nn.BatchNorm2d(out))
                layers.append(nn.ReLU(inplace=True))
            channels = out
        self.conv = nn.Sequential(*layers)
        # alpha = exp(log_temperature) stays positive whatever the optimizer does.
        self.log_temperature = nn.Parameter(torch.tensor(math.log(config.initial_temperature)))
        widths = (config.n_features, *config.decoder_hidden, config.recon_size**2)
        decoder: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
            decoder.append(nn.Linear(a, b))
            if i < len(widths) - 2:
                decoder.append(nn.ReLU(inplace=True))
        self.decoder = nn.Sequential(*decoder)  # linear output, as Finn et al.

    @property
    def temperature(self) -> Tensor:
        """The softmax temperature ``alpha``."""
        return self.log_temperature.exp()

    def _check(self, images: Tensor) -> None:
        c, n = self.config.in_channels, self.config.image_size
        if images.dim() != 4 or tuple(images.shape[1:]) != (c, n, n):
            raise ValueError(f"images must be [B, {c}, {n}, {n}] (mean-centred RGB), "
                             f"got shape {tuple(images.shape)}")

    def to_blocks(self, images: Tensor) -> Tensor:
        """Images in the first layer's space-to-depth form (:class:`SpaceToDepthConv2d`), for
        ``encode(..., blocked=True)``: how bf16 training on the CPU stores its inputs."""
        self._check(images)
        return self.conv[0].to_blocks(images)

    def encode(self, images: Tensor, blocked: bool = False) -> Tensor:
        """``f_p``: mean-centred images ``[B, 3, 200, 200]`` → feature points ``[B, 16]``.

        With ``blocked`` the input is :meth:`to_blocks` of the images (the same result, up to
        the order of the first layer's sums).
        """
        if blocked:
            hidden = self.conv[1:-1](self.conv[0].forward_blocks(images))
        else:
            self._check(images)
            hidden = self.conv[:-1](images)
        # Under bf16 autocast the last layer and the soft-argmax stay float32: its responses are
        # divided by a temperature of ~0.05, so bf16's 8-bit mantissa becomes logit noise of ~1;
        # with the whole stack in bf16 the paper variant's points never found the object
        # (13.6 cm median read-out against 0.49 cm in float32), with this layer in float32 they
        # did (0.41 cm). In float32 this is exactly ``self.conv(images)``.
        with torch.autocast(hidden.device.type, enabled=False):
            responses = self.conv[-1](hidden.to(self.conv[-1].weight.dtype))
        return spatial_soft_argmax(responses, self.temperature)

    def decode(self, features: Tensor) -> Tensor:
        """Feature points ``[B, 16]`` → grayscale reconstruction ``[B, 60, 60]``."""
        n = self.config.recon_size
        # Under bf16 autocast the decoder stays float32 on the CPU: at batch 32 its 7.2 M-weight
        # 2000→3600 layer is memory-bound, and autocast's two casts of that weight per step
        # (to bf16 forward, its gradient back to float32) made it 20 ms a step against 8.5 ms in
        # float32 (2-core Xeon). In float32 this is exactly ``self.decoder(features)``.
        with torch.autocast("cpu", enabled=False):  # the points come out float32 already
            return self.decoder(features).view(-1, n, n)

    def forward(self, images: Tensor, blocked: bool = False) -> tuple[Tensor, Tensor]:
        """Returns ``(features [B, 16], reconstruction [B, 60, 60])`` (``blocked``: as
        :meth:`encode`)."""
        features = self.encode(images, blocked)
        return features, self.decode(features)


@torch.no_grad()
def encode_images(model: SpatialAutoencoder, images: Tensor, batch_size: int = 128) -> Tensor:
    """``f_p`` over many images, batched, in eval mode (batch-norm running statistics).

    Runs on the model's device (results on the CPU), float32; the model's train/eval mode is
    restored afterwards.
    """
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    try:
        parts = [model.encode(images[i:i + batch_size].to(device)).cpu()
                 for i in range(0, len(images), batch_size)]
    finally:
        model.train(was_training)
    return torch.cat(parts) if parts else images.new_zeros(0, model.config.n_features)

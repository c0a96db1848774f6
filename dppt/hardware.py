"""Where and in what precision networks train: ``--device``, ``--precision`` (design.md §10).

Two process-wide choices, set by ``dppt reproduce --device/--precision`` (or the notebooks'
``device``/``precision`` parameters) through the environment, so sweep workers inherit them:

- **device** ``auto | cpu | cuda``: ``auto`` is CUDA when torch sees a GPU, else the CPU. It
  places perception and VAE training and batched network inference (``f_p`` over image batches);
  the policy super-layer stays a float64 CPU network (its batches are 25 one-step episodes).
- **precision** ``auto | float32 | bf16``: ``auto`` is bf16 where the device computes it natively
  (a CPU with AVX512-BF16 or AMX-BF16, as oneDNN reports; a CUDA device with bf16) and float32
  elsewhere. bf16 means autocast (matrix products and convolutions in bf16, float32 master
  weights, losses and soft-argmax in float32) and, on the CPU, channels-last images.

Both are *resolved* before they reach a training config (:func:`resolve`), so the cache keys and
provenance name what ran: ``--device cpu`` and ``auto`` on a CPU-only machine name the same model.
"""

from __future__ import annotations

import os
from contextlib import nullcontext
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # torch is imported where it is used: the CLI's parser needs none of it
    import torch

DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("auto", "float32", "bf16")
DEVICE_ENV, PRECISION_ENV = "DPPT_DEVICE", "DPPT_PRECISION"


def bf16_supported(device: str) -> bool:
    """Whether ``device`` (``cpu`` or ``cuda``) computes bf16 natively."""
    import torch

    if device == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return bool(torch.backends.mkldnn.is_available()
                and torch.ops.mkldnn._is_mkldnn_bf16_supported())


@dataclass(frozen=True)
class Hardware:
    """A resolved device (``cpu``/``cuda``) and precision (``float32``/``bf16``)."""

    device: str = "cpu"
    precision: str = "float32"

    def __post_init__(self) -> None:
        if self.device not in ("cpu", "cuda") or self.precision not in ("float32", "bf16"):
            raise ValueError(f"Hardware needs a resolved device (cpu, cuda) and precision "
                             f"(float32, bf16), got {self.device!r}, {self.precision!r}")

    @property
    def channels_last(self) -> bool:
        """Channels-last images and convolutions: with bf16 on the CPU (oneDNN's fast path)."""
        return self.precision == "bf16" and self.device == "cpu"

    def autocast(self) -> Any:
        """The autocast context of this precision (a no-op for float32)."""
        if self.precision == "float32":
            return nullcontext()
        import torch

        return torch.autocast(self.device, dtype=torch.bfloat16)

    def module(self, m: torch.nn.Module) -> torch.nn.Module:
        """A network on this device, in this memory format (float32 weights)."""
        import torch

        m = m.to(self.device)
        return m.to(memory_format=torch.channels_last) if self.channels_last else m


def requested() -> tuple[str, str]:
    """The device and precision asked for (environment, default ``auto``), validated."""
    device = os.environ.get(DEVICE_ENV, "auto")
    precision = os.environ.get(PRECISION_ENV, "auto")
    if device not in DEVICES:
        raise ValueError(f"${DEVICE_ENV} must be one of {DEVICES}, got {device!r}")
    if precision not in PRECISIONS:
        raise ValueError(f"${PRECISION_ENV} must be one of {PRECISIONS}, got {precision!r}")
    return device, precision


def resolve(device: str | None = None, precision: str | None = None) -> Hardware:
    """``auto`` made concrete; an unavailable choice is an error, never a silent fallback.

    Arguments default to :func:`requested` (the environment).
    """
    import torch

    env_device, env_precision = requested()
    device, precision = device or env_device, precision or env_precision
    if device not in DEVICES or precision not in PRECISIONS:
        raise ValueError(f"device must be one of {DEVICES} and precision one of {PRECISIONS}, "
                         f"got {device!r}, {precision!r}")
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    elif device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for but torch sees no CUDA device "
                         f"(torch {torch.__version__}); use --device auto or cpu")
    if precision == "auto":
        precision = "bf16" if bf16_supported(device) else "float32"
    elif precision == "bf16" and not bf16_supported(device):
        raise ValueError(f"precision 'bf16' was asked for but this {device} has no native bf16 "
                         f"(AVX512-BF16/AMX on a CPU); use --precision auto or float32")
    return Hardware(device, precision)


def set_requested(device: str | None, precision: str | None) -> None:
    """Record a choice for this process and the workers it starts (validated first)."""
    resolve(device, precision)
    if device:
        os.environ[DEVICE_ENV] = device
    if precision:
        os.environ[PRECISION_ENV] = precision


__all__ = ["DEVICES", "PRECISIONS", "Hardware", "bf16_supported", "requested", "resolve",
           "set_requested"]

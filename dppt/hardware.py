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
from functools import lru_cache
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


# -------------------------------------------------------------------------- compute classes
#: instruction-set levels, narrowest first (a library runs at the lower of the CPU's and its cap)
ISA_LEVELS = ("DEFAULT", "AVX2", "AVX512")
#: the libraries whose kernels decide a result's last bits on an x86-64 CPU, and the variable
#: that caps each (read when the library is first imported or first computes)
ISA_CAPS = {"aten": "ATEN_CPU_CAPABILITY", "onednn": "ONEDNN_MAX_CPU_ISA",
            "mkl": "MKL_ENABLE_INSTRUCTIONS", "numpy": "NPY_DISABLE_CPU_FEATURES"}
#: the compute class of the committed reference: float32 on the CPU, every library at AVX2
REFERENCE_CLASS = "cpu/float32/AVX2"
#: what makes an x86-64 CPU with AVX2 or wider compute in :data:`REFERENCE_CLASS`: float32,
#: and torch's ATen, oneDNN, MKL and numpy dispatch capped to AVX2 (docs/replication.md,
#: *Compute classes*). Set before torch and numpy are imported (:func:`reference_environment`).
REFERENCE_ENV = {PRECISION_ENV: "float32", "ATEN_CPU_CAPABILITY": "avx2",
                 "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2",
                 "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}
#: ``dppt reproduce --compute``: the libraries as they come (``native``) or capped to the
#: reference's class (``reference``, the exact mode)
COMPUTE_MODES = ("native", "reference")


def cpu_isa() -> str:
    """The widest vector ISA the CPU itself offers (``AVX512``, ``AVX2`` or ``DEFAULT``), from
    ``/proc/cpuinfo``'s flags; unlike torch's capability, no environment variable lowers it,
    and numpy uses it (``DEFAULT`` where the flags cannot be read)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as cpuinfo:
            for line in cpuinfo:
                key, sep, value = line.partition(":")
                if sep and key.strip() == "flags":
                    flags = set(value.split())
                    if {"avx512f", "avx512bw", "avx512vl", "avx512dq"} <= flags:
                        return "AVX512"
                    return "AVX2" if "avx2" in flags else "DEFAULT"
    except OSError:
        pass
    return "DEFAULT"


def _level(value: str, cpu: str) -> str:
    """The ISA level a cap's ``value`` allows on a CPU of level ``cpu`` (unset: ``cpu``)."""
    value = value.strip().upper()
    cap = ("AVX512" if value.startswith("AVX512") else "AVX2" if value.startswith("AVX2")
           else "DEFAULT" if value else cpu)
    return min(cap, cpu, key=ISA_LEVELS.index)


@lru_cache(maxsize=1)
def instruction_sets() -> dict[str, str]:
    """The widest vector ISA (:data:`ISA_LEVELS`) each library of :data:`ISA_CAPS` computes with
    in this process: torch's own report for ATen, numpy's dispatch table for numpy, the CPU's
    level (:func:`cpu_isa`) lowered by ``$ONEDNN_MAX_CPU_ISA`` / ``$MKL_ENABLE_INSTRUCTIONS``
    for the two libraries that report none. Read once: the caps act when a library loads."""
    import numpy as np
    import torch

    cpu = cpu_isa()
    aten = torch.backends.cpu.get_cpu_capability().upper()
    try:
        features = np.__dict__["_core"]._multiarray_umath.__cpu_features__
    except (KeyError, AttributeError):  # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_features__ as features
    numpy_level = ("AVX512" if features.get("X86_V4", features.get("AVX512_SKX"))
                   else "AVX2" if features.get("AVX2") else "DEFAULT")
    onednn = os.environ.get("ONEDNN_MAX_CPU_ISA", os.environ.get("DNNL_MAX_CPU_ISA", ""))
    return {"aten": aten if aten in ISA_LEVELS else "DEFAULT",
            "onednn": _level(onednn, cpu),
            "mkl": _level(os.environ.get("MKL_ENABLE_INSTRUCTIONS", ""), cpu),
            "numpy": min(numpy_level, cpu, key=ISA_LEVELS.index)}


def compute_class(hardware: Hardware | None = None) -> str:
    """The class of machines that compute this process's results bit for bit:
    ``device/precision/ISA``, e.g. ``cpu/float32/AVX2`` (:data:`REFERENCE_CLASS`) or
    ``cpu/bf16/AVX512``. The ISA is the libraries' common level (:func:`instruction_sets`), or
    ``mixed(aten=…,onednn=…,mkl=…,numpy=…)`` when they differ (a partial cap is its own class).

    Measured (docs/replication.md): float32 on an AVX-512 CPU is another draw than float32 on
    an AVX2 one, and capping all four libraries makes the AVX-512 CPU compute the AVX2 one's
    bytes. ``hardware`` defaults to :func:`resolve`.
    """
    hw = hardware or resolve()
    levels = instruction_sets()
    isa = (next(iter(set(levels.values()))) if len(set(levels.values())) == 1 else
           "mixed(" + ",".join(f"{k}={v}" for k, v in levels.items()) + ")")
    return f"{hw.device}/{hw.precision}/{isa}"


def compute_key(hardware: Hardware | None = None) -> tuple[str, ...]:
    """The compute class as parts of a cache key: none in :data:`REFERENCE_CLASS`, so the keys
    of models and trials made before the class entered them are the reference's, and
    ``(compute_class(),)`` in every other class, so two classes never share a model or a trial.
    """
    name = compute_class(hardware)
    return () if name == REFERENCE_CLASS else (name,)


def reference_environment(environ: dict[str, str] | None = None) -> dict[str, str]:
    """``environ`` (default ``os.environ``) with :data:`REFERENCE_ENV` set: the environment in
    which a new process computes in the reference's class. A ValueError on a CPU that cannot
    (not x86-64, or without AVX2), or when ``$DPPT_PRECISION`` or ``$DPPT_DEVICE`` asks for
    another class."""
    import platform

    env = dict(os.environ if environ is None else environ)
    if platform.machine().lower() not in ("x86_64", "amd64") or cpu_isa() == "DEFAULT":
        raise ValueError(f"the reference's class ({REFERENCE_CLASS}) needs an x86-64 CPU with "
                         f"AVX2; this is {platform.machine()} at {cpu_isa()}: use --compute "
                         "native and compare by intervals (dppt verify)")
    if env.get(PRECISION_ENV, "auto") not in ("auto", "float32"):
        raise ValueError(f"--compute reference computes in float32, but ${PRECISION_ENV} is "
                         f"{env[PRECISION_ENV]!r}")
    if env.get(DEVICE_ENV, "auto") == "cuda":
        raise ValueError(f"--compute reference computes on the CPU, but ${DEVICE_ENV} is cuda")
    return env | REFERENCE_ENV | {DEVICE_ENV: "cpu"}


def in_reference_environment(environ: dict[str, str] | None = None) -> bool:
    """Whether ``environ`` (default ``os.environ``) already holds every cap of the reference."""
    env = os.environ if environ is None else environ
    return all(env.get(k) == v for k, v in REFERENCE_ENV.items())


__all__ = ["COMPUTE_MODES", "DEVICES", "ISA_CAPS", "PRECISIONS", "REFERENCE_CLASS",
           "REFERENCE_ENV", "Hardware", "bf16_supported", "compute_class", "compute_key", "cpu_isa",
           "in_reference_environment", "instruction_sets", "reference_environment", "requested",
           "resolve", "set_requested"]

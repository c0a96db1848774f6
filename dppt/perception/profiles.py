"""Run sizes of ``dppt train-perception`` (SPEC §9: ``quick`` and ``paper`` profiles).

A profile only changes sizes (base images, variants per base image, epochs, evaluation images),
never code paths: ``tiny`` is the test suite's end-to-end run, ``quick`` a few-minute look,
``paper`` the paper's 50 base images × 108 variants = 5400 training images (Sec. III-A).

Epochs: the paper gives none. 20 at the paper size (3380 steps of 32): at the quick size the
read-out errors stop improving after ~5 epochs (~115 steps), and 20 keeps the run inside the
issue's 20-minute budget on the shared 2-core machine (~60-250 ms per step depending on load).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PerceptionProfile:
    name: str
    n_base: int  #: base images (split between the grasp and throw regions)
    n_variants: int  #: displaced/distractor variants per base image
    epochs: int  #: training epochs over the whole set
    n_fit: int  #: ``none`` evaluation renders per task region for fitting the read-out
    n_eval: int  #: held-out evaluation renders per task region and condition

    @property
    def n_images(self) -> int:
        return self.n_base * self.n_variants


PROFILES: dict[str, PerceptionProfile] = {
    "tiny": PerceptionProfile("tiny", n_base=4, n_variants=4, epochs=2, n_fit=6, n_eval=3),
    "quick": PerceptionProfile("quick", n_base=20, n_variants=36, epochs=15, n_fit=60,
                               n_eval=40),
    "paper": PerceptionProfile("paper", n_base=50, n_variants=108, epochs=20, n_fit=150,
                               n_eval=100),
}


def get_profile(name: str) -> PerceptionProfile:
    """The profile called ``name``; a clear error for anything else."""
    if name not in PROFILES:
        raise ValueError(f"profile must be one of {tuple(PROFILES)}, got {name!r}")
    return PROFILES[name]


__all__ = ["PROFILES", "PerceptionProfile", "get_profile"]

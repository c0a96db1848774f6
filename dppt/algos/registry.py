"""The algorithms by name: ``make_algorithm(name, policy, **kwargs)`` with rllab's defaults.

``CORRECTED`` holds the keyword arguments of the corrected variants of the two algorithms whose
rllab defaults are flawed in this one-step setting (see ``reps.py`` and ``cem.py``).
"""

from __future__ import annotations

from typing import Any

from dppt.algos.base import Algorithm
from dppt.algos.cem import CEM
from dppt.algos.more import ContextualMORE
from dppt.algos.reps import REPS
from dppt.algos.trpo import TRPO
from dppt.algos.trpo_replay import ReplayTRPO
from dppt.algos.vpg import VPG
from dppt.policy.gaussian_mlp import GaussianMLPPolicy

ALGORITHMS: dict[str, type[Algorithm]] = {"trpo": TRPO, "vpg": VPG, "reps": REPS, "cem": CEM,
                                          "trpo_replay": ReplayTRPO, "more": ContextualMORE}

#: Keyword arguments of the corrected variants (the defaults are the faithful ones).
CORRECTED: dict[str, dict[str, Any]] = {
    "reps": {"dual": "contextual", "ridge": 1.0, "kl_penalty": 1.0},
    "cem": {"min_elites": 10, "search": "output", "extra_std": 0.5},
}


def make_algorithm(name: str, policy: GaussianMLPPolicy, **kwargs: Any) -> Algorithm:
    """The algorithm ``name`` (one of ``ALGORITHMS``) training ``policy``."""
    key = name.lower() if isinstance(name, str) else name
    if key not in ALGORITHMS:
        raise ValueError(f"name must be one of {sorted(ALGORITHMS)}, got {name!r}")
    return ALGORITHMS[key](policy, **kwargs)


__all__ = ["ALGORITHMS", "CORRECTED", "make_algorithm"]

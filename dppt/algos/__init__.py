"""Policy-search algorithms for the policy super-layer, one file each (paper Sec. III-C).

Design notes: docs/design.md §7.

``make_algorithm(name, policy, **kwargs)`` builds one by name with rllab's defaults (the
paper's four) or its own (``trpo_replay`` and ``more``, beyond the paper); keyword
arguments override them. ``CORRECTED`` holds the keyword arguments of the corrected variants of
the two algorithms whose rllab defaults are flawed in this one-step setting (see ``reps.py`` and
``cem.py``), e.g. ``make_algorithm("cem", policy, **CORRECTED["cem"])``.
"""

from __future__ import annotations

from dppt.algos.base import Algorithm
from dppt.algos.cem import CEM
from dppt.algos.more import ContextualMORE
from dppt.algos.registry import ALGORITHMS, CORRECTED, make_algorithm
from dppt.algos.reps import REPS
from dppt.algos.train import Episodes, evaluate_policy, train_policy
from dppt.algos.trpo import TRPO
from dppt.algos.trpo_replay import ReplayTRPO
from dppt.algos.vpg import VPG

__all__ = ["ALGORITHMS", "CEM", "CORRECTED", "REPS", "TRPO", "VPG", "Algorithm",
           "ContextualMORE", "Episodes", "ReplayTRPO", "evaluate_policy", "make_algorithm",
           "train_policy"]

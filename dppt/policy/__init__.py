"""The policy super-layer π'(s) and Algorithm 1 of the paper (SPEC §7, paper Sec. III-C)."""

from dppt.policy.bandit import LinearBandit
from dppt.policy.baseline import LinearFeatureBaseline, linear_features
from dppt.policy.gaussian_mlp import GaussianMLPPolicy

__all__ = [
    "Episodes",
    "GaussianMLPPolicy",
    "LinearBandit",
    "LinearFeatureBaseline",
    "evaluate_policy",
    "linear_features",
    "train_policy",
]


def __getattr__(name: str):
    # train.py imports dppt.algos, which imports this package: load it lazily to avoid a cycle.
    if name in ("Episodes", "train_policy", "evaluate_policy"):
        from dppt.policy import train

        return getattr(train, name)
    raise AttributeError(name)

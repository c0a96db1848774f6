"""The policy super-layer π'(s): the Gaussian MLP, rllab's linear baseline, a test bandit."""

from dppt.policy.bandit import LinearBandit
from dppt.policy.baseline import LinearFeatureBaseline, linear_features
from dppt.policy.gaussian_mlp import GaussianMLPPolicy

__all__ = ["GaussianMLPPolicy", "LinearBandit", "LinearFeatureBaseline", "linear_features"]

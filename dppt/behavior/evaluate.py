"""How good a behaviour super-layer is *for policy search* (docs/design.md §5).

A VAE that reconstructs well is not enough: the policy explores the latent space around the
prior, so decoded prior samples must be valid trajectories (inside the velocity and position
limits before any clipping), must reach every part of the task region (coverage) and should
centre on it: the policy starts near ``g_b(0)`` and mostly explores within the prior's bulk, so
the outcome of ``g_b(0)`` should be near the region's centre and most prior outcomes inside the
region. Outcomes are executed in ``sim``: the final tool position (``grasp``) or the ball's
landing point (``throw``); for centring, the grasp outcome is the tool position when the gripper
closes (where a grasp acts), and throws are also scored against objects placed in the region.
"""

from __future__ import annotations

import numpy as np
import torch

from dppt.behavior.dataset import TrajectoryDataset, outcomes_of
from dppt.behavior.vae import TrajectoryVAE, decode, kl_per_dim, reconstruct
from dppt.seeding import THROW_REWARD_STREAM
from dppt.sim import arm
from dppt.sim.tasks import Grasp, Throw, make_task
from dppt.sim.tasks.base import PARK, TABLE_Z, Scene
from dppt.sim.tasks.throw import THROW_HOME


def start_posture(behavior: str) -> np.ndarray:
    return arm.HOME_QPOS if behavior == "grasp" else THROW_HOME


def task_region(behavior: str) -> tuple[float, float, float, float]:
    """Where the behaviour's task puts its object (coverage targets are drawn here)."""
    return Grasp.region if behavior == "grasp" else Throw.region


def within_limits(u: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Per trajectory: all commands within the velocity limits and the commanded path within the
    joints' position ranges (the hard limits of design.md §3), *before* the safety layer clips."""
    path = q0 + np.cumsum(u, axis=1) * arm.DT_COMMAND
    ok_v = np.all(np.abs(u) <= arm.VMAX, axis=(1, 2))
    ok_q = np.all((path >= arm.LOWER) & (path <= arm.UPPER), axis=(1, 2))
    return ok_v & ok_q


def region_centre(behavior: str) -> np.ndarray:
    x0, x1, y0, y1 = task_region(behavior)
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2])


def in_region(points_xy: np.ndarray, region) -> np.ndarray:
    """Which 2-D points lie inside ``region`` (x0, x1, y0, y1)."""
    x0, x1, y0, y1 = region
    p = np.asarray(points_xy)
    return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)


def acting_points(behavior: str, trajectories: np.ndarray, world: str = "sim") -> np.ndarray:
    """Where trajectories act, ``[n, 2]`` (x, y), executed in ``world`` on the empty table: the
    tool position when the gripper closes (``grasp`` task, command ``CLOSE_STEP``) or the ball's
    first landing point (``throw``)."""
    u = np.clip(trajectories, -arm.VMAX, arm.VMAX)
    if behavior == "throw" and world == "sim":
        return outcomes_of("throw", u)[:, :2]
    with make_task(behavior, world) as task:
        out = task.execute(u, Scene(0, PARK.copy()))
    return out.extra["landing" if behavior == "throw" else "tool_at_close"][:, :2]


def throw_rewards(trajectories: np.ndarray, seed: int = 0) -> np.ndarray:
    """The throw task's reward of each trajectory in ``sim``, each against its own object placed
    uniformly at random in the region (seeded): +2 hit, +1 landed within 20 cm, -1 otherwise."""
    rng = np.random.default_rng([seed, THROW_REWARD_STREAM])
    x0, x1, y0, y1 = Throw.region
    n = len(trajectories)
    objects = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n),
                               np.full(n, TABLE_Z)])
    scenes = [Scene(i, objects[i]) for i in range(n)]
    with make_task("throw", "sim") as task:
        return task.execute(np.clip(trajectories, -arm.VMAX, arm.VMAX), scenes).reward


def coverage_cm(outcomes_xy: np.ndarray, region, n_targets: int = 200,
                seed: int = 0) -> np.ndarray:
    """For random targets in ``region``: distance (cm) to the nearest outcome."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = region
    targets = np.column_stack([rng.uniform(x0, x1, n_targets), rng.uniform(y0, y1, n_targets)])
    d = np.linalg.norm(targets[:, None] - outcomes_xy[None], axis=-1).min(axis=1)
    return 100 * d


def evaluate_behavior(model: TrajectoryVAE, dataset: TrajectoryDataset, n_prior: int = 2000,
                      n_recon: int = 1000, n_targets: int = 200, seed: int = 0) -> dict:
    """The behaviour metrics (docs/design.md §5), computed on held-out data and the prior.

    Besides reconstruction, validity, coverage and active units: ``zero_latent_offset_cm``, the
    2-D distance (cm) from where ``g_b(0)`` acts (grasp: tool x-y at closing; throw: landing) to
    the task region's centre; ``prior_in_region_fraction``, the share of the ``n_prior`` decoded
    prior samples acting inside the region (both executed in ``sim``, the behaviour's world, and
    again in ``robot``, the policy's: ``..._robot``); and for ``throw``, with each prior sample
    thrown at its own object placed uniformly in the region, ``prior_hit_or_close_fraction``
    (reward >= 1) and ``prior_hit_fraction`` (reward 2).
    """
    behavior = dataset.behavior
    _, held = dataset.split()
    held = held[:n_recon]
    original = dataset.trajectories[held].astype(np.float64)
    recon = reconstruct(model, original)
    recon_out = outcomes_of(behavior, np.clip(recon, -arm.VMAX, arm.VMAX))
    orig_out = dataset.outcomes[held]
    # grasp: 3-D tool-frame distance; throw: distance between landing points on the table
    dims = slice(0, 3) if behavior == "grasp" else slice(0, 2)
    recon_err = 100 * np.linalg.norm(recon_out[:, dims] - orig_out[:, dims], axis=1)

    a = np.random.default_rng(seed).standard_normal((n_prior, model.config.latent_dim))
    prior = decode(model, a)
    valid = within_limits(prior, start_posture(behavior))
    prior_out = outcomes_of(behavior, np.clip(prior, -arm.VMAX, arm.VMAX))
    cov = coverage_cm(prior_out[:, :2], task_region(behavior), n_targets, seed)
    data_cov = coverage_cm(dataset.outcomes[:n_prior, :2], task_region(behavior), n_targets, seed)
    # centring: where g_b(0) acts, and the share of the prior acting inside the region
    centre = region_centre(behavior)
    zero = decode(model, np.zeros((1, model.config.latent_dim)))
    zero_offset = 100 * float(np.linalg.norm(acting_points(behavior, zero)[0] - centre))
    prior_act = prior_out[:, :2] if behavior == "throw" else acting_points(behavior, prior)
    centring = {"zero_latent_offset_cm": zero_offset,
                "prior_in_region_fraction": float(in_region(prior_act,
                                                            task_region(behavior)).mean())}
    # the same on the robot, where the policy acts: what the sim-to-robot gap does to centring
    robot_zero, *robot_prior = acting_points(behavior, np.concatenate([zero, prior]), "robot")
    centring.update(
        zero_latent_offset_cm_robot=100 * float(np.linalg.norm(robot_zero - centre)),
        prior_in_region_fraction_robot=float(in_region(np.asarray(robot_prior),
                                                       task_region(behavior)).mean()))
    if behavior == "throw":
        reward = throw_rewards(prior, seed)
        centring.update(prior_hit_or_close_fraction=float((reward >= 1).mean()),
                        prior_hit_fraction=float((reward == 2).mean()))

    with torch.no_grad():
        mu, logvar = model.encode(torch.as_tensor(original, dtype=torch.float32))
    kl = kl_per_dim(mu, logvar).mean(0).numpy()
    active = (mu.var(0) > 0.01).numpy()  # Burda et al.: Cov_u E[a|u] > 0.01
    return {
        "behavior": behavior,
        "n_trajectories": len(dataset),
        "recon_rmse": float(np.sqrt(((recon - original) ** 2).mean())),
        "recon_tool_error_cm_median": float(np.median(recon_err)),
        "recon_tool_error_cm_p90": float(np.percentile(recon_err, 90)),
        "prior_valid_fraction": float(valid.mean()),
        "coverage_cm_median": float(np.median(cov)),
        "coverage_cm_p90": float(np.percentile(cov, 90)),
        "dataset_coverage_cm_median": float(np.median(data_cov)),
        **centring,
        "kl_per_dim": kl.tolist(),
        "active_units": int(active.sum()),
        "outcome": "final tool position" if behavior == "grasp" else "first landing point",
        "_prior_outcomes": prior_out,  # for figures; dropped before writing JSON
        "_prior_actions": a,
    }

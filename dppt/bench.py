"""``dppt bench``: speed and fidelity figures, each speed a ratio against a bare baseline measured
in the same run, interleaved, best of several repeats (docs/design.md §10); no test times them.

- ``rollout_ratio``: episodes/s of a task's batched ``execute`` over one bare ``mujoco.rollout``
  call on the same model, controls and threads.
- ``render_ms``, ``render_ratio``, ``render_pipeline_ratio``: the observation pipeline against
  bare renders of the 640x480 frame and of the 550x350 crop camera (:func:`bench_render`).
- ``sim_gap_cm``, ``clipped_fraction``, ``joint_limit_violations``: scripted trajectories in
  ``sim`` and ``robot`` (docs/design.md §2).
- ``trpo_update_ms`` beside ``policy_forward_backward_ms`` (:mod:`dppt.algos.benchmarks`).
- ``perception_train_ratio``, ``perception_train_speedup``: :mod:`dppt.perception.train`.
- ``renders_per_robot_run``, ``robot_run_speedup``: Table II runs through the per-trial path
  and through the observation store (:func:`bench_robot_runs`; docs/design.md §8).

:func:`run_bench` returns them as a dict (``quick``: smaller sizes).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import time
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np

from dppt.algos.benchmarks import policy_forward_backward_ms, trpo_update_ms
from dppt.experiments import observations, robot_tasks
from dppt.hardware import resolve
from dppt.io import git_commit, machine, workspace_root
from dppt.perception.speed import measure_precision_speedup, measure_train_ratio
from dppt.protocols import make_protocol
from dppt.sim import arm
from dppt.sim.camera import CAMERA, FRAME_FOVY, FRAME_H, FRAME_W, HEIGHT, WIDTH
from dppt.sim.execution import CONTROL_FIELDS, Executor
from dppt.sim.kinematics import Kinematics
from dppt.sim.scripted import blindish_reaches
from dppt.sim.tasks import make_task


def _best_pair(fn_a, fn_b, repeats: int) -> tuple[float, float]:
    """Fastest of ``repeats`` interleaved runs of two callables (seconds each).

    Interleaving and taking the minimum keeps a ratio honest on a busy machine: both sides see
    the same load.
    """
    best_a = best_b = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn_a()
        t1 = time.perf_counter()
        fn_b()
        t2 = time.perf_counter()
        best_a, best_b = min(best_a, t1 - t0), min(best_b, t2 - t1)
    return best_a, best_b


def bench_rollout(n: int, repeats: int = 3, seed: int = 0) -> dict[str, float]:
    task = make_task("grasp", "sim")
    rng = np.random.default_rng(seed)
    u = arm.random_trajectories(n, rng)
    scenes = task.make_scenes(range(n))
    task.execute(u[:4], scenes[:4])  # warm-up (thread pool)
    # bare: the same model, controls and threads, one rollout call
    safe, _ = arm.safety_layer(u, task.home)
    bare = Executor(task.model, task.world)
    ctrl = bare.controls(safe, task.schedule())
    init = task.initial_states(scenes)

    def run_bare() -> None:
        bare._pool.rollout(bare.model, bare.datas, init, ctrl, control_spec=CONTROL_FIELDS)

    t_task, t_bare = _best_pair(lambda: task.execute(u, scenes), run_bare, repeats)
    bare.close()
    task.close()
    return {"rollout_ratio": t_bare / t_task, "rollout_episodes_per_s": n / t_task,
            "bare_rollout_episodes_per_s": n / t_bare}


def bench_render(n: int, seed: int = 0) -> dict[str, float]:
    """Observation cost against two bare renderers of the same scene: the paper's 640x480
    frame (``render_ratio``: the uncropped frame, as the paper's camera gives it) and the camera's
    own 550x350 render (``render_pipeline_ratio``: the pipeline's overhead alone)."""
    task = make_task("grasp", "robot")
    scene = task.make_scene(seed, "known")
    task.observe(scene)
    data = mujoco.MjData(task.model)
    task.place(data, scene)
    cam = task.model.camera(CAMERA).id
    frame_model = copy.copy(task.model)
    frame_model.cam_fovy[cam] = FRAME_FOVY
    frame = mujoco.Renderer(frame_model, FRAME_H, FRAME_W)
    crop = mujoco.Renderer(task.model, HEIGHT, WIDTH)

    def bare(renderer: mujoco.Renderer) -> None:
        for _ in range(n):
            renderer.update_scene(data, camera=CAMERA)
            renderer.render()

    def observe() -> None:
        for _ in range(n):
            task.observe(scene)

    bare(frame)
    bare(crop)
    t_obs, t_frame = _best_pair(observe, lambda: bare(frame), 5)
    t_obs2, t_crop = _best_pair(observe, lambda: bare(crop), 5)
    t_obs, t_frame, t_crop = min(t_obs, t_obs2) / n, t_frame / n, t_crop / n
    frame.close()
    crop.close()
    task.close()
    return {"render_ratio": t_frame / t_obs, "render_ms": 1000 * t_obs,
            "bare_render_ms": 1000 * t_frame, "render_pipeline_ratio": t_crop / t_obs,
            "bare_crop_render_ms": 1000 * t_crop}


def bench_gap(n: int, seed: int = 0) -> dict[str, float]:
    kin = Kinematics()
    sim, robot = make_task("reach", "sim"), make_task("reach", "robot")
    u = blindish_reaches(kin, sim.home, n, np.random.default_rng(seed), sim.region)
    scenes = sim.make_scenes(range(n))
    a, b = sim.execute(u, scenes), robot.execute(u, scenes)
    gap = np.linalg.norm(a.tool_final - b.tool_final, axis=1)
    clipped = (b.velocity_clipped + b.position_clipped) / u.size
    sim.close()
    robot.close()
    return {"sim_gap_cm": 100 * float(gap.mean()), "sim_gap_cm_p90": 100 * float(
        np.percentile(gap, 90)), "clipped_fraction": float(clipped),
        "joint_limit_violations": int(a.joint_limit_violations + b.joint_limit_violations)}


def bench_limits(n: int, seed: int = 0) -> dict[str, int]:
    """Joint-limit violations of random trajectories, a fifth of them saturated, in ``robot``."""
    task = make_task("grasp", "robot")
    u = arm.random_trajectories(n, np.random.default_rng(seed + 1), saturate=0.2)
    out = task.execute(u, task.make_scenes(range(n)))
    task.close()
    return {"random_joint_limit_violations": out.joint_limit_violations}


def bench_robot_runs(profile: str = "paper", seeds: int = 3) -> dict[str, Any]:
    """The paper regime's grasping cell of Table II (every policy search, perception variant and
    training world) for ``seeds`` seeds of ``profile``, run once through the per-trial path (each
    run renders its own observations) and once through a temporary observation store (cold: each
    scene rendered once, then the runs; warm: the runs again), in one process; seconds per run of
    each and renders per run. The models come from the cache.
    """
    import tempfile

    protocol = make_protocol("robot_tasks", profile, tasks=["grasp"], regimes=["paper"],
                             seeds=seeds)
    configs = robot_tasks.plan(protocol)
    robot_tasks.run(replace(configs[0], n_iterations=1, conditions=("none",)), shared=False)

    def timed(runs: list, shared: bool) -> tuple[float, int]:
        start = time.perf_counter()
        renders = sum(robot_tasks.run(c, shared).renders for c in runs)
        return time.perf_counter() - start, renders

    with tempfile.TemporaryDirectory(prefix="dppt-bench-store-") as store:
        previous = os.environ.get(observations.STORE_ENV)
        os.environ[observations.STORE_ENV] = store
        try:
            per_trial, per_trial_renders = timed(configs, shared=False)
            start = time.perf_counter()
            needs = observations.fill_needs(robot_tasks.observation_needs(configs))
            fill_renders = 0
            for job in observations.plan_fill(observations.missing(needs)):
                result = observations.run_fill(job)
                observations.store_entries(result["entries"])
                fill_renders += result["renders"]
            fill = time.perf_counter() - start
            cold, cold_renders = timed(configs, shared=True)
            warm, warm_renders = timed(configs, shared=True)
            store_bytes = observations.usage()["bytes"]
        finally:
            if previous is None:
                os.environ.pop(observations.STORE_ENV, None)
            else:
                os.environ[observations.STORE_ENV] = previous
    n = len(configs)
    return {"robot_runs": n, "robot_seeds": seeds, "robot_profile": profile,
            "renders_per_robot_run_per_trial_path": per_trial_renders / n,
            "renders_per_robot_run": (fill_renders + cold_renders) / n,
            "renders_per_robot_run_warm": warm_renders / n,
            "robot_run_seconds_per_trial_path": per_trial / n,
            "robot_run_seconds_cold_store": (fill + cold) / n,
            "robot_run_seconds_warm_store": warm / n,
            "robot_run_speedup": per_trial / (fill + cold),
            "robot_run_speedup_warm": per_trial / warm,
            "observation_store_bytes_per_run": store_bytes / n}


def stage_seconds_per_seed() -> dict[str, float]:
    """Wall seconds per seed of the robot stages' trials in the reference run's provenance
    (``results/<stage>/provenance.json``; absent stages are left out)."""
    out = {}
    for stage in ("robot_tasks", "regimes"):
        path = workspace_root() / "results" / stage / "provenance.json"
        record = json.loads(path.read_text()) if path.exists() else None
        if record and record.get("protocol", {}).get("seeds"):
            out[stage] = record["duration_seconds"] / record["protocol"]["seeds"]
    return out


def run_bench(quick: bool = False) -> dict[str, Any]:
    """All benchmark figures (``quick``: smaller batches, same measurements)."""
    n_roll, n_render, n_gap = (300, 30, 100) if quick else (1000, 100, 200)
    results: dict[str, Any] = {"quick": quick}
    results.update(bench_rollout(n_roll))
    results.update(bench_render(n_render))
    results.update(bench_gap(n_gap))
    limits = bench_limits(n_roll)
    results["joint_limit_violations"] += limits["random_joint_limit_violations"]
    results["trpo_update_ms"] = trpo_update_ms()
    results["policy_forward_backward_ms"] = policy_forward_backward_ms()
    perception = measure_train_ratio(n_batches=10 if quick else 30)
    results["perception_train_ratio"] = perception["perception_train_ratio"]
    results["perception_ms_per_batch"] = perception["ms_per_batch_train"]
    results.update(measure_precision_speedup(n_batches=5 if quick else 20))
    results.update(bench_robot_runs("tiny" if quick else "paper", 1 if quick else 3))
    results["stage_seconds_per_seed"] = stage_seconds_per_seed()
    results["hardware"] = dataclasses.asdict(resolve())
    results["git_commit"] = git_commit()
    results["machine"] = machine()
    return results

"""Batched open-loop execution of velocity trajectories with ``mujoco.rollout`` (docs/design.md §3).

A batch ``[B, 20, 7]`` of joint-velocity commands (rad/s) goes through the safety layer, gets the
``robot`` world's seeded execution noise and actuation delay, is held for 0.1 s per command
(``SUBSTEPS`` physics steps), and is rolled out multi-threaded. Gripper events are schedules in
the control vector: the gripper command, and the ``ball_in_hand`` weld (the equality constraint
is part of the rollout controls through ``control_spec``).

The thread pool is released by ``Executor.close`` (``Task.close``); one still open at
interpreter exit is closed by :mod:`dppt.sim.lifecycle`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from dppt.sim import arm, lifecycle
from dppt.sim.worlds import SUBSTEPS, WorldConfig

CONTROL_FIELDS = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_EQ_ACTIVE)
STATE_FIELDS = mujoco.mjtState.mjSTATE_FULLPHYSICS
GRIPPER_OPEN, GRIPPER_CLOSED = 0.0, -0.045
CHUNK = 100  #: episodes per rollout call (bounds the memory of the returned states)


@dataclass
class Schedule:
    """What happens besides the arm commands, as physics-step indices.

    ``close_at``: the gripper closes from this step on (None: stays open).
    ``release_at``: the ball weld is active before this step (None: never active).
    ``extra_steps``: physics steps appended after the 20 commands (arm commanded still).
    """

    close_at: int | None = None
    release_at: int | None = None
    extra_steps: int = 0


def n_threads() -> int:
    return int(os.environ.get("DPPT_THREADS", os.cpu_count() or 1))


class Executor:
    """Owns a model, per-thread MjData and a persistent rollout thread pool."""

    def __init__(self, model: mujoco.MjModel, world: WorldConfig, nthread: int | None = None):
        self.model = model
        self.world = world
        self.nthread = nthread or n_threads()
        self.datas = [mujoco.MjData(model) for _ in range(self.nthread)]
        self._pool = rollout.Rollout(nthread=self.nthread) if self.nthread > 1 else None
        if self._pool is not None:
            lifecycle.track(self)
        self.nstate = mujoco.mj_stateSize(model, STATE_FIELDS)
        self.ncontrol = mujoco.mj_stateSize(model, CONTROL_FIELDS)
        self.eq_ball = model.equality("ball_in_hand").id

    def close(self) -> None:
        """Stop the rollout thread pool (idempotent)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        lifecycle.untrack(self)

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def controls(self, u: np.ndarray, schedule: Schedule) -> np.ndarray:
        """Per-physics-step control vectors ``[B, nstep, nu + neq]`` for safe commands ``u``."""
        B = u.shape[0]
        n_cmd = arm.T * SUBSTEPS
        nstep = n_cmd + schedule.extra_steps
        ctrl = np.zeros((B, nstep, self.ncontrol))
        held = np.repeat(u, SUBSTEPS, axis=1)
        p = self.world.p
        delay = int(round(p.command_delay_s / self.model.opt.timestep)) if p else 0
        ctrl[:, delay:n_cmd, : arm.N_JOINTS] = held[:, : n_cmd - delay]
        nu = self.model.nu
        ctrl[:, :, arm.N_JOINTS] = GRIPPER_OPEN
        if schedule.close_at is not None:
            ctrl[:, schedule.close_at:, arm.N_JOINTS] = GRIPPER_CLOSED
        eq = np.ones((nstep, self.model.neq))
        eq[:, self.eq_ball] = 0.0
        if schedule.release_at is not None:
            late = int(round(p.release_delay_s / self.model.opt.timestep)) if p else 0
            eq[: schedule.release_at + late, self.eq_ball] = 1.0
        ctrl[:, :, nu:] = eq
        return ctrl

    def run(self, initial_state: np.ndarray, u: np.ndarray,
            schedule: Schedule) -> tuple[np.ndarray, np.ndarray]:
        """Roll out safe commands ``u [B, 20, 7]`` from ``initial_state [B, nstate]``.

        Returns (states ``[B, nstep, nstate]``, sensordata ``[B, nstep, nsensordata]``).
        """
        B = u.shape[0]
        states, sensors = [], []
        for start in range(0, B, CHUNK):
            sl = slice(start, min(start + CHUNK, B))
            ctrl = self.controls(u[sl], schedule)
            if self._pool is not None:
                s, d = self._pool.rollout(self.model, self.datas, initial_state[sl], ctrl,
                                          control_spec=CONTROL_FIELDS)
            else:
                s, d = rollout.rollout(self.model, self.datas[0], initial_state[sl], ctrl,
                                       control_spec=CONTROL_FIELDS)
            states.append(s)
            sensors.append(d)
        return np.concatenate(states), np.concatenate(sensors)

"""Shared fixtures: tasks are built once per session (model compile + thread pool)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dppt.sim.kinematics import Kinematics  # noqa: E402
from dppt.sim.tasks import make_task  # noqa: E402


@pytest.fixture(scope="session")
def kin():
    return Kinematics()


@pytest.fixture(scope="session")
def tasks():
    built = {}

    def get(name: str, world: str, **kw):
        key = (name, world, tuple(sorted(kw.items())))
        if key not in built:
            built[key] = make_task(name, world, **kw)
        return built[key]

    yield get
    for task in built.values():
        task.close()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)

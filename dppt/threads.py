"""Thread limits for torch, set around the small computations that need one thread."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """torch on ``n`` threads inside the block, the previous count restored afterwards.

    Small networks (the policy, the VAE) and single images (the camera's resize) run faster on
    one thread on this 2-core machine: torch's idle OpenMP workers otherwise spin on the cores
    that the renderer and the other jobs need, and float32 sums depend on the thread count.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)

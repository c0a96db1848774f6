"""Thread limits for torch, set around the small computations that need one thread."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """torch on ``n`` threads inside the block, the previous count restored afterwards.

    Used with ``n = 1`` around small networks (the policy, the VAE) and single images (the camera's
    resize): float32 sums then do not depend on the thread count, and torch's idle OpenMP workers do
    not spin on the cores the renderer and other jobs need (docs/design.md §10).
    """
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)

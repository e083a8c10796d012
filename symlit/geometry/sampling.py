"""Random subsets of point clouds (batched, on the points' device)."""

from __future__ import annotations

import torch
from torch import Tensor


def random_subset(
    points: Tensor, count: int, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor]:
    """A random subset of each cloud's points, in random order (its first points are a
    random sample too).

    Args:
        points: (B, N, 3).
        count: points kept (all N where fewer).
        generator: draws the order (on the points' device).

    Returns:
        the (B, M, 3) points and their (B, M) int64 indices into N, ``M = min(count, N)``.
    """
    batch, total, _ = points.shape
    order = torch.rand(batch, total, generator=generator, device=points.device).argsort(dim=1)
    index = order[:, : min(count, total)]
    return points.gather(1, index[..., None].expand(-1, -1, 3)), index

"""k nearest neighbours of every point of a batch of clouds."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor


def knn_indices(points: Tensor, k: int) -> Tensor:
    """Indices of each point's ``k`` nearest other points, nearest first.

    On the CPU a k-d tree per cloud (O(N log N); about twice as fast as the dense
    distances and ``topk`` at N = 1000), on an accelerator those. Both are exact; the first
    hit, the point itself (or a duplicate of it), is dropped. Indices only, no gradients.

    Args:
        points: (B, N, 3), any unit; N > k.
        k: neighbours per point.

    Returns:
        (B, N, k) int64 indices into N.
    """
    batch, num_points, _ = points.shape
    if not 0 < k < num_points:
        raise ValueError(f"k must lie in 1..{num_points - 1} (N - 1), got {k}")
    with torch.no_grad():
        if points.device.type != "cpu":
            return torch.cdist(points, points).topk(k + 1, largest=False).indices[..., 1:]
        clouds = points.detach().to(torch.float64).numpy()
        index = np.empty((batch, num_points, k + 1), dtype=np.int64)
        for b, cloud in enumerate(clouds):
            tree = cKDTree(cloud, balanced_tree=False, compact_nodes=False)
            index[b] = tree.query(cloud, k + 1)[1]
        return torch.from_numpy(index[..., 1:])

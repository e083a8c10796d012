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


def nearest_neighbours(queries: Tensor, points: Tensor, radius: float) -> tuple[Tensor, Tensor]:
    """The nearest of ``points`` to each query, within ``radius``.

    On the CPU a k-d tree per cloud whose search stops at ``radius`` (far queries cost
    nothing), on an accelerator the dense distances. Both are exact. No gradients.

    Args:
        queries: (B, Q, 3); points: (B, N, 3), N >= 1, same unit as ``radius``.
        radius: search radius.

    Returns:
        distance (B, Q), inf where no point lies within ``radius``; index (B, Q) int64 into
        N (a valid index, arbitrary, where the distance is inf).
    """
    with torch.no_grad():
        if points.device.type != "cpu":
            distance, index = torch.cdist(queries, points).min(dim=-1)
            distance = torch.where(distance <= radius, distance, torch.inf)
            return distance, index
        batch, count, _ = queries.shape
        query = queries.detach().numpy()
        clouds = points.detach().numpy()
        distance = np.empty((batch, count), dtype=np.float64)
        index = np.empty((batch, count), dtype=np.int64)
        # Threads pay off only for large query sets (the verification's, not the baseline's).
        workers = -1 if count >= 16384 else 1
        for b in range(batch):
            tree = cKDTree(clouds[b])
            distance[b], index[b] = tree.query(
                query[b], k=1, distance_upper_bound=radius, workers=workers
            )
        index = np.minimum(index, points.shape[1] - 1)
        return torch.from_numpy(distance).to(queries.dtype), torch.from_numpy(index)

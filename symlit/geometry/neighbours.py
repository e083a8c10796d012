"""Nearest neighbours within each cloud of a batch."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor

#: Query counts from which the k-d tree searches in every core's thread (below, the
#: threads cost more than they save).
THREADED_QUERIES = 8192


def _batch_tree(
    clouds: np.ndarray, queries: np.ndarray, reach: float
) -> tuple[cKDTree, np.ndarray]:
    """One k-d tree over a batch of clouds, cloud ``b`` and its queries moved by
    ``shifts[b]`` along x, so far apart that no query finds another cloud's point within
    ``reach``, nor nearer than any point of its own cloud.

    Args:
        clouds: (B, N, 3) float64; queries: (B, Q, 3) float64.

    Returns:
        the tree over the B * N moved points (point ``b * N + i`` is cloud b's point i)
        and the (B, 3) shifts.
    """
    batch = clouds.shape[0]
    shifts = np.zeros((batch, 3))
    if batch > 1:
        finite = [np.abs(a[np.isfinite(a)]) for a in (clouds, queries)]
        extent = max(float(a.max()) if a.size else 0.0 for a in finite)
        shifts[:, 0] = np.arange(batch) * (4.0 * extent + 2.0 * reach + 1.0)
    moved = (clouds + shifts[:, None]).reshape(-1, 3)
    return cKDTree(moved, balanced_tree=False, compact_nodes=False), shifts


def knn_indices(points: Tensor, k: int) -> Tensor:
    """Indices of each point's ``k`` nearest other points, nearest first.

    On the CPU one k-d tree over the whole batch (clouds moved apart; O(N log N), about
    twice as fast as the dense distances and ``topk`` at N = 1000), on an accelerator
    those. Both are exact; the first hit, the point itself (or a duplicate of it), is
    dropped. Indices only, no gradients.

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
        tree, shifts = _batch_tree(clouds, clouds, 0.0)
        queries = (clouds + shifts[:, None]).reshape(-1, 3)
        workers = -1 if len(queries) >= THREADED_QUERIES else 1
        index = tree.query(queries, k + 1, workers=workers)[1].reshape(batch, num_points, k + 1)
        index -= (np.arange(batch) * num_points)[:, None, None]
        return torch.from_numpy(index[..., 1:])


def nearest_neighbours(
    queries: Tensor, points: Tensor, radius: float, valid: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """The nearest of ``points`` to each query, within ``radius``.

    On the CPU one k-d tree over the batch whose search stops at ``radius`` (far queries
    cost little), on an accelerator the dense distances. Both are exact. No gradients.

    Args:
        queries: (B, Q, 3); points: (B, N, 3), N >= 1, same unit as ``radius``.
        radius: search radius.
        valid: optional (B, Q) bool, the queries to search (the others find nothing).

    Returns:
        distance (B, Q), inf where no point lies within ``radius``; index (B, Q) int64 into
        N (a valid index, arbitrary, where the distance is inf).
    """
    with torch.no_grad():
        if points.device.type != "cpu":
            distance, index = torch.cdist(queries, points).min(dim=-1)
            within = distance <= radius
            if valid is not None:
                within &= valid
            return torch.where(within, distance, torch.inf), index
        batch, count, _ = queries.shape
        num_points = points.shape[1]
        query = queries.detach().to(torch.float64).numpy()
        tree, shifts = _batch_tree(points.detach().to(torch.float64).numpy(), query, radius)
        moved = query + shifts[:, None]
        distance = np.full((batch, count), np.inf)
        index = np.zeros((batch, count), dtype=np.int64)
        searched = np.ones((batch, count), bool) if valid is None else valid.numpy()
        found_distance, found_index = tree.query(
            moved.reshape(-1, 3) if valid is None else moved[searched],
            k=1,
            distance_upper_bound=radius,
            workers=-1 if int(searched.sum()) >= THREADED_QUERIES else 1,
        )
        distance[searched] = found_distance
        hit = np.isfinite(found_distance)
        local = np.zeros_like(found_index)
        local[hit] = found_index[hit] % num_points
        index[searched] = local
        return torch.from_numpy(distance).to(queries.dtype), torch.from_numpy(index)

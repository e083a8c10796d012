"""Training targets and losses of DESIGN.md section 3.

- A point is on-plane if it lies within ``eps1`` of any GT plane of its instance;
  ``L_op`` is the binary cross-entropy of the on-plane confidence against that label,
  with the rare positives weighted.
- ``L_nv`` (stage two): for points within ``eps2`` of a plane and predicted on-plane
  (``P > P_th``), the L1 distance between the predicted normal and that plane's normal
  (the nearest plane when several), compared with whichever sign is closer.
- ``L = L_op + lambda * L_nv``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def plane_distances(
    points: Tensor, plane_normals: Tensor, plane_points: Tensor, plane_mask: Tensor
) -> Tensor:
    """Unsigned distance of every point to every GT plane; ``inf`` for padded planes.

    Args:
        points: (B, N, 3) metres.
        plane_normals: (B, K, 3) unit normals.
        plane_points: (B, K, 3) a point on each plane, metres.
        plane_mask: (B, K) bool, real planes.

    Returns:
        (B, N, K) distances, metres.
    """
    offsets = points[:, :, None, :] - plane_points[:, None, :, :]  # (B, N, K, 3)
    distance = (offsets * plane_normals[:, None, :, :]).sum(dim=-1).abs()
    return torch.where(plane_mask[:, None, :], distance, torch.full_like(distance, torch.inf))


def onplane_targets(distances: Tensor, eps: float) -> tuple[Tensor, Tensor]:
    """On-plane labels and the nearest plane of each point.

    Args:
        distances: (B, N, K) from :func:`plane_distances`.
        eps: on-plane threshold, metres.

    Returns:
        labels (B, N) bool (within ``eps`` of some plane) and nearest (B, N) int64 plane
        index (meaningful where a label is True).
    """
    if distances.shape[-1] == 0:
        shape, device = distances.shape[:-1], distances.device
        return (
            torch.zeros(shape, dtype=torch.bool, device=device),
            torch.zeros(shape, dtype=torch.long, device=device),
        )
    nearest_distance, nearest = distances.min(dim=-1)
    return nearest_distance < eps, nearest


def sign_invariant_l1(predicted: Tensor, target: Tensor) -> Tensor:
    """``min(|a - b|_1, |a + b|_1)``: a normal and its negative are the same plane.

    Args:
        predicted: (*, 3) normals.
        target: (*, 3) normals.

    Returns:
        (*,) L1 distances.
    """
    plus = (predicted - target).abs().sum(dim=-1)
    minus = (predicted + target).abs().sum(dim=-1)
    return torch.minimum(plus, minus)


def onplane_loss(logits: Tensor, labels: Tensor, pos_weight: float | None) -> Tensor:
    """Binary cross-entropy of on-plane logits (mean over points).

    Args:
        logits: (B, N) on-plane logits.
        labels: (B, N) bool.
        pos_weight: weight of positive points; None balances the batch (negatives /
            positives, at least 1).
    """
    target = labels.to(logits.dtype)
    if pos_weight is None:
        positives = target.sum()
        pos_weight = float(((target.numel() - positives) / positives.clamp_min(1)).clamp_min(1))
    weight = torch.tensor(pos_weight, dtype=logits.dtype, device=logits.device)
    return F.binary_cross_entropy_with_logits(logits, target, pos_weight=weight)


def normal_loss(
    normals: Tensor,
    confidence: Tensor,
    distances: Tensor,
    plane_normals: Tensor,
    eps: float,
    confidence_threshold: float,
) -> tuple[Tensor, Tensor]:
    """Gated, sign-invariant L1 loss of predicted normals against the nearest GT plane.

    Args:
        normals: (B, N, 3) predicted unit normals.
        confidence: (B, N) on-plane probabilities ``P(p)`` (not differentiated through).
        distances: (B, N, K) point-plane distances.
        plane_normals: (B, K, 3) GT normals.
        eps: looser on-plane threshold eps2, metres.
        confidence_threshold: P_th.

    Returns:
        the loss (mean over gated points, 0 when none) and the gate (B, N) bool.
    """
    near, nearest = onplane_targets(distances, eps)
    gate = near & (confidence.detach() > confidence_threshold)
    if not gate.any():
        return normals.sum() * 0.0, gate
    target = torch.gather(plane_normals, 1, nearest[..., None].expand(-1, -1, 3))
    return sign_invariant_l1(normals[gate], target[gate]).mean(), gate

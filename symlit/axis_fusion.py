"""Fuse point-wise rotation-axis votes into at most one axis per object, batched.

Each point of the network's axis head votes for a line: its direction ``d_i`` through its
predicted foot ``p_i + f_i`` on the axis, with weight ``P_i`` (its axis probability). Per
object:

1. a mode of the votes: among ``hypotheses`` votes spread over the points, the one whose
   direction and foot the most probability mass agrees with (directions within
   ``vote_angle``, feet within ``vote_distance`` of its line);
2. the votes that agree with the current axis refit it: the direction is the principal
   eigenvector of ``sum_i w_i d_i d_i^T`` (sign-free), the point the weighted mean of the
   feet projected across it; ``iterations`` times;
3. with ``refine_residual``, the axis is refitted on the frame: the line that best meets
   the normal lines of the observed points (PCA normals) that pass within that distance
   of it (:func:`symlit.geometry.axis_from_normal_lines`), kept where it stays within
   ``vote_angle`` of the votes' axis;
4. confidence: the mean axis probability over the object's points times the share of the
   probability mass that voted for the axis; an object whose mean probability is below
   ``min_presence`` has no axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from symlit.detections import FusedAxes
from symlit.geometry import (
    axis_from_normal_lines,
    estimate_normals,
    normal_line_residuals,
    point_line_distance,
)


@dataclass(frozen=True)
class AxisFusionConfig:
    """Thresholds of the axis fusion (the values live in ``conf/inference/``; see the
    module docstring).

    Attributes:
        min_presence: objects with a lower mean axis probability have no axis.
        hypotheses: votes tried as the mode.
        vote_angle: degrees.
        vote_distance: metres.
        iterations: re-weighted refits on the agreeing votes.
        refine_residual: metres, or None for the votes' axis alone.
        normal_neighbours: k of the PCA normals of the refit.
    """

    min_presence: float
    hypotheses: int
    vote_angle: float
    vote_distance: float
    iterations: int
    refine_residual: float | None
    normal_neighbours: int


def _weighted_axis(
    feet: Tensor, directions: Tensor, weights: Tensor, reference: Tensor
) -> tuple[Tensor, Tensor]:
    """Direction (B, 3) and point (B, 3) of weighted line votes (module docstring, 1);
    ``reference`` (B, 3) orients the sign-free direction."""
    scatter = (weights[..., None] * directions).transpose(1, 2) @ directions  # (B, 3, 3)
    direction = torch.linalg.eigh(scatter).eigenvectors[..., -1]
    direction = direction * torch.where((direction * reference).sum(-1) < 0, -1.0, 1.0)[:, None]
    across = feet - (feet * direction[:, None]).sum(-1, keepdim=True) * direction[:, None]
    total = weights.sum(1, keepdim=True).clamp_min(1e-12)
    return direction, (weights[..., None] * across).sum(1) / total


def fuse_axes(
    points: Tensor,
    probability: Tensor,
    directions: Tensor,
    feet: Tensor,
    config: AxisFusionConfig,
    valid: Tensor | None = None,
) -> FusedAxes:
    """The axis of each object from its points' votes (module docstring).

    Args:
        points: (B, N, 3) camera-frame points, metres.
        probability: (B, N) axis probabilities.
        directions: (B, N, 3) predicted unit directions.
        feet: (B, N, 3) predicted offsets to the feet on the axis, metres.
        config: thresholds.
        valid: optional (B, N) bool, real points.

    Returns:
        :class:`FusedAxes` with one slot per object.
    """
    if valid is None:
        valid = torch.ones_like(probability, dtype=torch.bool)
    centroid = (points * valid[..., None]).sum(1) / valid.sum(1, keepdim=True).clamp_min(1)
    centred = points - centroid[:, None]
    votes = centred + feet  # (B, N, 3) the feet, object-centred
    mass = torch.where(valid, probability, torch.zeros_like(probability))
    cos_limit = math.cos(math.radians(config.vote_angle))

    def agreeing(direction: Tensor, point: Tensor) -> Tensor:
        """(B, H, N) bool: the votes that agree with each of H axes (B, H, 3)."""
        parallel = (directions[:, None] * direction[:, :, None]).sum(-1).abs() >= cos_limit
        return parallel & (
            point_line_distance(votes[:, None], point, direction) <= config.vote_distance
        )

    count = points.shape[1]
    picks = torch.linspace(0, count - 1, min(config.hypotheses, count), device=points.device).long()
    candidates = directions[:, picks]  # (B, H, 3)
    candidate_points = votes[:, picks]
    candidate_points = (
        candidate_points - (candidate_points * candidates).sum(-1, keepdim=True) * candidates
    )
    support = (mass[:, None] * agreeing(candidates, candidate_points)).sum(-1)  # (B, H)
    best = support.argmax(1)
    rows = torch.arange(points.shape[0], device=points.device)
    direction, point = candidates[rows, best], candidate_points[rows, best]
    weights = mass * agreeing(direction[:, None], point[:, None])[:, 0]
    for _ in range(config.iterations):
        direction, point = _weighted_axis(votes, directions, weights, direction)
        weights = mass * agreeing(direction[:, None], point[:, None])[:, 0]
    if config.refine_residual is not None:
        normals, _ = estimate_normals(centred, config.normal_neighbours)
        residual = normal_line_residuals(centred, normals, point[:, None], direction[:, None])
        inliers = ((residual[:, 0] <= config.refine_residual) & valid).to(points.dtype)
        refined, refined_point = axis_from_normal_lines(centred, normals, inliers[:, None])
        refined, refined_point = refined[:, 0], refined_point[:, 0]
        keep = ((refined * direction).sum(-1).abs() >= cos_limit) & (inliers.sum(1) >= 6)
        direction = torch.where(keep[:, None], refined, direction)
        point = torch.where(keep[:, None], refined_point, point)
    count = valid.sum(1).clamp_min(1)
    presence = mass.sum(1) / count
    share = weights.sum(1) / mass.sum(1).clamp_min(1e-12)
    found = presence >= config.min_presence
    confidence = torch.where(found, presence * share, torch.zeros_like(presence))
    return FusedAxes(
        directions=direction[:, None],
        points=(point + centroid)[:, None],
        confidence=confidence[:, None],
        mask=found[:, None],
    )

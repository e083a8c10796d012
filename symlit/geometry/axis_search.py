"""The rotation axis of an object from its frame alone: hypotheses from the normal lines,
scored by rotating the points about them. Batched over objects ``B``; object-centred frame,
metres.

Every normal line of a surface of revolution meets its axis. Each hypothesis is the line
that best meets the normal lines of a random subset of the points, one more that of all
of them (:func:`symlit.geometry.axis_from_normal_lines`), refitted on the points whose
normal lines pass within ``inlier_residual`` of it. The points rotated about each
(:func:`symlit.geometry.rotation_evidence`) score it
``clip(fit - violation_weight * violation, 0, 1)``, 0 where fewer than ``min_informative``
of the points move, and with ``line_residual`` that score is scaled by the share of the
normal lines that meet it (:func:`normal_line_share`: a box's face turned within its own
plane lands on itself, but only a strip of its sides has normal lines through the axis);
the best hypothesis is the object's axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from symlit.geometry.axes import (
    axis_from_normal_lines,
    normal_line_residuals,
    point_line_distance,
    rotation_evidence,
)


@dataclass(frozen=True)
class AxisSearchConfig:
    """The search for a rotation axis (the values live in ``conf/``: ``axes`` of
    ``conf/baseline/geometric.yaml`` and of ``conf/verification/default.yaml``).

    Attributes:
        hypotheses: random subsets of the points, each proposing the line that best meets
            their normal lines (one more hypothesis uses every point).
        subset_points: points per subset.
        refine_iterations: refits on the points whose normal lines pass within ...
        inlier_residual: ... this of the axis (:func:`symlit.geometry.normal_line_residuals`),
            metres.
        evidence_points: points rotated to score an axis (a random subset).
        rotation_steps: the rotations tested are the multiples of 360 / this (a prime
            number of steps: a box's faces map onto each other by multiples of 90 degrees).
        violation_weight: weight of the share rotated into seen free space in the confidence.
        min_informative: an axis that moves fewer than this share of the points scores 0.
        line_residual: the confidence is scaled by the share of the points whose normal
            lines pass within this of the axis (:func:`normal_line_share`), metres; None:
            not scaled ...
        line_sine: ... among the points whose normal makes an angle of at least this
            sine with the axis (a face across the axis has its normal lines parallel to it).
    """

    hypotheses: int
    subset_points: int
    refine_iterations: int
    inlier_residual: float
    evidence_points: int
    rotation_steps: int
    violation_weight: float
    min_informative: float
    line_residual: float | None
    line_sine: float

    def __post_init__(self) -> None:
        if self.hypotheses < 0 or self.subset_points < 2 or self.evidence_points < 1:
            raise ValueError(
                "axes need hypotheses >= 0, subset_points >= 2 and evidence_points >= 1, got "
                f"{self.hypotheses}, {self.subset_points} and {self.evidence_points}"
            )
        if self.rotation_steps < 2:
            raise ValueError(f"axes.rotation_steps must be at least 2, got {self.rotation_steps}")


def rotation_angles(steps: int) -> list[float]:
    """The rotation angles tested: the multiples of ``360 / steps`` but 0, degrees."""
    return [360.0 * k / steps for k in range(1, steps)]


@dataclass(frozen=True)
class AxisHypotheses:
    """Candidate axes of each object, object-centred: unit directions and points
    (B, H, 3), metres."""

    directions: Tensor
    points: Tensor


def axis_hypotheses(
    points: Tensor,
    normals: Tensor,
    config: AxisSearchConfig,
    generator: torch.Generator | None = None,
) -> AxisHypotheses:
    """The hypotheses of the module docstring, refitted: ``config.hypotheses`` random
    subsets, then every point.

    Args:
        points: (B, N, 3) object-centred, metres; normals: (B, N, 3) unit, either sign.
        config: settings.
        generator: draws the subsets (on the points' device).
    """
    batch, count, _ = points.shape
    draws = torch.rand(batch, config.hypotheses, count, generator=generator, device=points.device)
    subsets = draws.argsort(dim=-1)[..., : config.subset_points]
    shape = (batch, config.hypotheses + 1, count)
    weights = torch.zeros(shape, dtype=points.dtype, device=points.device)
    weights[:, :-1].scatter_(-1, subsets, 1.0)
    weights[:, -1] = 1.0
    directions, line_points = axis_from_normal_lines(points, normals, weights)
    for _ in range(config.refine_iterations):
        residual = normal_line_residuals(points, normals, line_points, directions)
        weights = (residual <= config.inlier_residual).to(points.dtype)
        directions, line_points = axis_from_normal_lines(points, normals, weights)
    return AxisHypotheses(directions, line_points)


def normal_line_share(
    points: Tensor,
    normals: Tensor,
    hypotheses: AxisHypotheses,
    match_distance: Tensor,
    residual: float,
    min_sine: float,
) -> Tensor:
    """(B, H) of the points farther than ``match_distance`` (B,) from each axis whose
    normal makes an angle of sine ``min_sine`` or more with it, the share whose normal
    lines pass within ``residual`` (metres) of the axis
    (:func:`symlit.geometry.normal_line_residuals`): all of them on a surface of revolution,
    those of a strip across a box's side; 0 where there are none."""
    lines = normal_line_residuals(points, normals, hypotheses.points, hypotheses.directions)
    crossed = torch.linalg.cross(normals[:, None], hypotheses.directions[:, :, None])
    away = point_line_distance(points[:, None], hypotheses.points, hypotheses.directions)
    counted = (crossed.norm(dim=-1) >= min_sine) & (away > match_distance[:, None, None])
    meeting = counted & (lines <= residual)
    return meeting.sum(-1).to(points.dtype) / counted.sum(-1).clamp_min(1).to(points.dtype)


def score_axes(
    points: Tensor,
    normals: Tensor,
    hypotheses: AxisHypotheses,
    config: AxisSearchConfig,
    match_distance: Tensor,
    correspondence_angle: float,
    sources: Tensor,
    free_space: tuple[Tensor, Tensor, Tensor, float] | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """The best hypothesis of each object and its confidence (module docstring).

    Args:
        points, normals: (B, N, 3) object-centred, metres, and unit normals.
        hypotheses: :func:`axis_hypotheses`.
        config: settings.
        match_distance: (B,) where a rotated point lands on the surface, metres.
        correspondence_angle: degrees.
        sources: (B, M) indices of the points rotated.
        free_space: :func:`symlit.geometry.rotation_evidence`'s, or None.

    Returns:
        directions (B, 3) unit and points (B, 3) of the best axes, and their confidence
        (B,) in [0, 1] (0: no axis).
    """
    evidence = rotation_evidence(
        points,
        normals,
        hypotheses.points,
        hypotheses.directions,
        rotation_angles(config.rotation_steps),
        match_distance,
        correspondence_angle,
        free_space=free_space,
        sources=sources,
    )
    confidence = (evidence.fit - config.violation_weight * evidence.violation).clamp(0.0, 1.0)
    if config.line_residual is not None:
        confidence = confidence * normal_line_share(
            points, normals, hypotheses, match_distance, config.line_residual, config.line_sine
        )
    scored = evidence.informative >= config.min_informative
    confidence = torch.where(scored, confidence, torch.zeros_like(confidence))
    best = confidence.argmax(1)
    rows = torch.arange(points.shape[0], device=points.device)
    return hypotheses.directions[rows, best], hypotheses.points[rows, best], confidence[rows, best]

"""Occlusion degree and symmetry-plane circumference (DESIGN.md section 4).

- Occlusion degree of an instance: ``1 - visible / all`` model points, where a posed model
  point is visible when it projects onto a pixel of the instance's label whose measured
  depth is within a tolerance of the point's depth (self-occlusion counts).
- Circumference of a plane: perimeter of the convex hull, in plane coordinates, of the
  model points within a band of the plane. Visible circumference: that perimeter times
  the share of those near-plane points that are visible.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from symlit.geometry.camera import project
from symlit.geometry.planes import signed_distance


def visible_points(
    points: Tensor,
    label: Tensor,
    depth: Tensor,
    class_ids: Tensor,
    intrinsics: Tensor,
    depth_tolerance: float,
) -> Tensor:
    """Which posed model points the camera sees as part of their own instance.

    Args:
        points: (B, M, 3) camera-frame model points of B instances of one frame, metres.
        label: (H, W) integer class label image.
        depth: (H, W) measured depth, metres (0 where missing).
        class_ids: (B,) the class of each instance.
        intrinsics: (3, 3) camera matrix of the frame.
        depth_tolerance: largest ``|measured - point depth|`` of a visible point, metres.

    Returns:
        (B, M) bool, True where the point is visible.
    """
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must have shape (B, M, 3), got {tuple(points.shape)}")
    height, width = label.shape
    pixels = torch.round(project(points, intrinsics.to(points.dtype)))
    columns, rows = pixels[..., 0], pixels[..., 1]
    inside = (
        (points[..., 2] > 0)
        & torch.isfinite(columns)
        & torch.isfinite(rows)
        & (columns >= 0)
        & (columns < width)
        & (rows >= 0)
        & (rows < height)
    )
    flat_index = torch.where(inside, rows * width + columns, torch.zeros_like(columns)).long()
    pixel_label = label.reshape(-1)[flat_index]
    pixel_depth = depth.reshape(-1)[flat_index].to(points.dtype)
    same_instance = pixel_label == class_ids[:, None].to(pixel_label.dtype)
    depth_agrees = (pixel_depth > 0) & ((pixel_depth - points[..., 2]).abs() <= depth_tolerance)
    return inside & same_instance & depth_agrees


def occlusion_degree(visible: Tensor, valid: Tensor | None = None) -> Tensor:
    """Share of an instance's model points that are hidden, in [0, 1].

    Args:
        visible: (*, M) bool visibility of each model point.
        valid: optional (*, M) bool mask of real (non-padding) points.

    Returns:
        (*,) ``1 - visible / all``; 1 for an instance with no valid points.
    """
    if valid is None:
        valid = torch.ones_like(visible, dtype=torch.bool)
    total = valid.sum(dim=-1).clamp_min(1)
    seen = (visible & valid).sum(dim=-1)
    return 1.0 - seen.to(torch.float32) / total.to(torch.float32)


def plane_basis(normals: Tensor) -> tuple[Tensor, Tensor]:
    """Two unit vectors spanning each plane, orthogonal to its normal and to each other.

    Args:
        normals: (*, 3) unit normals.

    Returns:
        first (*, 3) and second (*, 3) in-plane axes.
    """
    # Cross with the coordinate axis least aligned with the normal: never degenerate.
    helper = torch.zeros_like(normals)
    helper.scatter_(-1, normals.abs().argmin(dim=-1, keepdim=True), 1.0)
    first = torch.linalg.cross(normals, helper)
    first = first / first.norm(dim=-1, keepdim=True)
    second = torch.linalg.cross(normals, first)
    return first, second


def convex_hull_perimeter(
    points: Tensor, normals: Tensor, mask: Tensor, num_directions: int = 512
) -> Tensor:
    """Perimeter of the convex hull of points projected onto planes, metres.

    Uses Cauchy's formula ``perimeter = integral over [0, pi) of the width w(theta)`` of the
    projected set in in-plane direction ``theta``, by the midpoint rule: relative error
    ``O(num_directions^-2)``, under 2e-6 for a square with the default 512 directions.
    Batched and branch-free, unlike a sequential hull algorithm.

    Args:
        points: (*, M, 3) points, metres.
        normals: (*, 3) unit normals of the planes they are projected onto.
        mask: (*, M) bool, the points that belong to each hull.
        num_directions: number of sampled in-plane directions.

    Returns:
        (*,) perimeters; 0 where fewer than two points are selected.
    """
    first, second = plane_basis(normals)
    angles = torch.arange(num_directions, dtype=points.dtype, device=points.device) + 0.5
    angles = angles * (math.pi / num_directions)
    # (*, D, 3) in-plane unit directions.
    directions = (
        torch.cos(angles)[:, None] * first[..., None, :]
        + torch.sin(angles)[:, None] * second[..., None, :]
    )
    extent = points @ directions.transpose(-1, -2)  # (*, M, D)
    selected = mask[..., None]
    upper = torch.where(selected, extent, torch.full_like(extent, -math.inf)).amax(dim=-2)
    lower = torch.where(selected, extent, torch.full_like(extent, math.inf)).amin(dim=-2)
    width = torch.where(mask.sum(dim=-1, keepdim=True) >= 2, upper - lower, 0.0)
    return width.sum(dim=-1) * (math.pi / num_directions)


def near_plane_mask(points: Tensor, planes: Tensor, band: float) -> Tensor:
    """Points within ``band`` metres of each plane.

    Args:
        points: (*, M, 3) points, metres.
        planes: (*, 4) planes with unit normals.
        band: half-width of the band, metres.

    Returns:
        (*, M) bool.
    """
    return signed_distance(points, planes).abs() <= band


def plane_circumference(points: Tensor, planes: Tensor, band: float) -> Tensor:
    """Length of a plane's cut through a shape: hull perimeter of its near-plane points.

    Args:
        points: (*, M, 3) surface points of the shape, metres.
        planes: (*, 4) planes with unit normals, same frame as ``points``.
        band: half-width of the near-plane band, metres (DESIGN.md: 4 mm).

    Returns:
        (*,) circumferences, metres.
    """
    mask = near_plane_mask(points, planes, band)
    return convex_hull_perimeter(points, planes[..., :3], mask)


def visible_circumference(circumference: Tensor, near_plane: Tensor, visible: Tensor) -> Tensor:
    """The part of a plane's cut the camera sees: circumference x visible near-plane share.

    Args:
        circumference: (*,) full circumferences, metres.
        near_plane: (*, M) bool, the model points within the band of the plane.
        visible: (*, M) bool visibility of the same model points.

    Returns:
        (*,) visible circumferences, metres; 0 for a plane with no near-plane points.
    """
    total = near_plane.sum(dim=-1)
    seen = (near_plane & visible).sum(dim=-1)
    share = seen.to(circumference.dtype) / total.clamp_min(1).to(circumference.dtype)
    return circumference * share

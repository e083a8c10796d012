"""Rotation axes: lines ``(point c, unit direction d)``, batched; metres, degrees.

A surface of revolution maps onto itself under every rotation about its axis, and every
one of its normal lines meets the axis: :func:`axis_from_normal_lines` finds the line that
best meets a set of normal lines, :func:`rotation_evidence` tests an axis on the observed
points (where rotated points land: on the surface, or in space the camera saw as empty),
:func:`axis_match_errors` compares axes for scoring. Work in a frame centred on each object
and pass the centroid where the camera frame is needed (the free-space test).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from symlit.geometry.planes import axis_angle_rotations, rotate_by_each
from symlit.geometry.symmetry import MirrorEvidence, depth_gaps, mirror_correspondences


def point_line_distance(points: Tensor, line_points: Tensor, directions: Tensor) -> Tensor:
    """Distance of points to lines.

    Args:
        points: (*, N, 3) metres.
        line_points: (*, 3) a point on each line; directions: (*, 3) unit directions.

    Returns:
        (*, N) metres.
    """
    offsets = points - line_points[..., None, :]
    along = (offsets * directions[..., None, :]).sum(-1, keepdim=True)
    return (offsets - along * directions[..., None, :]).norm(dim=-1)


def extent_along(points: Tensor, line_points: Tensor, directions: Tensor) -> Tensor:
    """(B, 2) the lowest and highest ``(p - c) . d`` of each object's points (B, N, 3) along
    its line ``(c, d)`` ((B, 3) each), metres."""
    along = ((points - line_points[:, None]) * directions[:, None]).sum(-1)
    return torch.stack([along.amin(dim=1), along.amax(dim=1)], dim=-1)


def axis_match_errors(
    pred_directions: Tensor,
    pred_points: Tensor,
    gt_directions: Tensor,
    gt_points: Tensor,
    gt_extent: Tensor,
) -> tuple[Tensor, Tensor]:
    """Angle and distance between predicted axes and the GT axis, measured at the object.

    The distance is the largest distance of the predicted line from the GT axis's segment
    over the object's extent, ``c + s d`` for ``s`` in ``gt_extent``: since the distance to
    a line is convex along a segment, the larger of the two ends'.

    Args:
        pred_directions, pred_points: (B, A, 3) predicted axes.
        gt_directions, gt_points: (B, 3) GT axes (unit directions).
        gt_extent: (B, 2) the object's extent along the GT axis from ``gt_points``, metres
            (lowest and highest ``(p - c) . d`` of its points).

    Returns:
        angles (B, A) in [0, 90] degrees (sign-free) and distances (B, A), metres.
    """
    directions = torch.nn.functional.normalize(pred_directions, dim=-1)
    cosine = (directions * gt_directions[:, None]).sum(-1).abs().clamp(max=1.0)
    angles = torch.rad2deg(torch.acos(cosine))
    ends = gt_points[:, None] + gt_extent[..., None] * gt_directions[:, None]  # (B, 2, 3)
    distance = point_line_distance(ends[:, None], pred_points, directions)  # (B, A, 2)
    return angles, distance.amax(dim=-1)


def normal_line_residuals(
    points: Tensor, normals: Tensor, axis_points: Tensor, axis_directions: Tensor
) -> Tensor:
    """How far each point's normal line misses each axis: ``|(p - c) . (n x d)|``, metres.

    The distance between the two lines times the sine of their angle: 0 when they meet or
    are parallel (the normals of a flat cap across the axis), the distance itself when
    they are perpendicular (the normals of a cylinder's side).

    Args:
        points: (B, N, 3) and normals: (B, N, 3) unit.
        axis_points, axis_directions: (B, H, 3).

    Returns:
        (B, H, N) metres.
    """
    crossed = torch.linalg.cross(normals[:, None], axis_directions[:, :, None])  # (B, H, N, 3)
    return ((points[:, None] - axis_points[:, :, None]) * crossed).sum(-1).abs()


def axis_from_normal_lines(
    points: Tensor, normals: Tensor, weights: Tensor, ridge: float = 1e-6
) -> tuple[Tensor, Tensor]:
    """The line that best meets the weighted normal lines, in closed form.

    A line with unit direction ``d`` and moment ``m = c x d`` meets the normal line of
    ``(p, n)`` (moment ``p x n``) when their reciprocal product ``d . (p x n) + n . m``
    vanishes. For a fixed ``d`` the least-squares ``m`` is linear; eliminating it leaves
    ``d^T S d`` with ``S`` the Schur complement ``A - B^T N^-1 B`` of the 6 x 6 normal
    equations, so ``d`` is ``S``'s smallest eigenvector. ``N`` (the normals' scatter) is
    singular on a cylinder's side (every normal is perpendicular to the axis): a ridge of
    ``ridge`` times its trace keeps ``m`` to the line nearest the origin.

    Args:
        points: (B, N, 3) object-centred, metres (the result is best conditioned there).
        normals: (B, N, 3) unit normals, either sign.
        weights: (B, H, N) non-negative weights of each hypothesis's lines.

    Returns:
        directions (B, H, 3) unit, and points (B, H, 3): the axis point closest to the
        origin.
    """
    moments = torch.linalg.cross(points, normals)  # (B, N, 3)
    w = weights[..., None]  # (B, H, N, 1)
    scatter_m = (w * moments[:, None]).transpose(-1, -2) @ moments[:, None]  # (B, H, 3, 3)
    scatter_nm = (w * normals[:, None]).transpose(-1, -2) @ moments[:, None]
    scatter_n = (w * normals[:, None]).transpose(-1, -2) @ normals[:, None]
    trace = scatter_n.diagonal(dim1=-2, dim2=-1).sum(-1).clamp_min(1e-12)
    eye = torch.eye(3, dtype=points.dtype, device=points.device)
    regularised = scatter_n + ridge * trace[..., None, None] * eye
    solved = torch.linalg.solve(regularised, scatter_nm)  # N^-1 B, (B, H, 3, 3)
    schur = scatter_m - scatter_nm.transpose(-1, -2) @ solved
    schur = 0.5 * (schur + schur.transpose(-1, -2))
    directions = torch.linalg.eigh(schur).eigenvectors[..., 0]  # (B, H, 3)
    moment = -(solved @ directions[..., None])[..., 0]  # m = -N^-1 B d
    moment = moment - (moment * directions).sum(-1, keepdim=True) * directions
    return directions, torch.linalg.cross(directions, moment)


def rotate_about_axes(
    points: Tensor, axis_points: Tensor, axis_directions: Tensor, angles: Sequence[float]
) -> Tensor:
    """Rotate points about each axis by each angle.

    ``R (x - c) + c = R x + (c - R c)``: the points are rotated by all of an item's
    rotations in one matrix product (:func:`symlit.geometry.rotate_by_each`).

    Args:
        points: (B, N, 3) metres, or unit vectors with ``axis_points`` zero.
        axis_points, axis_directions: (B, H, 3), unit directions.
        angles: R angles, degrees.

    Returns:
        (B, H, R, N, 3).
    """
    batch, hypotheses = axis_points.shape[:2]
    radians = torch.deg2rad(torch.tensor(list(angles), dtype=points.dtype, device=points.device))
    turns = axis_directions[:, :, None] * radians[:, None]  # (B, H, R, 3) axis x angle
    rotations = axis_angle_rotations(turns).reshape(batch, -1, 3, 3)  # (B, H R, 3, 3)
    centres = axis_points[:, :, None].expand_as(turns).reshape(batch, -1, 3)
    offsets = centres - (rotations @ centres[..., None])[..., 0]  # (B, H R, 3)
    rotated = rotate_by_each(points, rotations) + offsets[:, :, None]
    return rotated.reshape(batch, hypotheses, len(angles), -1, 3)


def rotation_evidence(
    points: Tensor,
    normals: Tensor,
    axis_points: Tensor,
    axis_directions: Tensor,
    angles: Sequence[float],
    match_distance: Tensor,
    correspondence_angle: float,
    free_space: tuple[Tensor, Tensor, Tensor, float] | None = None,
    sources: Tensor | None = None,
) -> MirrorEvidence:
    """What the frame says about axes: the rotated copies of the points, as
    :func:`symlit.geometry.mirror_evidence` for the reflections of planes.

    A point is informative when it lies more than ``match_distance`` from the axis (points
    on it rotate onto themselves). A rotated point is matched when its nearest observed
    point lies within ``match_distance`` with normals agreeing within
    ``correspondence_angle``; it violates the axis when it lands in space the camera saw as
    empty (more than the free-space margin in front of the depth at its pixel) and farther
    than that margin from every observed point: rotations carry an axis's position error
    to the silhouette, where the points just outside it see the background. A rotated point
    more than the margin behind the depth at its pixel is hidden: the frame cannot tell,
    and it counts in no share but ``informative``. Shares are over the informative points
    and all ``angles`` that are not hidden.

    Args:
        points: (B, N, 3) object-centred, metres; normals: (B, N, 3) unit.
        axis_points, axis_directions: (B, H, 3) object-centred axes.
        angles: rotation angles tested, degrees (avoid multiples of 90: a box's faces map
            onto each other by them).
        match_distance: (B,) metres.
        correspondence_angle: degrees.
        free_space: ``(centroids (B, 3), depth (B, H_img, W_img), intrinsics (B, 3, 3),
            margin)`` for the free-space test in the camera frame, or None to skip it.
        sources: optional (B, M) indices of the points rotated (all points are matched
            against).

    Returns:
        :class:`MirrorEvidence` with (B, H) shares.
    """
    if sources is not None:
        gather = sources[..., None].expand(-1, -1, 3)
        moved_points, moved_normals = points.gather(1, gather), normals.gather(1, gather)
    else:
        moved_points, moved_normals = points, normals
    batch, hypotheses = axis_points.shape[:2]
    count, turns = moved_points.shape[1], len(angles)
    rotated = rotate_about_axes(moved_points, axis_points, axis_directions, angles)
    rotated_normals = rotate_about_axes(
        moved_normals, torch.zeros_like(axis_points), axis_directions, angles
    )
    limit = match_distance[:, None, None]
    informative = point_line_distance(moved_points[:, None], axis_points, axis_directions) > limit
    searched = informative[:, :, None].expand(-1, -1, turns, -1).reshape(batch, -1, count)
    radius = float(match_distance.max())
    if free_space is not None:
        radius = max(radius, free_space[3])
    distance, _, agreement = mirror_correspondences(
        rotated.reshape(batch, -1, count, 3),
        rotated_normals.reshape(batch, -1, count, 3),
        points,
        normals,
        radius,
        searched,
    )
    matched = (
        searched & (distance <= limit) & (agreement >= math.cos(math.radians(correspondence_angle)))
    )
    checked = searched
    if free_space is not None:
        centroids, depth, intrinsics, margin = free_space
        gaps = depth_gaps(
            rotated.reshape(batch, -1, count, 3) + centroids[:, None, None], depth, intrinsics
        )
        violating = searched & (gaps < -margin) & (distance > margin)
        checked = searched & (matched | ~(gaps > margin))
    else:
        violating = torch.zeros_like(matched)
    per_axis = (batch, hypotheses, turns * count)
    informative_count = checked.reshape(per_axis).sum(-1).clamp_min(1).to(points.dtype)
    return MirrorEvidence(
        fit=matched.reshape(per_axis).sum(-1) / informative_count,
        violation=violating.reshape(per_axis).sum(-1) / informative_count,
        informative=informative.sum(-1).to(points.dtype) / count,
    )

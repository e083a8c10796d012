"""Reflective symmetry of observed point clouds: normals, symmetric fitting, evidence.

The geometry of Ecins et al.'s symmetric fitting (DESIGN.md section 4), batched over
objects ``B`` and plane hypotheses ``H``; used by the geometric baseline and by the
verification of the network's planes. Planes are ``(n, d)`` 4-vectors (see
:mod:`symlit.geometry.planes`); lengths in metres, angles in degrees. Work in a frame
centred on each object (offsets and rotations are then well conditioned) and pass the
centroid where the camera frame is needed (the free-space test).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from symlit.geometry.camera import project
from symlit.geometry.neighbours import knn_indices, nearest_neighbours
from symlit.geometry.planes import (
    plane_from_normal_point,
    principal_frame,
    reflect_normals,
    reflect_points,
    signed_distance,
    smallest_eigenvectors,
)
from symlit.geometry.visibility import plane_basis


def estimate_normals(points: Tensor, neighbours: int) -> tuple[Tensor, Tensor]:
    """Unit normals by PCA of each point's neighbourhood, and each cloud's point spacing.

    The neighbourhood is the point and its ``neighbours`` nearest others.

    Args:
        points: (B, N, 3), metres, N > ``neighbours``.
        neighbours: k.

    Returns:
        normals (B, N, 3), sign arbitrary; spacing (B,) median nearest-neighbour distance,
        metres.
    """
    index = knn_indices(points, neighbours).to(points.device)  # (B, N, k)
    rows = torch.arange(points.shape[0], device=points.device)[:, None, None]
    neighbourhood = torch.cat([points[:, :, None], points[rows, index]], dim=2)  # (B, N, k+1, 3)
    centred = neighbourhood - neighbourhood.mean(dim=2, keepdim=True)
    normals = smallest_eigenvectors(centred.transpose(-1, -2) @ centred)
    spacing = (neighbourhood[:, :, 1] - points).norm(dim=-1).median(dim=1).values
    return normals, spacing


def landing_distance(spacing: Tensor, match_spacing: float, min_distance: float) -> Tensor:
    """How near the surface a mirrored or rotated point must land to count as on it:
    ``match_spacing`` times the cloud's point spacing ``spacing`` (any shape, metres), at
    least ``min_distance`` (metres); the same shape as ``spacing``."""
    return torch.clamp(match_spacing * spacing, min=min_distance)


def depth_gaps(points: Tensor, depth: Tensor, intrinsics: Tensor) -> Tensor:
    """How far points lie behind the depth image: ``z`` minus the reading at their pixel.

    Args:
        points: (B, *, N, 3) camera frame, metres.
        depth: (B, H, W) metres, 0 where missing.
        intrinsics: (B, 3, 3) camera matrices of ``depth``.

    Returns:
        (B, *, N) metres (negative: in front of the observed surface); NaN where a point
        projects outside the image, onto a pixel without a reading, or lies behind the
        camera.
    """
    batch, height, width = depth.shape
    flat_points = points.reshape(batch, -1, 3)
    pixels = project(flat_points, intrinsics.to(points.dtype))
    pixels = pixels.nan_to_num(-1.0, -1.0, -1.0).round()
    columns, rows = pixels[..., 0], pixels[..., 1]
    inside = (flat_points[..., 2] > 0) & (columns >= 0) & (columns < width) & (rows >= 0)
    inside &= rows < height
    flat = (rows.clamp(0, height - 1) * width + columns.clamp(0, width - 1)).long()
    measured = depth.reshape(batch, -1).to(points.dtype).gather(1, flat)
    gaps = torch.where(inside & (measured > 0), flat_points[..., 2] - measured, torch.nan)
    return gaps.reshape(points.shape[:-1])


def free_space_violations(
    points: Tensor, depth: Tensor, intrinsics: Tensor, margin: float
) -> Tensor:
    """Whether points lie in space the camera saw as empty.

    A point contradicts the depth image when it projects inside the image onto a pixel
    with a reading and lies more than ``margin`` in front of it: the camera saw through it.

    Args:
        points: (B, *, N, 3) camera frame, metres.
        depth: (B, H, W) metres, 0 where missing.
        intrinsics: (B, 3, 3) camera matrices of ``depth``.
        margin: metres.

    Returns:
        (B, *, N) bool.
    """
    return depth_gaps(points, depth, intrinsics) < -margin


def principal_planes(points: Tensor) -> Tensor:
    """The three planes through each cloud's centroid normal to its principal axes.

    Args:
        points: (B, N, 3), metres.

    Returns:
        (B, 3, 4) planes, largest-variance axis first.
    """
    centroid = points.mean(dim=1)
    axes = principal_frame(points - centroid[:, None]).transpose(1, 2)  # one axis per row
    return plane_from_normal_point(axes, centroid[:, None].expand(-1, 3, -1))


def mirror_pair_planes(
    points: Tensor,
    normals: Tensor,
    samples: int,
    normal_angle: float,
    min_separation: float,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor]:
    """Planes proposed by random point pairs whose normals mirror each other.

    The pair ``(p_i, p_j)`` proposes the bisecting plane (normal ``p_i - p_j`` through the
    midpoint); it is kept when reflecting ``n_i`` about that plane gives ``+-n_j`` within
    ``normal_angle`` degrees and the points are at least ``min_separation`` metres apart.

    Args:
        points: (B, N, 3) the objects' points; normals: (B, N, 3) unit.
        samples: random pairs drawn per object.

    Returns:
        planes (B, S, 4), ``S = samples``, and (B, S) bool, the pairs kept.
    """
    batch, count, _ = points.shape
    shape = (batch, samples)
    first = torch.randint(count, shape, generator=generator, device=points.device)
    second = torch.randint(count, shape, generator=generator, device=points.device)
    rows = torch.arange(batch, device=points.device)[:, None]
    difference = points[rows, first] - points[rows, second]
    planes = plane_from_normal_point(difference, 0.5 * (points[rows, first] + points[rows, second]))
    mirrored = reflect_normals(normals[rows, first][..., None, :], planes)[..., 0, :]
    agreement = (mirrored * normals[rows, second]).sum(-1).abs()
    keep = (difference.norm(dim=-1) >= min_separation) & (
        agreement >= math.cos(math.radians(normal_angle))
    )
    return planes, keep


def mirror_correspondences(
    reflected: Tensor,
    reflected_normals: Tensor,
    points: Tensor,
    normals: Tensor,
    radius: float,
    searched: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Nearest observed point of each reflected point, and how well the normals agree.

    Args:
        reflected, reflected_normals: (B, H, M, 3) reflected points and normals.
        points: (B, N, 3) the observed points; normals: (B, N, 3) their unit normals.
        radius: search radius, metres (points beyond it have no match).
        searched: optional bool, (B, H) the hypotheses searched or (B, H, M) the reflected
            points searched (the others have no match).

    Returns:
        distance (B, H, M), inf beyond ``radius``; index (B, H, M) into N (any valid index
        beyond ``radius``); |cos| of the angle between each reflected normal and its
        match's (B, H, M).
    """
    batch, hypotheses, count, _ = reflected.shape
    valid = None
    if searched is not None:
        if searched.dim() == 2:
            searched = searched[..., None]
        valid = searched.expand(-1, -1, count).reshape(batch, -1)
    distance, index = nearest_neighbours(reflected.reshape(batch, -1, 3), points, radius, valid)
    matched_normals = normals.gather(1, index[..., None].expand(-1, -1, 3))
    agreement = (reflected_normals.reshape(batch, -1, 3) * matched_normals).sum(-1).abs()
    shape = (batch, hypotheses, count)
    return distance.view(shape), index.view(shape), agreement.view(shape)


def symmetric_fit(
    points: Tensor,
    normals: Tensor,
    planes: Tensor,
    sources: Tensor,
    radii: Sequence[float],
    correspondence_angle: float,
    normal_weight: float,
    mask: Tensor | None = None,
) -> Tensor:
    """Refine planes so that the reflected cloud lands on the observed one.

    Gauss-Newton on ``sum_i w_i [((S p_i - q_i) . n_qi)^2 + s^2 |S n_i - +-n_qi|^2]`` over
    the normal (two tangent angles) and offset of each plane, where ``S`` reflects about the
    plane, ``q_i`` is the nearest observed point of ``S p_i``, ``w_i`` keeps correspondences
    within the step's radius whose normals agree within ``correspondence_angle``, and
    ``s = normal_weight``. One step per radius.

    Args:
        points: (B, N, 3) object-centred, metres; normals: (B, N, 3) unit.
        planes: (B, H, 4) initial planes, object-centred.
        sources: (B, M) indices of the points reflected in every step.
        radii: correspondence radius of each step, metres.
        correspondence_angle: degrees.
        normal_weight: metres per unit of mirrored-normal residual.
        mask: optional (B, H) bool, the planes to refine (the others are returned as given).

    Returns:
        (B, H, 4) refined planes, unit normals.
    """
    batch = planes.shape[0]
    gather = sources[..., None].expand(-1, -1, 3)
    source_points = points.gather(1, gather)[:, None]  # (B, 1, M, 3)
    source_normals = normals.gather(1, gather)[:, None]
    min_agreement = math.cos(math.radians(correspondence_angle))
    scale2 = normal_weight**2
    eye3 = torch.eye(3, dtype=points.dtype, device=points.device)
    eye2 = torch.eye(2, dtype=points.dtype, device=points.device)
    rows = torch.arange(batch, device=points.device)[:, None, None]
    for radius in radii:
        plane_normals = planes[..., :3]  # (B, H, 3)
        reflected = reflect_points(source_points, planes)  # (B, H, M, 3)
        mirrored = reflect_normals(source_normals, planes)
        distance, index, agreement = mirror_correspondences(
            reflected, mirrored, points, normals, radius, mask
        )
        weight = ((distance <= radius) & (agreement >= min_agreement)).to(points.dtype)
        targets, target_normals = points[rows, index], normals[rows, index]  # (B, H, M, 3)
        offsets = signed_distance(source_points, planes)  # (B, H, M)
        basis = torch.stack(plane_basis(plane_normals), dim=-1)  # (B, H, 3, 2) tangents u, v

        # Point-to-plane residual r = (S p - q) . n_q and its Jacobian in (u, v, d).
        residual = ((reflected - targets) * target_normals).sum(-1)  # (B, H, M)
        normal_dot = (target_normals * plane_normals[..., None, :]).sum(-1)  # m . n_q
        gradient_m = -2.0 * (
            normal_dot[..., None] * source_points + offsets[..., None] * target_normals
        )  # (B, H, M, 3)
        jacobian = torch.cat([gradient_m @ basis, -2.0 * normal_dot[..., None]], dim=-1)

        # Mirrored-normal residual R = s (S n - sign n_q); with m . u = m . v = 0 its
        # Jacobian column along a tangent direction b is -2 s ((n . b) m + (m . n) b).
        sign = torch.sign((mirrored * target_normals).sum(-1, keepdim=True))
        normal_residual = mirrored - sign * target_normals  # (B, H, M, 3), unscaled
        source_dot = (source_normals * plane_normals[..., None, :]).sum(-1)  # m . n_i
        tangent_dot = source_normals @ basis  # (B, H, M, 2): n_i . u, n_i . v
        normal_hessian = (
            4.0
            * scale2
            * (
                (tangent_dot * weight[..., None]).transpose(-1, -2) @ tangent_dot
                + ((source_dot**2) * weight).sum(-1)[..., None, None] * eye2
            )
        )
        residual_m = (normal_residual * plane_normals[..., None, :]).sum(-1)  # m . R
        residual_b = normal_residual @ basis  # (B, H, M, 2): b . R
        normal_rhs = (
            -2.0
            * scale2
            * (
                (tangent_dot * (weight * residual_m)[..., None])
                + residual_b * (weight * source_dot)[..., None]
            ).sum(-2)
        )  # (B, H, 2)

        w = weight[..., None]
        hessian = (jacobian * w).transpose(-1, -2) @ jacobian  # (B, H, 3, 3)
        hessian[..., :2, :2] += normal_hessian
        rhs = (jacobian * (w * residual[..., None])).sum(-2)
        rhs[..., :2] += normal_rhs
        damping = 1e-9 + 1e-6 * hessian.diagonal(dim1=-2, dim2=-1).mean(-1)
        hessian = hessian + damping[..., None, None] * eye3
        step = -torch.linalg.solve(hessian, rhs[..., None])[..., 0]  # (B, H, 3)
        usable = (weight.sum(-1) >= 6)[..., None]
        step = torch.where(usable, step, torch.zeros_like(step))
        new_normals = plane_normals + (basis @ step[..., :2, None])[..., 0]
        norm = new_normals.norm(dim=-1, keepdim=True)
        planes = torch.cat([new_normals / norm, (planes[..., 3:] + step[..., 2:]) / norm], dim=-1)
    return planes


@dataclass
class MirrorEvidence:
    """What a frame says about planes of its objects (shares of each object's points).

    Attributes:
        fit: (B, H) share of the informative points whose reflection lands on the observed
            surface with a compatible normal.
        violation: (B, H) share of the informative points whose reflection lands, unmatched,
            in space the camera saw as empty.
        informative: (B, H) share of all points far enough from the plane to count.
    """

    fit: Tensor
    violation: Tensor
    informative: Tensor


def mirror_evidence(
    points: Tensor,
    normals: Tensor,
    planes: Tensor,
    match_distance: Tensor,
    correspondence_angle: float,
    valid: Tensor | None = None,
    free_space: tuple[Tensor, Tensor, Tensor, float] | None = None,
    sources: Tensor | None = None,
    hypothesis_mask: Tensor | None = None,
) -> MirrorEvidence:
    """Correspondence quality and occlusion consistency of planes.

    A point is informative when it lies more than ``match_distance`` from the plane (points
    near the plane match themselves whatever its normal). Its reflection is matched when
    its nearest observed point lies within ``match_distance`` with normals agreeing within
    ``correspondence_angle``.

    Args:
        points: (B, N, 3) object-centred, metres; normals: (B, N, 3) unit.
        planes: (B, H, 4) object-centred planes.
        match_distance: (B,) metres.
        correspondence_angle: degrees.
        valid: optional (B, N) bool, the points that count (all by default).
        free_space: ``(centroids (B, 3), depth (B, H_img, W_img), intrinsics (B, 3, 3),
            margin)`` for the free-space test in the camera frame, or None to skip it.
        sources: optional (B, M) indices of the points reflected (a sample of them: the
            shares are estimated on it; all points are matched against), all by default.
        hypothesis_mask: optional (B, H) bool, the planes tested (the others' shares are
            meaningless).
    """
    if sources is not None:
        gather = sources[..., None].expand(-1, -1, 3)
        reflected_points, reflected_normals = points.gather(1, gather), normals.gather(1, gather)
        if valid is not None:
            valid = valid.gather(1, sources)
    else:
        reflected_points, reflected_normals = points, normals
    reflected = reflect_points(reflected_points[:, None], planes)  # (B, H, M, 3)
    mirrored = reflect_normals(reflected_normals[:, None], planes)
    limit = match_distance[:, None, None]
    informative = signed_distance(reflected_points[:, None], planes).abs() > limit
    if valid is not None:
        informative &= valid[:, None]
    if hypothesis_mask is not None:
        informative &= hypothesis_mask[..., None]
    # Only informative points count: the others are not searched.
    distance, _, agreement = mirror_correspondences(
        reflected, mirrored, points, normals, float(match_distance.max()), informative
    )
    matched = (
        informative
        & (distance <= limit)
        & (agreement >= math.cos(math.radians(correspondence_angle)))
    )
    if free_space is not None:
        centroids, depth, intrinsics, margin = free_space
        violating = free_space_violations(
            reflected + centroids[:, None, None], depth, intrinsics, margin
        )
        violating &= informative & ~matched
    else:
        violating = torch.zeros_like(matched)
    counted = reflected.shape[2] if valid is None else valid.sum(1, keepdim=True).clamp_min(1)
    informative_count = informative.sum(-1).clamp_min(1).to(points.dtype)
    return MirrorEvidence(
        fit=matched.sum(-1) / informative_count,
        violation=violating.sum(-1) / informative_count,
        informative=informative.sum(-1).to(points.dtype) / counted,
    )

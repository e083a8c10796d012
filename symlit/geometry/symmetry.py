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
    normals = torch.linalg.eigh(centred.transpose(-1, -2) @ centred).eigenvectors[..., 0]
    spacing = (neighbourhood[:, :, 1] - points).norm(dim=-1).median(dim=1).values
    return normals, spacing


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
    batch, height, width = depth.shape
    flat_points = points.reshape(batch, -1, 3)
    pixels = project(flat_points, intrinsics.to(points.dtype))
    pixels = pixels.nan_to_num(-1.0, -1.0, -1.0).round()
    columns, rows = pixels[..., 0], pixels[..., 1]
    inside = (flat_points[..., 2] > 0) & (columns >= 0) & (columns < width) & (rows >= 0)
    inside &= rows < height
    flat = (rows.clamp(0, height - 1) * width + columns.clamp(0, width - 1)).long()
    measured = depth.reshape(batch, -1).to(points.dtype).gather(1, flat)
    violating = inside & (measured > 0) & (flat_points[..., 2] < measured - margin)
    return violating.reshape(points.shape[:-1])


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
) -> Tensor:
    """Planes proposed by random point pairs whose normals mirror each other.

    The pair ``(p_i, p_j)`` proposes the bisecting plane (normal ``p_i - p_j`` through the
    midpoint); it is kept when reflecting ``n_i`` about that plane gives ``+-n_j`` within
    ``normal_angle`` degrees and the points are at least ``min_separation`` metres apart.

    Args:
        points: (N, 3) one object's points; normals: (N, 3) unit.
        samples: random pairs drawn.

    Returns:
        (P, 4) planes, P <= ``samples``.
    """
    count = points.shape[0]
    first = torch.randint(count, (samples,), generator=generator, device=points.device)
    second = torch.randint(count, (samples,), generator=generator, device=points.device)
    difference = points[first] - points[second]
    planes = plane_from_normal_point(difference, 0.5 * (points[first] + points[second]))
    mirrored = reflect_normals(normals[first][:, None], planes)[:, 0]
    agreement = (mirrored * normals[second]).sum(-1).abs()
    keep = (difference.norm(dim=-1) >= min_separation) & (
        agreement >= math.cos(math.radians(normal_angle))
    )
    return planes[keep]


def same_plane(first: Tensor, second: Tensor, angle: float, distance: float) -> Tensor:
    """Whether planes coincide up to sign, offsets compared at the origin.

    Use in a frame centred on the object, so that the offsets are distances from it.

    Args:
        first: (*, A, 4), second: (*, B, 4) planes with unit normals.
        angle: degrees; distance: metres.

    Returns:
        (*, A, B) bool.
    """
    cosine = first[..., :3] @ second[..., :3].transpose(-1, -2)  # (*, A, B)
    sign = torch.where(cosine >= 0, 1.0, -1.0).to(first.dtype)
    offsets = (first[..., :, None, 3] - sign * second[..., None, :, 3]).abs()
    return (cosine.abs() >= math.cos(math.radians(angle))) & (offsets <= distance)


def plane_modes(planes: Tensor, count: int, angle: float, distance: float) -> Tensor:
    """The ``count`` most voted-for planes: greedy mode seeking with suppression.

    Each plane votes for every plane it coincides with (:func:`same_plane`); the most voted
    one is averaged with its voters (signs aligned) and they are removed, ``count`` times.

    Args:
        planes: (P, 4) unit-normal planes in an object-centred frame.

    Returns:
        (K, 4) with K <= ``count``, most votes first.
    """
    if planes.shape[0] == 0:
        return planes
    neighbours = same_plane(planes, planes, angle, distance)
    remaining = torch.ones(planes.shape[0], dtype=torch.bool, device=planes.device)
    # Votes among the remaining planes, updated as voters are removed (O(P^2) in all).
    votes = neighbours.sum(1)
    modes = []
    for _ in range(count):
        masked = torch.where(remaining, votes, torch.full_like(votes, -1))
        best = int(masked.argmax())
        if masked[best] <= 0:
            break
        members = neighbours[best] & remaining
        sign = torch.where(planes[members, :3] @ planes[best, :3] >= 0, 1.0, -1.0)
        mean = (planes[members] * sign[:, None].to(planes.dtype)).mean(0)
        norm = mean[:3].norm().clamp_min(1e-12)
        modes.append(mean / norm)
        remaining &= ~members
        votes = votes - neighbours[members].sum(0)  # same_plane is symmetric
    return torch.stack(modes)


def mirror_correspondences(
    reflected: Tensor, reflected_normals: Tensor, points: Tensor, normals: Tensor, radius: float
) -> tuple[Tensor, Tensor, Tensor]:
    """Nearest observed point of each reflected point, and how well the normals agree.

    Args:
        reflected, reflected_normals: (B, H, M, 3) reflected points and normals.
        points: (B, N, 3) the observed points; normals: (B, N, 3) their unit normals.
        radius: search radius, metres (points beyond it have no match).

    Returns:
        distance (B, H, M), inf beyond ``radius``; index (B, H, M) into N (any valid index
        beyond ``radius``); |cos| of the angle between each reflected normal and its
        match's (B, H, M).
    """
    batch, hypotheses, count, _ = reflected.shape
    distance, index = nearest_neighbours(reflected.reshape(batch, -1, 3), points, radius)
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
            reflected, mirrored, points, normals, radius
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
    """
    reflected = reflect_points(points[:, None], planes)  # (B, H, N, 3)
    mirrored = reflect_normals(normals[:, None], planes)
    radius = float(match_distance.max())
    distance, _, agreement = mirror_correspondences(reflected, mirrored, points, normals, radius)
    limit = match_distance[:, None, None]
    informative = signed_distance(points[:, None], planes).abs() > limit
    if valid is not None:
        informative &= valid[:, None]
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
    counted = points.shape[1] if valid is None else valid.sum(1, keepdim=True).clamp_min(1)
    informative_count = informative.sum(-1).clamp_min(1).to(points.dtype)
    return MirrorEvidence(
        fit=matched.sum(-1) / informative_count,
        violation=violating.sum(-1) / informative_count,
        informative=informative.sum(-1).to(points.dtype) / counted,
    )

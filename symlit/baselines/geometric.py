"""Geometric baseline: reflective planes by symmetric fitting, after Ecins et al.

A reimplementation of the approach of Ecins, Fermüller and Aloimonos ("Detecting
reflectional symmetries in 3D data through symmetrical fitting", ICCV-W 2017; "Seeing
behind the scene", IROS 2018), DESIGN.md section 4. No learning; per object:

1. estimate point normals by local PCA (sign-free);
2. hypotheses: the three planes through the centroid normal to the principal axes, and the
   modes of the planes proposed by random point pairs whose normals mirror each other
   (Hough-style voting in plane space);
3. refine every hypothesis by symmetric fitting: reflect the points, match each to its
   nearest observed point with a compatible normal, and take a Gauss-Newton step on the
   point-to-plane residuals of the reflected points plus the mirrored-normal residuals;
   repeat with a shrinking correspondence radius;
4. score each plane: ``fit`` is the share of the informative points (those far enough from
   the plane that their reflection moves them) whose reflection lands on the observed
   surface with a compatible normal; ``violation`` is the share whose reflection lands in
   space the camera saw as empty (in front of the measured depth at its pixel);
   ``confidence = clip(fit - violation_weight * violation, 0, 1)``;
5. merge near-duplicates and planes oblique to a more confident one (see
   :func:`suppress_duplicates`), and keep the best ``max_planes``.

All computation is in a frame centred on the object's centroid, so that plane offsets and
rotations are well conditioned; planes are returned in the camera frame. Every function
works on tensors of one object, batched over plane hypotheses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
from scipy.spatial import cKDTree
from torch import Tensor

from symlit.geometry import (
    normal_angle_deg,
    plane_basis,
    plane_from_normal_point,
    principal_frame,
    project,
    reflect_normals,
    reflect_points,
    signed_distance,
)
from symlit.inference import FusedPlanes


@dataclass(frozen=True)
class GeometricConfig:
    """Parameters of the geometric detector (the values live in ``conf/baseline/geometric.yaml``).

    Attributes:
        num_points: points per object, a random subset of its pixels.
        normal_neighbours: neighbours of the local PCA normal estimate.
        pair_samples: random point pairs proposing mirror planes.
        pair_normal_angle: a pair's normals must mirror each other this well, degrees.
        min_pair_separation: closer pairs propose no plane, metres.
        pair_hypotheses: modes of the pair planes kept as hypotheses.
        cluster_angle: planes closer than this (degrees) ...
        cluster_distance: ... and this (metres, offsets at the centroid) are the same plane
            when voting for modes.
        refine_points: points reflected in each fitting step (a random subset).
        refine_iterations: Gauss-Newton steps of the symmetric fit.
        polish_iterations: steps with every point at the final radius, for the planes kept.
        correspondence_start: correspondence radius of the first step, metres ...
        correspondence_end: ... shrinking linearly to this one, metres.
        correspondence_angle: a correspondence's normals must agree this well, degrees.
        normal_weight: metres per unit of mirrored-normal residual in the fit.
        match_spacing: a reflected point lands on the surface when its nearest observed
            point is within this many times the cloud's median point spacing ...
        min_match_distance: ... and at least this distance, metres.
        free_space_margin: a reflected point this far (metres) in front of the measured
            depth at its pixel contradicts the plane.
        violation_weight: weight of the contradicting share in the confidence.
        min_informative: planes with fewer informative points (share of all) score 0.
        merge_angle: detections closer than this (degrees) ...
        merge_distance: ... and this (metres) are merged.
        orthogonal_tolerance: kept planes are perpendicular to each other within this,
            degrees (see :func:`suppress_duplicates`); 90 keeps oblique planes too.
        max_planes: planes returned per object.
    """

    num_points: int
    normal_neighbours: int
    pair_samples: int
    pair_normal_angle: float
    min_pair_separation: float
    pair_hypotheses: int
    cluster_angle: float
    cluster_distance: float
    refine_points: int
    refine_iterations: int
    polish_iterations: int
    correspondence_start: float
    correspondence_end: float
    correspondence_angle: float
    normal_weight: float
    match_spacing: float
    min_match_distance: float
    free_space_margin: float
    violation_weight: float
    min_informative: float
    merge_angle: float
    merge_distance: float
    orthogonal_tolerance: float
    max_planes: int


@dataclass
class PlaneScores:
    """Evidence for a batch of planes of one object.

    Attributes:
        fit: (H,) share of informative points whose reflection lands on the surface.
        violation: (H,) share whose reflection lands in observed free space.
        informative: (H,) share of all points far enough from the plane to count.
        confidence: (H,) in [0, 1].
    """

    fit: Tensor
    violation: Tensor
    informative: Tensor
    confidence: Tensor


def estimate_normals(points: Tensor, neighbours: int) -> tuple[Tensor, Tensor]:
    """Unit normals by PCA of each point's neighbourhood, and the cloud's point spacing.

    Args:
        points: (N, 3), metres, N > ``neighbours``.
        neighbours: k nearest neighbours (besides the point itself).

    Returns:
        normals (N, 3), sign arbitrary; spacing () median nearest-neighbour distance, metres.
    """
    k = min(neighbours + 1, points.shape[0])
    distances, index = torch.cdist(points, points).topk(k, dim=1, largest=False)
    neighbourhood = points[index]  # (N, k, 3)
    centred = neighbourhood - neighbourhood.mean(dim=1, keepdim=True)
    normals = torch.linalg.eigh(centred.transpose(1, 2) @ centred).eigenvectors[..., 0]
    return normals, distances[:, 1].median()


def principal_planes(points: Tensor) -> Tensor:
    """The three planes through the centroid normal to the principal axes.

    Args:
        points: (N, 3).

    Returns:
        (3, 4) planes ``(n, d)``, largest-variance axis first.
    """
    centroid = points.mean(dim=0)
    axes = principal_frame((points - centroid)[None])[0].T  # (3, 3), one axis per row
    return plane_from_normal_point(axes, centroid.expand(3, 3))


def mirror_pair_planes(
    points: Tensor, normals: Tensor, config: GeometricConfig, generator: torch.Generator | None
) -> Tensor:
    """Planes proposed by random point pairs whose normals mirror each other.

    The pair ``(p_i, p_j)`` proposes the bisecting plane (normal ``p_i - p_j`` through the
    midpoint); it is kept when reflecting ``n_i`` about that plane gives ``+-n_j`` within
    ``pair_normal_angle`` and the points are at least ``min_pair_separation`` apart.

    Args:
        points: (N, 3); normals: (N, 3) unit.

    Returns:
        (P, 4) planes, P <= ``pair_samples``.
    """
    count = points.shape[0]
    first = torch.randint(count, (config.pair_samples,), generator=generator)
    second = torch.randint(count, (config.pair_samples,), generator=generator)
    difference = points[first] - points[second]
    planes = plane_from_normal_point(difference, 0.5 * (points[first] + points[second]))
    mirrored = reflect_normals(normals[first][:, None], planes)[:, 0]
    agreement = (mirrored * normals[second]).sum(-1).abs()
    keep = (difference.norm(dim=-1) >= config.min_pair_separation) & (
        agreement >= math.cos(math.radians(config.pair_normal_angle))
    )
    return planes[keep]


def same_plane(first: Tensor, second: Tensor, angle: float, distance: float) -> Tensor:
    """Whether planes coincide up to sign, offsets compared at the origin.

    Use in a frame centred on the object, so that the offsets are distances from it.

    Args:
        first: (A, 4), second: (B, 4) planes with unit normals.
        angle: degrees; distance: metres.

    Returns:
        (A, B) bool.
    """
    cosine = first[:, :3] @ second[:, :3].T  # (A, B)
    sign = torch.where(cosine >= 0, 1.0, -1.0).to(first.dtype)
    offsets = (first[:, None, 3] - sign * second[None, :, 3]).abs()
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
    remaining = torch.ones(planes.shape[0], dtype=torch.bool)
    modes = []
    for _ in range(count):
        votes = (neighbours & remaining[None]).sum(1)
        votes = torch.where(remaining, votes, torch.full_like(votes, -1))
        best = int(votes.argmax())
        if votes[best] <= 0:
            break
        members = neighbours[best] & remaining
        sign = torch.where(planes[members, :3] @ planes[best, :3] >= 0, 1.0, -1.0)
        mean = (planes[members] * sign[:, None].to(planes.dtype)).mean(0)
        norm = mean[:3].norm().clamp_min(1e-12)
        modes.append(mean / norm)
        remaining &= ~members
    return torch.stack(modes)


def _correspondences(
    reflected: Tensor,
    reflected_normals: Tensor,
    tree: cKDTree,
    normals: Tensor,
    radius: float,
) -> tuple[Tensor, Tensor, Tensor]:
    """Nearest observed point of each reflected point, and how well the normals agree.

    Args:
        reflected, reflected_normals: (H, M, 3); tree: k-d tree of the observed points
            (N, 3); normals: (N, 3) their normals.
        radius: search radius, metres (the search stops there: far points cost nothing).

    Returns:
        distance (H, M), inf beyond ``radius``; index (H, M) into the observed points (any
        valid index beyond ``radius``); |cos| of the angle between each reflected normal
        and its match's (H, M).
    """
    queries = reflected.reshape(-1, 3).numpy()
    distance, index = tree.query(queries, k=1, distance_upper_bound=radius)
    distance = torch.from_numpy(distance).to(reflected.dtype).reshape(reflected.shape[:2])
    index = torch.from_numpy(index).reshape(reflected.shape[:2]).clamp_max(normals.shape[0] - 1)
    agreement = (reflected_normals * normals[index]).sum(-1).abs()
    return distance, index, agreement


def symmetric_fit(
    points: Tensor,
    normals: Tensor,
    planes: Tensor,
    config: GeometricConfig,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Refine planes so that the reflected cloud lands on the observed one.

    Gauss-Newton on ``sum_i w_i [((S p_i - q_i) . n_qi)^2 + s^2 |S n_i - +-n_qi|^2]`` over
    the normal (two tangent angles) and offset of each plane, where ``S`` reflects about the
    plane, ``q_i`` is the nearest observed point of ``S p_i``, ``w_i`` keeps correspondences
    within the current radius whose normals agree, and ``s = normal_weight``.

    Args:
        points: (N, 3) object-centred, metres; normals: (N, 3) unit.
        planes: (H, 4) initial planes (object-centred frame).
        config: parameters.
        generator: draws the subset of reflected points.

    Returns:
        (H, 4) refined planes, unit normals.
    """
    count = points.shape[0]
    sources = torch.randperm(count, generator=generator)[: config.refine_points]
    source_points, source_normals = points[sources], normals[sources]
    min_agreement = math.cos(math.radians(config.correspondence_angle))
    radii = torch.linspace(
        config.correspondence_start, config.correspondence_end, config.refine_iterations
    )
    eye = torch.eye(3, dtype=points.dtype)
    tree = cKDTree(points.numpy())
    for radius in radii.tolist():
        plane_normals = planes[:, :3]  # (H, 3)
        reflected = reflect_points(source_points[None], planes)  # (H, M, 3)
        mirrored = reflect_normals(source_normals[None], planes)
        distance, index, agreement = _correspondences(reflected, mirrored, tree, normals, radius)
        weight = ((distance <= radius) & (agreement >= min_agreement)).to(points.dtype)
        targets, target_normals = points[index], normals[index]  # (H, M, 3)
        offsets = signed_distance(source_points[None], planes)  # (H, M)

        basis = torch.stack(plane_basis(plane_normals), dim=-1)  # (H, 3, 2) tangents u, v

        # Point-to-plane residual r = (S p - q) . n_q and its Jacobian in (u, v, d).
        residual = ((reflected - targets) * target_normals).sum(-1)  # (H, M)
        normal_dot = (target_normals * plane_normals[:, None]).sum(-1)  # m . n_q
        gradient_m = -2.0 * (
            normal_dot[..., None] * source_points[None] + offsets[..., None] * target_normals
        )  # (H, M, 3)
        jacobian = torch.cat([gradient_m @ basis, -2.0 * normal_dot[..., None]], dim=-1)

        # Mirrored-normal residual R = s (S n - sign n_q); with m . u = m . v = 0 its
        # Jacobian column along a tangent direction b is -2 s ((n . b) m + (m . n) b).
        sign = torch.sign((mirrored * target_normals).sum(-1, keepdim=True))
        normal_residual = mirrored - sign * target_normals  # (H, M, 3), unscaled
        source_dot = (source_normals[None] * plane_normals[:, None]).sum(-1)  # m . n_i
        tangent_dot = source_normals[None] @ basis  # (H, M, 2): n_i . u, n_i . v
        scale2 = config.normal_weight**2
        normal_hessian = (
            4.0
            * scale2
            * (
                torch.einsum("hma,hmb,hm->hab", tangent_dot, tangent_dot, weight)
                + ((source_dot**2) * weight).sum(1)[:, None, None]
                * torch.eye(2, dtype=points.dtype)
            )
        )
        residual_m = (normal_residual * plane_normals[:, None]).sum(-1)  # m . R
        residual_b = normal_residual @ basis  # (H, M, 2): b . R
        normal_rhs = (
            -2.0
            * scale2
            * (
                (tangent_dot * (weight * residual_m)[..., None])
                + residual_b * (weight * source_dot)[..., None]
            ).sum(1)
        )  # (H, 2)

        w = weight[..., None]
        hessian = (jacobian * w).transpose(1, 2) @ jacobian  # (H, 3, 3)
        hessian[:, :2, :2] += normal_hessian
        rhs = (jacobian * (w * residual[..., None])).sum(1)
        rhs[:, :2] += normal_rhs
        damping = 1e-9 + 1e-6 * hessian.diagonal(dim1=1, dim2=2).mean(-1)
        hessian = hessian + damping[:, None, None] * eye
        step = -torch.linalg.solve(hessian, rhs[..., None])[..., 0]  # (H, 3)
        usable = (weight.sum(1) >= 6)[:, None]
        step = torch.where(usable, step, torch.zeros_like(step))
        new_normals = plane_normals + (basis @ step[:, :2, None])[..., 0]
        norm = new_normals.norm(dim=-1, keepdim=True)
        planes = torch.cat([new_normals / norm, (planes[:, 3:] + step[:, 2:]) / norm], dim=-1)
    return planes


def free_space_violations(
    points: Tensor, depth: Tensor, intrinsics: Tensor, margin: float
) -> Tensor:
    """Whether points lie in space the camera saw as empty.

    A point contradicts the depth image when it projects inside the image onto a pixel
    with a reading and lies more than ``margin`` in front of it: the camera saw through it.

    Args:
        points: (*, N, 3) camera frame, metres.
        depth: (H, W) metres, 0 where missing.
        intrinsics: (3, 3).
        margin: metres.

    Returns:
        (*, N) bool.
    """
    height, width = depth.shape
    pixels = project(points, intrinsics.to(points.dtype)).nan_to_num(-1.0, -1.0, -1.0).round()
    columns, rows = pixels[..., 0], pixels[..., 1]
    inside = (points[..., 2] > 0) & (columns >= 0) & (columns < width) & (rows >= 0)
    inside &= rows < height
    flat = (rows.clamp(0, height - 1) * width + columns.clamp(0, width - 1)).long()
    measured = depth.reshape(-1).to(points.dtype)[flat]
    return inside & (measured > 0) & (points[..., 2] < measured - margin)


def score_planes(
    points: Tensor,
    normals: Tensor,
    spacing: Tensor,
    planes: Tensor,
    config: GeometricConfig,
    centroid: Tensor,
    depth: Tensor | None = None,
    intrinsics: Tensor | None = None,
) -> PlaneScores:
    """Correspondence quality and occlusion consistency of planes (module docstring, 4).

    A point is informative when its reflection moves it by more than twice the match
    distance (points near the plane match themselves whatever its normal).

    Args:
        points: (N, 3) object-centred, metres; normals: (N, 3) unit.
        spacing: () median point spacing of the cloud, metres.
        planes: (H, 4) object-centred planes.
        config: parameters.
        centroid: (3,) the object's centroid in the camera frame (to test free space).
        depth: (H_img, W_img) metres, or None (no free-space test, e.g. complete models).
        intrinsics: (3, 3), with ``depth``.
    """
    match_distance = max(config.min_match_distance, config.match_spacing * float(spacing))
    reflected = reflect_points(points[None], planes)
    mirrored = reflect_normals(normals[None], planes)
    distance, _, agreement = _correspondences(
        reflected, mirrored, cKDTree(points.numpy()), normals, match_distance
    )
    informative = signed_distance(points[None], planes).abs() > match_distance
    matched = (
        informative
        & (distance <= match_distance)
        & (agreement >= math.cos(math.radians(config.correspondence_angle)))
    )
    if depth is not None and intrinsics is not None:
        violating = free_space_violations(
            reflected + centroid, depth, intrinsics, config.free_space_margin
        )
        violating &= informative & ~matched
    else:
        violating = torch.zeros_like(matched)
    informative_count = informative.sum(1).clamp_min(1).to(points.dtype)
    fit = matched.sum(1) / informative_count
    violation = violating.sum(1) / informative_count
    informative_share = informative.sum(1).to(points.dtype) / points.shape[0]
    confidence = (fit - config.violation_weight * violation).clamp(0.0, 1.0)
    confidence = torch.where(
        informative_share >= config.min_informative, confidence, torch.zeros_like(confidence)
    )
    return PlaneScores(fit, violation, informative_share, confidence)


def suppress_duplicates(planes: Tensor, confidence: Tensor, config: GeometricConfig) -> list[int]:
    """Indices of the planes to keep, most confident first, at most ``max_planes``.

    A plane is kept when its confidence is > 0, it is no near-duplicate (``merge_angle``,
    ``merge_distance``) of a more confident kept plane, and it is within
    ``orthogonal_tolerance`` of perpendicular to every one of them. The last rule is what a
    bounded object allows: two mirror planes at an oblique angle compose to a rotation of
    another order than 2, so they belong to a continuum of planes around an axis (a surface
    of revolution), which is reported by its most confident plane; 90 degrees disables it.

    Args:
        planes: (H, 4) object-centred planes; confidence: (H,).
    """
    duplicates = same_plane(planes, planes, config.merge_angle, config.merge_distance)
    angles = normal_angle_deg(planes[:, None, :3], planes[None, :, :3])
    duplicates |= angles < 90.0 - config.orthogonal_tolerance
    duplicates.fill_diagonal_(False)
    kept: list[int] = []
    for index in confidence.argsort(descending=True).tolist():
        if len(kept) == config.max_planes or confidence[index] <= 0:
            break
        if not duplicates[index, kept].any():
            kept.append(index)
    return kept


def detect_planes(
    points: Tensor,
    config: GeometricConfig,
    depth: Tensor | None = None,
    intrinsics: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> FusedPlanes:
    """Reflective planes of one object's points, most confident first.

    Args:
        points: (N, 3) the object's observed (or complete) points, camera frame, metres.
        config: parameters.
        depth: (H, W) the frame's depth image, metres (0 where missing), for the
            occlusion-consistency score; None skips that test.
        intrinsics: (3, 3) camera matrix of ``depth``.
        generator: seeds the random pairs and subsets (CPU).

    Returns:
        :class:`FusedPlanes` with a batch of one object and ``max_planes`` slots: planes
        through the projection of the centroid, confidences in [0, 1].
    """
    dtype = torch.float32
    points = points.to(dtype)
    slots = config.max_planes
    empty = FusedPlanes(
        torch.zeros(1, slots, 3, dtype=dtype),
        torch.zeros(1, slots, 3, dtype=dtype),
        torch.zeros(1, slots, dtype=dtype),
        torch.zeros(1, slots, dtype=torch.bool),
    )
    if points.shape[0] <= config.normal_neighbours:
        return empty
    if points.shape[0] > config.num_points:
        points = points[torch.randperm(points.shape[0], generator=generator)[: config.num_points]]
    centroid = points.mean(dim=0)
    centred = points - centroid
    normals, spacing = estimate_normals(centred, config.normal_neighbours)

    pair_planes = mirror_pair_planes(centred, normals, config, generator)
    hypotheses = torch.cat(
        [
            principal_planes(centred),
            plane_modes(
                pair_planes, config.pair_hypotheses, config.cluster_angle, config.cluster_distance
            ),
        ]
    )
    planes = symmetric_fit(centred, normals, hypotheses, config, generator)
    scores = score_planes(centred, normals, spacing, planes, config, centroid, depth, intrinsics)

    kept = suppress_duplicates(planes, scores.confidence, config)
    if not kept:
        return empty
    # Polish the survivors with every point at the final radius, score and merge again.
    polish = replace(
        config,
        refine_points=centred.shape[0],
        refine_iterations=config.polish_iterations,
        correspondence_start=config.correspondence_end,
    )
    planes = symmetric_fit(centred, normals, planes[kept], polish, generator)
    confidence = score_planes(
        centred, normals, spacing, planes, config, centroid, depth, intrinsics
    ).confidence
    kept = suppress_duplicates(planes, confidence, config)
    planes, confidence = planes[kept], confidence[kept]
    result = empty
    result.normals[0, : len(kept)] = planes[:, :3]
    # The plane point closest to the centroid, camera frame.
    result.points[0, : len(kept)] = centroid - planes[:, 3:] * planes[:, :3]
    result.confidence[0, : len(kept)] = confidence
    result.mask[0, : len(kept)] = True
    return result

"""Three-step RANSAC: fuse point-wise plane votes into planes with confidences.

Batched over objects (CPU or GPU), after DESIGN.md section 4. Each confident point proposes
the plane through itself with its predicted normal; per object and per round:

1. keep points with ``P > max(floor, mix * max P + (1 - mix) * mean P)``; draw
   ``hypotheses`` of them at random and keep the proposal with the most support (points
   within ``inlier_distance`` of its plane whose normals lie within ``vote_distance`` (L1,
   sign-free) of its normal; ties broken by the count within ``loose_distance``);
2. the remaining points whose normals lie within ``vote_distance`` form ``Vote(C)``;
3. refine the plane on ``Vote(C)``: a closed-form fit that minimises the squared
   point-plane distances of the inliers plus the disagreement with their predicted
   normals (smallest eigenvector of ``A - lambda M``, a few re-weighting rounds, see
   :func:`refine_planes`), score it by the share of ``Vote(C)`` it covers minus
   ``deviation_penalty`` times the mean absolute difference of their normals' components
   from the plane's (the sign-free L1 distance / 3, averaged over ``Vote(C)``, as in the
   authors' code), clipped at 0; then remove the points whose normals lie within
   ``removal_distance`` of the plane's.

Rounds repeat while at least ``min_points`` points remain, up to ``max_planes`` planes; a
plane with fewer than ``min_votes`` votes is dropped (a fit to a handful of points covers
them trivially and would score high).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from symlit.detections import FusedPlanes
from symlit.geometry import sign_invariant_l1


@dataclass(frozen=True)
class RansacConfig:
    """Thresholds of the fusion (the values live in ``conf/ransac/paper.yaml``: the paper
    authors' and, for the refit the paper leaves open, symlit's; see the module docstring)."""

    confidence_floor: float
    confidence_mix: float
    hypotheses: int
    inlier_distance: float
    loose_distance: float
    vote_distance: float
    removal_distance: float
    deviation_penalty: float
    min_points: int
    min_votes: int
    max_planes: int
    refine_iterations: int
    refine_distance: float
    normal_scale: float


def _plane_distance(points: Tensor, normals: Tensor, centres: Tensor) -> Tensor:
    """|n . (p - c)|: points (B, N, 3), normals / centres (B, H, 3) -> (B, H, N)."""
    offsets = (normals * centres).sum(-1, keepdim=True)  # (B, H, 1)
    return (normals @ points.transpose(1, 2) - offsets).abs()


def _normal_distance(first: Tensor, second: Tensor) -> Tensor:
    """Sign-free L1 distance between all pairs: (B, H, 3), (B, N, 3) -> (B, H, N)."""
    return torch.minimum(torch.cdist(first, second, p=1), torch.cdist(-first, second, p=1))


def refine_planes(
    points: Tensor,
    normals: Tensor,
    members: Tensor,
    initial_normals: Tensor,
    initial_points: Tensor,
    config: RansacConfig,
) -> tuple[Tensor, Tensor]:
    """Fit planes to their voting points and predicted normals, in closed form.

    Over the voting points within ``refine_distance`` of the current plane, minimises
    ``sum_i (n . (p_i - c))^2 + s^2 sin^2(angle(n, n_i))`` with ``s = normal_scale``: each
    point costs its squared distance plus its normal's disagreement at the scale ``s``, so a
    plane supported by nearly collinear points (the cut of a plane through a flat face) is
    still fixed by the predicted normals. Since ``sin^2 = 1 - (n . n_i)^2``, the minimiser is
    the smallest eigenvector of ``A - s^2 M`` (``A`` the scatter of the points about their
    centroid ``c``, ``M`` that of the normals). The fit is repeated with the points near the
    refined plane. Where a plane cuts a flat face, its votes within ``refine_distance`` ``w``
    form a band on the face: their scatter along the plane's normal is ``w^2 / 3`` per point,
    along the face's normal about 0, so ``s`` must exceed ``w / sqrt(3)`` or the fit turns to
    the face's normal.

    Args:
        points: (B, N, 3), metres.
        normals: (B, N, 3) predicted unit normals.
        members: (B, N) bool, ``Vote(C)`` of each object's current plane.
        initial_normals: (B, 3) and initial_points: (B, 3), the plane being refined.
        config: thresholds.

    Returns:
        refined unit normals (B, 3) and points (B, 3).
    """
    plane_normal, plane_point = initial_normals, initial_points
    for _ in range(config.refine_iterations):
        distance = ((points - plane_point[:, None]) * plane_normal[:, None]).sum(-1).abs()
        weight = (members & (distance <= config.refine_distance)).to(points.dtype)
        total = weight.sum(1, keepdim=True).clamp_min(1e-9)
        centroid = (weight[..., None] * points).sum(1) / total
        offsets = (points - centroid[:, None]) * weight[..., None].sqrt()
        scatter = offsets.transpose(1, 2) @ offsets  # (B, 3, 3)
        weighted_normals = normals * weight[..., None].sqrt()
        normal_scatter = weighted_normals.transpose(1, 2) @ weighted_normals
        problem = scatter - (config.normal_scale**2) * normal_scatter
        eigenvectors = torch.linalg.eigh(problem).eigenvectors
        fitted = eigenvectors[..., 0]
        fitted = fitted * torch.sign((fitted * plane_normal).sum(-1, keepdim=True) + 1e-12)
        usable = (weight.sum(1) >= 3)[:, None]
        plane_normal = torch.where(usable, fitted, plane_normal)
        plane_point = torch.where(usable, centroid, plane_point)
    return plane_normal, plane_point


def candidate_points(
    confidence: Tensor, config: RansacConfig, valid: Tensor | None = None
) -> Tensor:
    """Step 1's candidates: ``P > max(floor, mix * max P + (1 - mix) * mean P)`` per object.

    Args:
        confidence: (B, N) on-plane probabilities.
        config: thresholds.
        valid: optional (B, N) bool, real points (the others are never candidates).

    Returns:
        (B, N) bool.
    """
    if valid is None:
        valid = torch.ones_like(confidence, dtype=torch.bool)
    masked = torch.where(valid, confidence, torch.zeros_like(confidence))
    mean = masked.sum(1) / valid.sum(1).clamp_min(1)
    largest = torch.where(valid, confidence, torch.full_like(confidence, -1.0)).amax(1)
    threshold = torch.clamp(
        config.confidence_mix * largest + (1 - config.confidence_mix) * mean,
        min=config.confidence_floor,
    )
    return valid & (confidence > threshold[:, None])


def fuse_planes(
    points: Tensor,
    confidence: Tensor,
    normals: Tensor,
    config: RansacConfig,
    valid: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> FusedPlanes:
    """Three-step RANSAC over a batch of objects (see the module docstring).

    Args:
        points: (B, N, 3) camera-frame points, metres.
        confidence: (B, N) on-plane probabilities.
        normals: (B, N, 3) predicted unit normals.
        config: thresholds.
        valid: optional (B, N) bool, real points.
        generator: seeds the hypothesis draws (on the points' device).

    Returns:
        Up to ``config.max_planes`` planes per object, best first.
    """
    batch, num_points, _ = points.shape
    device, dtype = points.device, points.dtype
    active = candidate_points(confidence, config, valid)
    rows = torch.arange(batch, device=device)
    # Only confident points vote: keep the columns that some object still needs.
    keep = int(active.sum(1).max()) if batch else 0
    keep = max(keep, 1)
    order = torch.argsort(active.to(torch.int8), dim=1, descending=True, stable=True)[:, :keep]
    points = points[rows[:, None], order]
    normals = normals[rows[:, None], order]
    active = active[rows[:, None], order]
    num_points = keep

    out_normals = torch.zeros(batch, config.max_planes, 3, device=device, dtype=dtype)
    out_points = torch.zeros_like(out_normals)
    out_confidence = torch.zeros(batch, config.max_planes, device=device, dtype=dtype)
    out_mask = torch.zeros(batch, config.max_planes, dtype=torch.bool, device=device)
    hypotheses = min(config.hypotheses, num_points)
    for round_index in range(config.max_planes):
        running = active.sum(1) >= config.min_points
        if not running.any():
            break
        # Step 1: random active points propose planes; keep the best supported one.
        noise = torch.rand(batch, num_points, generator=generator, device=device)
        noise = torch.where(active, noise, torch.full_like(noise, -1.0))
        chosen = noise.topk(hypotheses, dim=1).indices  # (B, H)
        hyp_points = points[rows[:, None], chosen]
        hyp_normals = normals[rows[:, None], chosen]
        distance = _plane_distance(points, hyp_normals, hyp_points)  # (B, H, N)
        agrees = _normal_distance(hyp_normals, normals) < config.vote_distance
        agrees = agrees & active[:, None]
        support = (agrees & (distance < config.inlier_distance)).sum(-1)
        loose = (agrees & (distance < config.loose_distance)).sum(-1)
        best = (support * (num_points + 1) + loose).argmax(1)
        plane_normal = hyp_normals[rows, best]
        plane_point = hyp_points[rows, best]
        # Step 2: Vote(C), the active points that agree with C's normal.
        votes = active & (sign_invariant_l1(normals, plane_normal[:, None]) < config.vote_distance)
        # Step 3: refine, score, remove.
        plane_normal, plane_point = refine_planes(
            points, normals, votes, plane_normal, plane_point, config
        )
        distance = ((points - plane_point[:, None]) * plane_normal[:, None]).sum(-1).abs()
        covered = votes & (distance < config.inlier_distance)
        vote_count = votes.sum(1).clamp_min(1)
        deviation = sign_invariant_l1(normals, plane_normal[:, None]) / 3
        mean_deviation = (deviation * votes).sum(1) / vote_count
        score = covered.sum(1) / vote_count - config.deviation_penalty * mean_deviation
        # A plane fitted to a handful of votes covers them trivially: it is no detection.
        found = running & (votes.sum(1) >= config.min_votes)
        score = torch.where(found, score.clamp(0.0, 1.0), torch.zeros_like(score))
        out_normals[:, round_index] = plane_normal
        out_points[:, round_index] = plane_point
        out_confidence[:, round_index] = score
        out_mask[:, round_index] = found
        removed = sign_invariant_l1(normals, plane_normal[:, None]) < config.removal_distance
        active = active & ~(removed & running[:, None])

    order = torch.where(out_mask, out_confidence, torch.full_like(out_confidence, -1.0))
    order = order.argsort(dim=1, descending=True, stable=True)
    return FusedPlanes(
        normals=out_normals.gather(1, order[..., None].expand(-1, -1, 3)),
        points=out_points.gather(1, order[..., None].expand(-1, -1, 3)),
        confidence=out_confidence.gather(1, order),
        mask=out_mask.gather(1, order),
    )

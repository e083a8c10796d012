"""Rigid registration of a class's model to an object's observed points.

A partial view sees only the model's surface that faces the camera, so the model is
registered by trimmed point-to-point ICP from many start rotations, each observed point
matched to the nearest posed model point that faces the camera, and the poses are ranked
by how much of the view they explain against how much of the posed model lies in space
the depth image saw as empty. Batched over objects ``B`` and start rotations ``H``;
camera frame (camera at the origin), metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from symlit.geometry.planes import transform_points
from symlit.geometry.symmetry import free_space_violations

#: Offset (metres) that moves model points facing away from the camera out of reach of
#: every nearest-neighbour query.
_FAR = 1.0e3


def uniform_rotations(count: int, generator: torch.Generator | None = None) -> Tensor:
    """``count`` rotations drawn uniformly (unit quaternions with Gaussian components).

    Returns:
        (count, 3, 3) float32 rotation matrices.
    """
    q = torch.randn(count, 4, generator=generator)
    w, x, y, z = (q / q.norm(dim=1, keepdim=True)).unbind(1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=1,
    ).reshape(count, 3, 3)  # fmt: skip


def weighted_kabsch(source: Tensor, target: Tensor, weights: Tensor) -> tuple[Tensor, Tensor]:
    """The rigid motion ``x -> R x + t`` that minimises ``sum_i w_i |R s_i + t - t_i|^2``.

    Args:
        source, target: (*, N, 3) corresponding points; weights (*, N) non-negative.

    Returns:
        rotations (*, 3, 3) (proper, det +1) and translations (*, 3).
    """
    total = weights.sum(-1, keepdim=True).clamp_min(1e-12)[..., None]  # (*, 1, 1)
    w = weights[..., None]
    source_mean = (w * source).sum(-2, keepdim=True) / total
    target_mean = (w * target).sum(-2, keepdim=True) / total
    covariance = ((target - target_mean) * w).transpose(-1, -2) @ (source - source_mean)
    u, _, vt = torch.linalg.svd(covariance)
    flip = torch.ones_like(covariance[..., 0])
    flip[..., 2] = torch.det(u @ vt).sign()
    rotations = u @ torch.diag_embed(flip) @ vt
    translations = target_mean[..., 0, :] - (rotations @ source_mean[..., 0, :, None])[..., 0]
    return rotations, translations


@dataclass(frozen=True)
class Templates:
    """Model points and annotated reflective planes, model frame, one row per class or
    per object (``R`` rows; :meth:`rows` picks them).

    Attributes:
        points: (R, T, 3) model points, metres, in random order (the coarse
            registration steps use the first ones).
        normals: (R, T, 3) their outward unit normals.
        plane_normals: (R, K, 3) unit normals of the annotated planes.
        plane_points: (R, K, 3) a point on each, metres.
        plane_mask: (R, K) bool, the real planes (a row without planes has none).
    """

    points: Tensor
    normals: Tensor
    plane_normals: Tensor
    plane_points: Tensor
    plane_mask: Tensor

    def rows(self, index: Tensor) -> Templates:
        """The rows ``index`` (any shape of int64 indices, e.g. (B,) class ids)."""
        index = index.to(self.points.device)
        return Templates(**{name: value[index] for name, value in self.state().items()})

    def to(self, device: torch.device | str) -> Templates:
        return Templates(**{name: value.to(device) for name, value in self.state().items()})

    def state(self) -> dict[str, Tensor]:
        """The tensors by field name (stored in checkpoints; ``Templates(**state)``)."""
        return {
            "points": self.points,
            "normals": self.normals,
            "plane_normals": self.plane_normals,
            "plane_points": self.plane_points,
            "plane_mask": self.plane_mask,
        }


def facing_camera(points: Tensor, normals: Tensor) -> Tensor:
    """(*, N) bool: whether each oriented point faces a camera at the origin."""
    return (points * normals).sum(-1) < 0


@dataclass
class TemplateFit:
    """The best poses of each object's model (B objects, P poses each, best first).

    Attributes:
        rotations: (B, P, 3, 3) model-to-camera rotations.
        translations: (B, P, 3) metres.
        inliers: (B, P) share of the observed points within ``inlier_distance`` of the
            posed model's camera-facing surface.
        violation: (B, P) share of the posed model's camera-facing points that lie in
            space the depth image saw as empty.
    """

    rotations: Tensor
    translations: Tensor
    inliers: Tensor
    violation: Tensor


@dataclass(frozen=True)
class RegistrationConfig:
    """Settings of :func:`fit_template` (the values live in ``conf/verification/``).

    Attributes:
        starts: start rotations, drawn uniformly.
        coarse_points: the first this many observed points register every start ...
        coarse_model_points: ... to the first this many model points ...
        coarse_iterations: ... in this many ICP steps ...
        refined_starts: ... after which this many best poses ...
        iterations: ... run this many more steps between all the points.
        poses: poses returned per object, best first.
        trim: matches beyond ``trim`` x the median match distance are outliers.
        inlier_distance: an observed point this close to the posed model is explained
            by it, metres (and no match this close is an outlier).
        free_space_margin: a model point this far in front of the measured depth
            contradicts the pose, metres.
        violation_weight: weight of the violation share in the ranking of the poses
            (``inliers - violation_weight * violation``).
    """

    starts: int
    coarse_points: int
    coarse_model_points: int
    coarse_iterations: int
    refined_starts: int
    iterations: int
    poses: int
    trim: float
    inlier_distance: float
    free_space_margin: float
    violation_weight: float

    def __post_init__(self) -> None:
        if not 1 <= self.poses <= self.refined_starts <= self.starts:
            raise ValueError(
                "registration needs 1 <= poses <= refined_starts <= starts, got "
                f"{self.poses}, {self.refined_starts}, {self.starts}"
            )


def _nearest_facing(
    observed: Tensor, model: Tensor, normals: Tensor, rotations: Tensor, translations: Tensor
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Pose the models and match every observed point to its nearest facing model point.

    Shapes: observed (B, H, N, 3), model and normals (B, 1, T, 3), rotations (B, H, 3, 3),
    translations (B, H, 3). Returns the distance (B, H, N), the matched model index
    (B, H, N), the posed model (B, H, T, 3) and its facing mask (B, H, T).
    """
    posed = transform_points(model, rotations, translations)
    facing = facing_camera(posed, normals @ rotations.transpose(-1, -2))
    # The facing points first (in their order, so that ties resolve as over all of them),
    # cut to the most any pose has: the model's back, about half of it, never enters the
    # distance matrices. Points of the back that remain are moved out of reach.
    order = (~facing).to(torch.uint8).argsort(dim=-1, stable=True)
    order = order[..., : max(int(facing.sum(-1).max()), 1)]
    candidates = posed.gather(-2, order[..., None].expand(*order.shape, 3))
    reachable = torch.where(facing.gather(-1, order)[..., None], candidates, candidates + _FAR)
    # |o - p|^2 = |p|^2 - 2 o.p + |o|^2, the first two terms as one product of the
    # augmented points (-2 o, 1) and (p, |p|^2) (about the observed centroid, where the
    # terms are small and float32 keeps sub-millimetre precision); |o|^2 does not change
    # which p is nearest, so it is added to the minima only. One object at a time: its
    # distance matrix stays in the cache.
    centre = observed.mean(dim=-2, keepdim=True)
    observed = observed - centre
    reachable = reachable - centre
    queries = torch.cat([-2.0 * observed, torch.ones_like(observed[..., :1])], dim=-1)
    queries = queries.expand(*reachable.shape[:-2], -1, -1)
    targets = torch.cat([reachable, reachable.square().sum(-1, keepdim=True)], dim=-1)
    nearest, index = [], []
    for item_queries, item_targets in zip(queries, targets, strict=True):
        partial = torch.bmm(item_queries, item_targets.transpose(-1, -2)).min(dim=-1)
        nearest.append(partial.values)
        index.append(partial.indices)
    nearest = torch.stack(nearest) + observed.square().sum(-1)
    index = order.gather(-1, torch.stack(index))
    return nearest.clamp_min(0).sqrt(), index, posed, facing


def _icp(
    observed: Tensor,
    model: Tensor,
    normals: Tensor,
    rotations: Tensor,
    translations: Tensor,
    steps: int,
    config: RegistrationConfig,
) -> tuple[Tensor, Tensor]:
    """``steps`` of trimmed point-to-point ICP (shapes of :func:`_nearest_facing`)."""
    hypotheses = rotations.shape[1]
    targets = observed[:, None].expand(-1, hypotheses, -1, -1)
    for _ in range(steps):
        distance, index, _, _ = _nearest_facing(targets, model, normals, rotations, translations)
        median = distance.median(dim=-1, keepdim=True).values
        weights = distance <= (config.trim * median).clamp_min(config.inlier_distance)
        matched = model.expand(-1, hypotheses, -1, -1).gather(
            2, index[..., None].expand(-1, -1, -1, 3)
        )
        rotations, translations = weighted_kabsch(matched, targets, weights.to(observed.dtype))
    return rotations, translations


def _score(
    observed: Tensor,
    model: Tensor,
    normals: Tensor,
    rotations: Tensor,
    translations: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: RegistrationConfig,
) -> tuple[Tensor, Tensor, Tensor]:
    """Inlier share, violation share and ranking score of every pose, (B, H) each."""
    targets = observed[:, None].expand(-1, rotations.shape[1], -1, -1)
    distance, _, posed, facing = _nearest_facing(targets, model, normals, rotations, translations)
    inliers = (distance <= config.inlier_distance).to(observed.dtype).mean(-1)
    seen_through = free_space_violations(posed, depth, intrinsics, config.free_space_margin)
    violation = (seen_through & facing).to(observed.dtype).sum(-1) / facing.sum(-1).clamp_min(1)
    return inliers, violation, inliers - config.violation_weight * violation


def _take(tensor: Tensor, index: Tensor) -> Tensor:
    """``tensor[b, index[b, p]]`` for a (B, H, ...) tensor and (B, P) indices."""
    shape = index.shape + tensor.shape[2:]
    flat = index.reshape(*index.shape, *([1] * (tensor.dim() - 2)))
    return tensor.gather(1, flat.expand(shape))


def fit_template(
    observed: Tensor,
    model: Tensor,
    model_normals: Tensor,
    start_rotations: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: RegistrationConfig,
) -> TemplateFit:
    """Register each object's model to its observed points from many start rotations.

    Each start places the model so that the centroid of its camera-facing points meets
    the observed centroid; every start runs ``coarse_iterations`` steps of trimmed ICP
    from the first ``coarse_points`` observed points to the first ``coarse_model_points``
    model points (pass both in random order), the ``refined_starts`` best ``iterations``
    more between all of them, and the ``poses`` best are returned.

    Args:
        observed: (B, N, 3) observed points, camera frame, metres.
        model: (B, T, 3) model points of each object's class, model frame, metres.
        model_normals: (B, T, 3) their outward unit normals.
        start_rotations: (H, 3, 3) model-to-camera start rotations.
        depth: (B, S, S) depth windows, metres (0: no reading); intrinsics (B, 3, 3).
        config: settings.

    Returns:
        the best poses of each object (:class:`TemplateFit`).
    """
    batch = observed.shape[0]
    rotations = start_rotations.to(observed).expand(batch, -1, -1, -1).contiguous()
    model, model_normals = model[:, None], model_normals[:, None]
    centroid = observed.mean(dim=1)
    rotated = model @ rotations.transpose(-1, -2)  # (B, H, T, 3), about the model origin
    facing = facing_camera(
        rotated + centroid[:, None, None], model_normals @ rotations.transpose(-1, -2)
    ).to(observed.dtype)
    facing_mean = (rotated * facing[..., None]).sum(-2) / facing.sum(-1, keepdim=True).clamp_min(1)
    translations = centroid[:, None] - facing_mean
    scene = (depth, intrinsics, config)
    posed = (model, model_normals)
    coarse = observed[:, : config.coarse_points]
    sparse = (
        model[:, :, : config.coarse_model_points],
        model_normals[:, :, : config.coarse_model_points],
    )
    rotations, translations = _icp(
        coarse, *sparse, rotations, translations, config.coarse_iterations, config
    )
    ranking = _score(coarse, *sparse, rotations, translations, *scene)[2]
    kept = ranking.topk(config.refined_starts, dim=1).indices
    rotations, translations = _take(rotations, kept), _take(translations, kept)
    rotations, translations = _icp(
        observed, *posed, rotations, translations, config.iterations, config
    )
    inliers, violation, ranking = _score(observed, *posed, rotations, translations, *scene)
    best = ranking.topk(config.poses, dim=1).indices
    return TemplateFit(
        rotations=_take(rotations, best),
        translations=_take(translations, best),
        inliers=_take(inliers, best),
        violation=_take(violation, best),
    )

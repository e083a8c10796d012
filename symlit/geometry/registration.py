"""Rigid registration of a class's model to an object's observed points.

A partial view sees only the model's surface that faces the camera, so the model is
registered by trimmed ICP from many start rotations, each observed point matched to the
nearest posed model point that faces the camera (point-to-plane steps by default: they
converge in a few steps where point-to-point ones take tens), and the poses are ranked
by how much of the view they explain against how much of the posed model lies in space
the depth image saw as empty. The nearest points are looked up in a grid over each model
(:class:`symlit.geometry.templates.ModelGrid`, built once per class): an observed point,
taken into the model's frame, is matched among the few model points nearest its cell's
centre, not against every model point. Batched over objects ``B`` and start rotations
``H``; camera frame (camera at the origin), metres.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from torch import Tensor

from symlit.geometry.planes import axis_angle_rotations, principal_frame, rotate_by_each
from symlit.geometry.symmetry import free_space_violations
from symlit.geometry.templates import Templates

#: Offset (metres) that moves model points facing away from the camera out of reach of
#: every nearest-neighbour query.
_FAR = 1.0e3

#: Levenberg damping of the point-to-plane step, relative to the total weight: keeps the
#: motions the surface does not constrain (a sphere's rotations, a plane's slides) at zero.
_DAMPING = 1.0e-6

#: The ICP step kinds of :class:`RegistrationConfig` ``icp``.
ICP_STEPS = ("point_to_plane", "point_to_point")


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


def point_to_plane_step(
    source: Tensor, normals: Tensor, target: Tensor, weights: Tensor
) -> tuple[Tensor, Tensor]:
    """One Gauss-Newton step of point-to-plane alignment: the rigid motion ``x -> R x + t``
    that minimises ``sum_i w_i ((R s_i + t - t_i) . n_i)^2`` to first order in the rotation
    (about the weighted centroid of the source), then made exact (:func:`axis_angle_rotations`).

    Args:
        source: (*, N, 3) points; normals (*, N, 3) their unit normals; target (*, N, 3)
            the corresponding points; weights (*, N) non-negative.

    Returns:
        rotations (*, 3, 3) and translations (*, 3).
    """
    total = weights.sum(-1).clamp_min(1e-12)  # (*)
    centre = (weights[..., None] * source).sum(-2) / total[..., None]  # (*, 3)
    residual = ((source - target) * normals).sum(-1)  # (*, N)
    jacobian = torch.cat(
        [torch.linalg.cross(source - centre[..., None, :], normals), normals], dim=-1
    )  # (*, N, 6): d residual / d (rotation vector, translation)
    weighted = jacobian * weights[..., None]
    hessian = weighted.transpose(-1, -2) @ jacobian
    hessian = hessian + (_DAMPING * total)[..., None, None] * torch.eye(
        6, dtype=source.dtype, device=source.device
    )
    gradient = (weighted * residual[..., None]).sum(-2)
    step = -torch.linalg.solve(hessian, gradient)  # (*, 6)
    rotations = axis_angle_rotations(step[..., :3])
    # x -> R (x - c) + c + tau
    translations = centre - (rotations @ centre[..., None])[..., 0] + step[..., 3:]
    return rotations, translations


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
        alternative_rotations, alternative_translations: (B, A, 3, 3) and (B, A, 3), the
            poses a view may leave open: every refined pose (``refined_starts``, best
            first; :func:`symlit.geometry.alternatives.with_alternatives` adds more).
        alternative_ranking: (B, A) their ranking scores (:func:`score_poses`; by the
            alternatives' own test once :func:`~symlit.geometry.alternatives.with_alternatives`
            added them).
    """

    rotations: Tensor
    translations: Tensor
    inliers: Tensor
    violation: Tensor
    alternative_rotations: Tensor
    alternative_translations: Tensor
    alternative_ranking: Tensor


@dataclass(frozen=True)
class RegistrationConfig:
    """Settings of :func:`fit_template` (the values live in ``conf/verification/``).

    Attributes:
        icp: the ICP's steps, ``point_to_plane`` (the model's normals at the matches) or
            ``point_to_point`` (weighted Kabsch).
        starts: start rotations, drawn uniformly.
        coarse_points: the first this many observed points register every start ...
        coarse_iterations: ... in this many ICP steps ...
        refined_starts: ... after which this many best poses ...
        iterations: ... run this many more steps with all the points.
        poses: poses returned per object, best first.
        trim: matches beyond ``trim`` x the median match distance are outliers.
        inlier_distance: an observed point this close to the posed model is explained
            by it, metres (and no match this close is an outlier).
        free_space_margin: a model point this far in front of the measured depth
            contradicts the pose, metres.
        violation_weight: weight of the violation share in the ranking of the poses
            (``inliers - violation_weight * violation``).
        grid_cells, grid_neighbours: the :class:`~symlit.geometry.templates.ModelGrid`
            of the nearest-point queries: an observed point is matched among the
            ``grid_neighbours`` model points nearest the centre of its cell of a
            ``grid_cells``-cube.
        retry_below: an object whose best pose ranks below this (the ranking score) is
            registered again from the starts and from each start moved along the
            model's longest axis (None: never). Where much of an object is hidden, the
            centroid match misplaces the model along that axis, and ICP does not slide
            it back.
        shifts: the moves tried per start: 1 to ``shifts`` steps either way ...
        shift_step: ... of this share of the model's longest side; of them, each start
            keeps the one with the most coarse points ...
        shift_inlier_distance: ... this close to the facing model, metres.
    """

    icp: str
    starts: int
    coarse_points: int
    coarse_iterations: int
    refined_starts: int
    iterations: int
    poses: int
    trim: float
    inlier_distance: float
    free_space_margin: float
    violation_weight: float
    grid_cells: int
    grid_neighbours: int
    retry_below: float | None
    shifts: int
    shift_step: float
    shift_inlier_distance: float

    def __post_init__(self) -> None:
        if self.icp not in ICP_STEPS:
            raise ValueError(f"registration icp must be one of {ICP_STEPS}, got {self.icp!r}")
        if not 1 <= self.poses <= self.refined_starts <= self.starts:
            raise ValueError(
                "registration needs 1 <= poses <= refined_starts <= starts, got "
                f"{self.poses}, {self.refined_starts}, {self.starts}"
            )
        if self.grid_cells < 3 or self.grid_neighbours < 1:
            raise ValueError(
                "registration needs grid_cells >= 3 and grid_neighbours >= 1, got "
                f"{self.grid_cells}, {self.grid_neighbours}"
            )
        if self.shifts < 1 or self.shift_step <= 0 or self.shift_inlier_distance <= 0:
            raise ValueError(
                "registration needs shifts >= 1, shift_step > 0 and shift_inlier_distance > 0, "
                f"got {self.shifts}, {self.shift_step}, {self.shift_inlier_distance}"
            )


def _facing(templates: Templates, rotations: Tensor, translations: Tensor) -> Tensor:
    """(B, H, T) bool: whether each model point, posed by each pose, faces the camera.

    ``(R p + t) . R n = p . n + (R^T t) . n``: one product per object, not per pose."""
    model_offset = (translations[:, :, None] @ rotations)[:, :, 0]  # (B, H, 3): R^T t
    along = (templates.points * templates.normals).sum(-1)  # (B, T)
    return along[:, None] + model_offset @ templates.normals.transpose(1, 2) < 0


def _nearest_facing(
    observed: Tensor, templates: Templates, rotations: Tensor, translations: Tensor
) -> tuple[Tensor, Tensor]:
    """Match every observed point to the nearest camera-facing point of the posed model
    among the grid's candidates of its cell.

    Shapes: observed (B, N, 3) camera frame, the same for every pose; ``templates`` one
    row per object (with its grid); rotations (B, H, 3, 3), translations (B, H, 3).
    Returns the distance (B, H, N), metres (:data:`_FAR` or more where no candidate faces
    the camera), and the matched model index (B, H, N).
    """
    return _match(observed, templates, rotations, translations)[:2]


def _match(
    observed: Tensor, templates: Templates, rotations: Tensor, translations: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """:func:`_nearest_facing`, and the observed points in each pose's model frame
    (B, H, N, 3)."""
    grid = templates.grid
    if grid is None:
        raise ValueError("the registration needs templates with a grid (Templates.with_grid)")
    batch, count, _ = observed.shape
    hypotheses, cells, neighbours = rotations.shape[1], grid.cells, grid.neighbours
    # Everything in the model frame: x = R^T (y - t).
    model_offset = translations[:, :, None] @ rotations  # (B, H, 1, 3): R^T t
    local = (rotate_by_each(observed, rotations.transpose(-1, -2)) - model_offset).contiguous()
    cell = ((local - grid.origin[:, None, None]) / grid.cell[:, None, None, None]).floor()
    cell = cell.long().clamp_(0, cells - 1)
    flat = (cell[..., 0] * cells + cell[..., 1]) * cells + cell[..., 2]  # (B, H, N)
    cell_rows = (flat + grid.table_rows[:, None, None] * cells**3).reshape(-1)
    # Row lookups by index_select: several times faster than indexing.
    candidates = grid.index.reshape(-1, neighbours).index_select(0, cell_rows).long()
    facing = _facing(templates, rotations, translations)
    candidate_facing = facing.gather(2, candidates.view(batch, hypotheses, -1))
    coordinates = grid.candidates.reshape(-1, 4 * neighbours).index_select(0, cell_rows)
    coordinates = coordinates.view(-1, 4, neighbours)
    query = local.view(-1, 3, 1)
    # |x - m|^2 = |m|^2 - 2 x.m + |x|^2, the last added to the minimum only.
    squared = torch.addcmul(coordinates[:, 3], coordinates[:, 0], query[:, 0], value=-2.0)
    squared.addcmul_(coordinates[:, 1], query[:, 1], value=-2.0)
    squared.addcmul_(coordinates[:, 2], query[:, 2], value=-2.0)
    squared = torch.where(candidate_facing.view_as(squared), squared, squared + _FAR**2)
    nearest = squared.min(dim=-1)
    distance = (nearest.values + local.view(-1, 3).square().sum(-1)).clamp_min(0).sqrt()
    index = candidates.gather(-1, nearest.indices[:, None])
    shape = (batch, hypotheses, count)
    return distance.view(shape), index.view(shape), local


def icp(
    observed: Tensor,
    templates: Templates,
    rotations: Tensor,
    translations: Tensor,
    steps: int,
    config: RegistrationConfig,
) -> tuple[Tensor, Tensor]:
    """``steps`` of trimmed ICP of each pose, ``config.icp``'s kind: each observed point
    matched to the nearest camera-facing point of the posed model, matches beyond
    ``trim`` x the median distance left out.

    Shapes: observed (B, N, 3) camera frame, metres; ``templates`` one row per object
    (with its grid); rotations (B, H, 3, 3), translations (B, H, 3). Returns the poses
    after the steps, the same shapes.
    """
    hypotheses = rotations.shape[1]
    model = templates.points[:, None].expand(-1, hypotheses, -1, -1)
    model_normals = templates.normals[:, None].expand(-1, hypotheses, -1, -1)
    targets = observed[:, None].expand(-1, hypotheses, -1, -1)
    for _ in range(steps):
        distance, index, local = _match(observed, templates, rotations, translations)
        median = distance.median(dim=-1, keepdim=True).values
        weights = distance <= (config.trim * median).clamp_min(config.inlier_distance)
        weights = weights.to(observed.dtype)
        index = index[..., None].expand(-1, -1, -1, 3)
        matched = model.gather(2, index)
        if config.icp == "point_to_point":
            rotations, translations = weighted_kabsch(matched, targets, weights)
            continue
        # In the model frame the observed points are fixed and the model moves by
        # x -> M x + m; the pose becomes x -> R M x + (R m + t).
        motion, shift = point_to_plane_step(matched, model_normals.gather(2, index), local, weights)
        translations = (rotations @ shift[..., None])[..., 0] + translations
        rotations = rotations @ motion
    return rotations, translations


def score_poses(
    observed: Tensor,
    templates: Templates,
    rotations: Tensor,
    translations: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: RegistrationConfig,
    footprint: int | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """How well poses of each object's model explain its view (the ranking of
    :func:`fit_template`, for any poses: e.g. a known one).

    Args:
        observed: (B, N, 3) observed points, camera frame, metres.
        templates: each object's class model (one row per object); its grid is built
            where it has none of ``config``'s size.
        rotations: (B, H, 3, 3) model-to-camera rotations; translations (B, H, 3), metres.
        depth: (B, S, S) depth windows, metres (0: no reading); intrinsics (B, 3, 3).
        config: settings (the inlier distance, the free-space margin, the violation weight
            and the grid).
        footprint: None: an observed point is explained where it lies within
            ``inlier_distance`` of its nearest facing model point (the registration's
            own test); ``k`` (1 to :data:`~symlit.geometry.templates.SPACING_NEIGHBOURS`):
            where it lies within ``inlier_distance`` of that point's tangent plane and no
            farther from the point than its ``k``-th nearest model point (at least
            ``inlier_distance``), so that a sparsely sampled part of the model explains
            its view as well as a densely sampled part.

    Returns:
        (B, H) each: the share of the observed points the posed model's camera-facing
        surface explains, the share of its camera-facing points in
        space the depth image saw as empty, and the ranking score
        ``inliers - violation_weight * violation``.
    """
    templates = templates.with_grid(config.grid_cells, config.grid_neighbours)
    inliers = _inlier_share(observed, templates, rotations, translations, config, footprint)
    posed = rotate_by_each(templates.points, rotations) + translations[:, :, None]
    facing = _facing(templates, rotations, translations)
    seen_through = free_space_violations(posed, depth, intrinsics, config.free_space_margin)
    violation = (seen_through & facing).to(observed.dtype).sum(-1) / facing.sum(-1).clamp_min(1)
    return inliers, violation, _ranking(inliers, violation, config)


def _inlier_share(
    observed: Tensor,
    templates: Templates,
    rotations: Tensor,
    translations: Tensor,
    config: RegistrationConfig,
    footprint: int | None,
) -> Tensor:
    """(B, H): the share of the observed points (B, N, 3) the posed model explains
    (:func:`score_poses`)."""
    distance, index, local = _match(observed, templates, rotations, translations)
    if footprint is None:
        return (distance <= config.inlier_distance).to(observed.dtype).mean(-1)
    batch, hypotheses, count = index.shape
    grid = templates.grid
    flat = index.reshape(batch, -1)
    if grid.spacing.shape[-1] == 0:  # a model of one point: its footprint is the distance
        reach = torch.full_like(distance, config.inlier_distance)
    else:
        column = min(footprint, grid.spacing.shape[-1]) - 1
        spacing = grid.spacing[grid.table_rows, :, column]  # (B, T)
        reach = spacing.gather(1, flat).view(batch, hypotheses, count)
        reach = reach.clamp_min(config.inlier_distance)
    flat = flat[..., None].expand(-1, -1, 3)
    matched = templates.points.gather(1, flat).view(batch, hypotheses, count, 3)
    normals = templates.normals.gather(1, flat).view(batch, hypotheses, count, 3)
    along = ((local - matched) * normals).sum(-1).abs()
    explained = (along <= config.inlier_distance) & (distance <= reach)
    return explained.to(observed.dtype).mean(-1)


def colour_agreement(
    observed: Tensor,
    colours: Tensor,
    templates: Templates,
    rotations: Tensor,
    translations: Tensor,
    config: RegistrationConfig,
    min_contrast: float,
) -> Tensor:
    """How well the posed model's surface colours match the observed points' colours: the
    correlation of their grey levels over the observed points within ``inlier_distance``
    of the posed model's camera-facing surface (each with its nearest model point's grey
    level). A correlation is blind to the light's gain and offset and to the camera's
    exposure; it is 0 where either side's grey levels spread (standard deviation) less
    than ``min_contrast`` (a plain surface, whose shading would decide; a template without
    colours) or fewer than 3 points match.

    Args:
        observed: (B, N, 3) observed points, camera frame, metres; colours (B, N) their
            grey levels.
        templates: one row per object, with ``colours``; its grid is built where it has
            none of ``config``'s size.
        rotations: (B, H, 3, 3); translations (B, H, 3), metres.

    Returns:
        (B, H) correlations in [-1, 1].
    """
    if templates.colours is None:
        raise ValueError("colour_agreement needs templates with colours")
    templates = templates.with_grid(config.grid_cells, config.grid_neighbours)
    distance, index = _nearest_facing(observed, templates, rotations, translations)
    weights = (distance <= config.inlier_distance).to(observed.dtype)  # (B, H, N)
    model = templates.colours.to(observed.dtype)[:, None].expand(-1, index.shape[1], -1)
    model = model.gather(2, index)
    seen = colours.to(observed.dtype)[:, None].expand_as(model)
    total = weights.sum(-1, keepdim=True).clamp_min(1.0)
    model = model - (weights * model).sum(-1, keepdim=True) / total
    seen = seen - (weights * seen).sum(-1, keepdim=True) / total
    covariance = (weights * model * seen).sum(-1)
    model_spread = (weights * model.square()).sum(-1)
    seen_spread = (weights * seen.square()).sum(-1)
    floor = total[..., 0] * min_contrast**2
    enough = (total[..., 0] >= 3) & (model_spread > floor) & (seen_spread > floor)
    scale = (model_spread * seen_spread).sqrt().clamp_min(1e-12)
    return torch.where(enough, covariance / scale, 0.0)


def _ranking(inliers: Tensor, violation: Tensor, config: RegistrationConfig) -> Tensor:
    """The ranking score of poses, ``inliers - violation_weight * violation`` (any shape)."""
    return inliers - config.violation_weight * violation


def take_poses(tensor: Tensor, index: Tensor) -> Tensor:
    """``tensor[b, index[b, p]]`` for a (B, H, ...) tensor (per pose) and (B, P) indices."""
    shape = index.shape + tensor.shape[2:]
    flat = index.reshape(*index.shape, *([1] * (tensor.dim() - 2)))
    return tensor.gather(1, flat.expand(shape))


def fit_template(
    observed: Tensor,
    templates: Templates,
    start_rotations: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: RegistrationConfig,
) -> TemplateFit:
    """Register each object's model to its observed points from many start rotations.

    Each start places the model so that the centroid of its camera-facing points meets
    the observed centroid; every start runs ``coarse_iterations`` steps of trimmed ICP
    with the first ``coarse_points`` observed points (pass them in random order), the
    ``refined_starts`` best ``iterations`` more with all of them, and the ``poses`` best
    are returned. An object whose best pose ranks below ``retry_below`` is registered
    again, its coarse poses joined by those of every start moved along the model's
    longest axis (:func:`_shifted_translations`), and keeps the better of the two fits.

    Args:
        observed: (B, N, 3) observed points, camera frame, metres.
        templates: each object's class model (one row per object), model frame; its grid
            is built (:meth:`Templates.with_grid`) where it has none of ``config``'s size.
        start_rotations: (H, 3, 3) model-to-camera start rotations.
        depth: (B, S, S) depth windows, metres (0: no reading); intrinsics (B, 3, 3).
        config: settings.

    Returns:
        the best poses of each object (:class:`TemplateFit`).
    """
    templates = templates.with_grid(config.grid_cells, config.grid_neighbours)
    batch = observed.shape[0]
    rotations = start_rotations.to(observed).expand(batch, -1, -1, -1).contiguous()
    centroid = observed.mean(dim=1)
    rotated = rotate_by_each(templates.points, rotations)  # (B, H, T, 3), about the model origin
    facing = _facing(templates, rotations, centroid[:, None].expand(-1, rotations.shape[1], -1))
    facing = facing.to(observed.dtype)
    facing_mean = (rotated * facing[..., None]).sum(-2) / facing.sum(-1, keepdim=True).clamp_min(1)
    translations = centroid[:, None] - facing_mean
    scene = (depth, intrinsics, config)
    coarse = _coarse(observed, templates, rotations, translations, *scene)
    fit = _refine(observed, templates, *coarse, *scene)
    if config.retry_below is None:
        return fit
    score = _best_score(fit, config)
    poor = (score < config.retry_below).nonzero()[:, 0]
    if len(poor) == 0:
        return fit
    # The retry: the first search's coarse poses of these objects (kept, not redone) and
    # those of the moved starts, refined together.
    rows, observed, starts = templates.rows(poor), observed[poor], rotations[poor]
    scene = (depth[poor], intrinsics[poor], config)
    shifted = _shifted_translations(
        observed[:, : config.coarse_points], rows, starts, translations[poor], config
    )
    moved = _coarse(observed, rows, starts, shifted, *scene)
    both = [torch.cat([first[poor], again], 1) for first, again in zip(coarse, moved, strict=True)]
    retry = _refine(observed, rows, *both, *scene)
    better = _best_score(retry, config) > score[poor]
    merged = {}
    for field in fields(TemplateFit):
        value = getattr(fit, field.name).clone()
        value[poor[better]] = getattr(retry, field.name)[better]
        merged[field.name] = value
    return TemplateFit(**merged)


def _best_score(fit: TemplateFit, config: RegistrationConfig) -> Tensor:
    """(B,) the ranking score of each object's best pose (:func:`score_poses`)."""
    return _ranking(fit.inliers[:, 0], fit.violation[:, 0], config)


def _coarse(
    observed: Tensor,
    templates: Templates,
    rotations: Tensor,
    translations: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: RegistrationConfig,
) -> tuple[Tensor, Tensor, Tensor]:
    """The coarse ICP of every start pose (B, H) on the first ``coarse_points`` observed
    points: the poses and their ranking score on those points, (B, H, 3, 3), (B, H, 3)
    and (B, H)."""
    coarse = observed[:, : config.coarse_points]
    rotations, translations = icp(
        coarse, templates, rotations, translations, config.coarse_iterations, config
    )
    ranking = score_poses(coarse, templates, rotations, translations, depth, intrinsics, config)
    return rotations, translations, ranking[2]


def _refine(
    observed: Tensor,
    templates: Templates,
    rotations: Tensor,
    translations: Tensor,
    ranking: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: RegistrationConfig,
) -> TemplateFit:
    """The ``refined_starts`` best coarse poses (by ``ranking``, (B, H)) refined on all the
    observed points and ranked again: the ``poses`` best, and every refined one."""
    kept = ranking.topk(config.refined_starts, dim=1).indices
    rotations, translations = take_poses(rotations, kept), take_poses(translations, kept)
    rotations, translations = icp(
        observed, templates, rotations, translations, config.iterations, config
    )
    inliers, violation, ranking = score_poses(
        observed, templates, rotations, translations, depth, intrinsics, config
    )
    order = ranking.argsort(dim=1, descending=True, stable=True)
    best = order[:, : config.poses]
    return TemplateFit(
        rotations=take_poses(rotations, best),
        translations=take_poses(translations, best),
        inliers=take_poses(inliers, best),
        violation=take_poses(violation, best),
        alternative_rotations=take_poses(rotations, order),
        alternative_translations=take_poses(translations, order),
        alternative_ranking=take_poses(ranking, order),
    )


def _shifted_translations(
    observed: Tensor,
    templates: Templates,
    rotations: Tensor,
    translations: Tensor,
    config: RegistrationConfig,
) -> Tensor:
    """Each start pose (B, H) moved along its rotated model's longest axis by 1 to
    ``shifts`` steps of ``shift_step`` x the model's longest side, either way: the move
    under which most of ``observed`` (B, N, 3) lies within ``shift_inlier_distance`` of
    the facing model (the first such, nearest moves first). Returns (B, H, 3) metres."""
    points = templates.points
    longest = principal_frame(points - points.mean(1, keepdim=True))[..., 0]  # (B, 3)
    along = (rotations @ longest[:, None, :, None])[..., 0]  # (B, H, 3), camera frame
    side = (points.amax(1) - points.amin(1)).amax(-1)  # (B,)
    step = (config.shift_step * side)[:, None, None] * along
    moves = [sign * steps for steps in range(1, config.shifts + 1) for sign in (-1.0, 1.0)]

    def share(move: float) -> Tensor:
        distance, _ = _nearest_facing(observed, templates, rotations, translations + move * step)
        return (distance <= config.shift_inlier_distance).to(observed.dtype).mean(-1)

    shares = torch.stack([share(move) for move in moves])  # (S, B, H)
    # argmax takes the first of equal shares: the nearest move.
    chosen = torch.tensor(moves, dtype=observed.dtype, device=observed.device)[shares.argmax(0)]
    return translations + chosen[..., None] * step

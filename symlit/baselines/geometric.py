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

Rotation axes (:func:`axis_of_cloud`, ``axes`` of the config): every normal line of a
surface of revolution meets its axis, so each hypothesis is the line that best meets the
normal lines of a random subset of the points, refined on the points whose normal lines
pass near it, and scored like the planes, with the points rotated about it instead of
reflected (:mod:`symlit.geometry.axis_search`).

All computation is in a frame centred on the object's centroid, so that plane offsets and
rotations are well conditioned; planes are returned in the camera frame. Every function
works on tensors of one object, batched over plane hypotheses.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import torch
from torch import Tensor

from symlit.detections import FusedAxes, FusedPlanes
from symlit.geometry import (
    estimate_normals,
    landing_distance,
    mirror_evidence,
    mirror_pair_planes,
    plane_modes,
    principal_planes,
    select_planes,
)
from symlit.geometry import symmetric_fit as geometry_symmetric_fit
from symlit.geometry.axis_search import AxisSearchConfig, axis_hypotheses, score_axes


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
        axes: the rotation-axis search, or None for planes only.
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
    axes: AxisSearchConfig | None

    def __post_init__(self) -> None:
        if isinstance(self.axes, Mapping):  # a dict, or Hydra's DictConfig
            object.__setattr__(self, "axes", AxisSearchConfig(**self.axes))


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


def symmetric_fit(
    points: Tensor,
    normals: Tensor,
    planes: Tensor,
    config: GeometricConfig,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Refine planes by symmetric fitting (:func:`symlit.geometry.symmetric_fit`) of a random
    subset of ``refine_points`` points, the radius shrinking linearly from
    ``correspondence_start`` to ``correspondence_end`` over ``refine_iterations`` steps.

    Args:
        points: (N, 3) object-centred, metres; normals: (N, 3) unit.
        planes: (H, 4) initial planes (object-centred frame).

    Returns:
        (H, 4) refined planes, unit normals.
    """
    sources = torch.randperm(points.shape[0], generator=generator)[: config.refine_points]
    radii = torch.linspace(
        config.correspondence_start, config.correspondence_end, config.refine_iterations
    )
    return geometry_symmetric_fit(
        points[None],
        normals[None],
        planes[None],
        sources[None],
        radii.tolist(),
        config.correspondence_angle,
        config.normal_weight,
    )[0]


def match_distance(spacing: Tensor, config: GeometricConfig) -> Tensor:
    """(1,) where a reflected or rotated point lands on the surface: ``match_spacing``
    point spacings (``spacing``, () metres), at least ``min_match_distance``."""
    return landing_distance(spacing, config.match_spacing, config.min_match_distance).reshape(1)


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
    """Correspondence quality and occlusion consistency of planes (module docstring, 4):
    :func:`symlit.geometry.mirror_evidence` at a match distance of ``match_spacing`` point
    spacings (at least ``min_match_distance``).

    Args:
        points: (N, 3) object-centred, metres; normals: (N, 3) unit.
        spacing: () median point spacing of the cloud, metres.
        planes: (H, 4) object-centred planes.
        config: parameters.
        centroid: (3,) the object's centroid in the camera frame (to test free space).
        depth: (H_img, W_img) metres, or None (no free-space test, e.g. complete models).
        intrinsics: (3, 3), with ``depth``.
    """
    free_space = None
    if depth is not None and intrinsics is not None:
        free_space = (centroid[None], depth[None], intrinsics[None], config.free_space_margin)
    evidence = mirror_evidence(
        points[None],
        normals[None],
        planes[None],
        match_distance(spacing, config).to(points.dtype),
        config.correspondence_angle,
        free_space=free_space,
    )
    fit, violation, informative = evidence.fit[0], evidence.violation[0], evidence.informative[0]
    confidence = (fit - config.violation_weight * violation).clamp(0.0, 1.0)
    confidence = torch.where(
        informative >= config.min_informative, confidence, torch.zeros_like(confidence)
    )
    return PlaneScores(fit, violation, informative, confidence)


def suppress_duplicates(planes: Tensor, confidence: Tensor, config: GeometricConfig) -> list[int]:
    """Indices of the planes to keep, most confident first, at most ``max_planes``: those
    with confidence > 0 that :func:`symlit.geometry.select_planes` keeps.

    Args:
        planes: (H, 4) object-centred planes; confidence: (H,).
    """
    picks, kept = select_planes(
        planes[None],
        confidence[None],
        confidence[None] > 0,
        config.max_planes,
        config.merge_angle,
        config.merge_distance,
        config.orthogonal_tolerance,
    )
    return picks[0][kept[0]].tolist()


@dataclass
class ObservedCloud:
    """One object's points prepared for the searches: a random subset of at most
    ``num_points``, centred, with PCA normals.

    Attributes:
        centred: (N, 3) points minus ``centroid``, metres; normals: (N, 3) unit.
        spacing: () median point spacing, metres.
        centroid: (3,) camera frame, metres.
    """

    centred: Tensor
    normals: Tensor
    spacing: Tensor
    centroid: Tensor


def prepare_cloud(
    points: Tensor, config: GeometricConfig, generator: torch.Generator | None = None
) -> ObservedCloud | None:
    """The :class:`ObservedCloud` of (N, 3) camera-frame points; None when there are too few
    points for a normal estimate."""
    points = points.to(torch.float32)
    if points.shape[0] <= config.normal_neighbours:
        return None
    if points.shape[0] > config.num_points:
        points = points[torch.randperm(points.shape[0], generator=generator)[: config.num_points]]
    centroid = points.mean(dim=0)
    centred = points - centroid
    normals, spacing = estimate_normals(centred[None], config.normal_neighbours)
    return ObservedCloud(centred, normals[0], spacing[0], centroid)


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
    return planes_of_cloud(
        prepare_cloud(points, config, generator), config, depth, intrinsics, generator
    )


def planes_of_cloud(
    cloud: ObservedCloud | None,
    config: GeometricConfig,
    depth: Tensor | None = None,
    intrinsics: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> FusedPlanes:
    """:func:`detect_planes` on a prepared cloud (None: no planes)."""
    dtype = torch.float32
    slots = config.max_planes
    empty = FusedPlanes(
        torch.zeros(1, slots, 3, dtype=dtype),
        torch.zeros(1, slots, 3, dtype=dtype),
        torch.zeros(1, slots, dtype=dtype),
        torch.zeros(1, slots, dtype=torch.bool),
    )
    if cloud is None:
        return empty
    centred, normals, spacing, centroid = (
        cloud.centred,
        cloud.normals,
        cloud.spacing,
        cloud.centroid,
    )

    pair_planes, paired = mirror_pair_planes(
        centred[None],
        normals[None],
        config.pair_samples,
        config.pair_normal_angle,
        config.min_pair_separation,
        generator,
    )
    modes, found = plane_modes(
        pair_planes, paired, config.pair_hypotheses, config.cluster_angle, config.cluster_distance
    )
    hypotheses = torch.cat([principal_planes(centred[None])[0], modes[0][found[0]]])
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


def axis_of_cloud(
    cloud: ObservedCloud | None,
    config: GeometricConfig,
    depth: Tensor | None = None,
    intrinsics: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> FusedAxes:
    """The rotation axis of a prepared cloud (module docstring; ``config.axes``).

    Returns:
        :class:`FusedAxes` of one object and one slot: the best-scoring hypothesis, its
        point the one nearest the centroid (camera frame) and its confidence
        (:func:`symlit.geometry.axis_search.score_axes`); no axis where the cloud is None,
        the search is off or every hypothesis scores 0.
    """
    result = FusedAxes.empty(1, 1)
    search = config.axes
    if cloud is None or search is None:
        return result
    centred, normals = cloud.centred, cloud.normals
    hypotheses = axis_hypotheses(centred[None], normals[None], search, generator)
    sources = torch.randperm(centred.shape[0], generator=generator)[: search.evidence_points]
    free_space = None
    if depth is not None and intrinsics is not None:
        free_space = (cloud.centroid[None], depth[None], intrinsics[None], config.free_space_margin)
    direction, point, confidence = score_axes(
        centred[None],
        normals[None],
        hypotheses,
        search,
        match_distance(cloud.spacing, config),
        config.correspondence_angle,
        sources[None],
        free_space,
    )
    if confidence[0] <= 0:
        return result
    result.directions[0, 0] = direction[0]
    result.points[0, 0] = point[0] + cloud.centroid
    result.confidence[0, 0] = confidence[0]
    result.mask[0, 0] = True
    return result

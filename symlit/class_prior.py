"""The class prior: each object's class model registered to its view, the annotated planes
and axis its best poses place, and how far the view decides them.

The model is registered by :func:`symlit.geometry.fit_template` from a fixed draw of
start rotations, its best pose turned about its principal axes for the poses the view
leaves open (:func:`symlit.geometry.alternatives.with_alternatives`), and each posed plane
gets its consensus, the share of the poses ranked about as well as the best that pose it
too. :mod:`symlit.verification` scores these planes beside the network's; on their own
they are ``method=registration`` (:mod:`symlit.predictors`). Batched over objects ``B``;
camera frame, metres.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from symlit.detections import FusedAxes
from symlit.geometry import (
    RegistrationConfig,
    TemplateFit,
    Templates,
    distinct_plane_sets,
    fit_template,
    plane_consensus,
    plane_from_normal_point,
    pose_planes,
    same_plane_sets,
    uniform_rotations,
)
from symlit.geometry.alternatives import (
    AlternativesConfig,
    decided_by_colour,
    with_alternatives,
)
from symlit.geometry.sampling import random_subset


@dataclass(frozen=True)
class TemplateConfig:
    """The class prior: each class's model registered to the observed points.

    Attributes:
        points: model points per class in the templates (sampled once when they are
            built; stored with the checkpoint).
        observed_points: observed points (a random subset) the model is registered to.
        registration: the settings of :func:`fit_template`.
        agreement_angle, agreement_distance: a candidate agrees with a posed model plane
            within this angle (degrees) and offset at the object (metres) ...
        same_plane_distance: ... and two poses pose the same plane within that angle and
            this offset (metres; the consensus and the colour's decision).
        alternatives: the poses tried beside the best one
            (:func:`symlit.geometry.alternatives.with_alternatives`) ...
        consensus_margin: ... and those of them ranked within this of the best (the
            ranking score of :func:`symlit.geometry.score_poses`) explain the view about as
            well: a posed plane's consensus is the share of them that pose it too.
        colour_margin: of the poses that explain the view about as well, those whose
            model colours correlate with the view's this much less than the best do
            not count (:func:`symlit.geometry.alternatives.decided_by_colour`; None: the
            colour is not used, nor where the templates or the points have none) ...
        colour_contrast: ... nor where the model's or the view's grey levels spread less
            than this (standard deviation in [0, 1] grey).
        start_seed: seed of the one draw of the registration's start rotations (the
            same for every object and evaluation seed).
        whole_labels: the registered classes' samples keep every labelled pixel, whatever
            ``data.depth_gap`` the network was trained with.
    """

    points: int
    observed_points: int
    registration: RegistrationConfig
    agreement_angle: float
    agreement_distance: float
    same_plane_distance: float
    alternatives: AlternativesConfig
    consensus_margin: float
    colour_margin: float | None
    colour_contrast: float
    start_seed: int
    whole_labels: bool

    @classmethod
    def from_settings(
        cls,
        *,
        points: int,
        observed_points: int,
        agreement_angle: float,
        agreement_distance: float,
        same_plane_distance: float,
        alternatives: Mapping[str, Any],
        consensus_margin: float,
        colour_margin: float | None,
        colour_contrast: float,
        start_seed: int,
        whole_labels: bool,
        **registration: Any,
    ) -> TemplateConfig:
        """From the flat ``verification.templates`` node: the keys of this class, the rest
        :class:`RegistrationConfig`'s (its ``free_space_margin`` is the verification's)."""
        return cls(
            points=points,
            observed_points=observed_points,
            registration=RegistrationConfig(**registration),
            agreement_angle=agreement_angle,
            agreement_distance=agreement_distance,
            same_plane_distance=same_plane_distance,
            alternatives=AlternativesConfig(**alternatives),
            consensus_margin=consensus_margin,
            colour_margin=colour_margin,
            colour_contrast=colour_contrast,
            start_seed=start_seed,
            whole_labels=whole_labels,
        )


@dataclass(frozen=True)
class TemplateCandidates:
    """What the class templates' registration gives each object (:func:`template_candidates`).

    Attributes:
        planes: (B, P * K, 4) the annotated planes of the P best poses (best first),
            camera frame.
        mask: (B, P * K) the real ones.
        inliers, violation: (B, P * K) each candidate's pose's inlier and violation shares.
        consensus: (B, P * K) the share of the alternative poses (:class:`TemplateFit`)
            ranked within ``consensus_margin`` of the best that pose the candidate too
            (:func:`symlit.geometry.plane_consensus`).
        axes: (B, 1) the annotated rotation axis posed by the best pose, confidence its
            inlier share times (1 - its violation share); none where the class has no axis;
            None where the templates do not know the axes.
        planes_per_pose: K.
    """

    planes: Tensor
    mask: Tensor
    inliers: Tensor
    violation: Tensor
    consensus: Tensor
    axes: FusedAxes | None
    planes_per_pose: int


def template_candidates(
    points: Tensor,
    templates: Templates,
    depth: Tensor,
    intrinsics: Tensor,
    config: TemplateConfig,
    generator: torch.Generator | None = None,
    colours: Tensor | None = None,
) -> TemplateCandidates:
    """The annotated planes and axis of each object's model, posed by its best
    registrations (among the poses the shape leaves open, those the colour rules out do
    not count where ``config.colour_margin`` is set and the templates and ``colours``
    are there).

    Args:
        points: (B, N, 3) observed points, camera frame, metres.
        templates: one row per object (:meth:`Templates.rows` of the class ids).
        depth: (B, S, S) depth windows, metres; intrinsics (B, 3, 3).
        config: settings.
        generator: draws the registered subset of the points.
        colours: (B, N) the points' grey levels in [0, 1]
            (:func:`symlit.data.collate.point_grey`), or None.
    """
    observed, subset = random_subset(points, config.observed_points, generator)
    # One fixed set of start rotations: the registration does not depend on the draws.
    fixed = torch.Generator().manual_seed(config.start_seed)
    starts = uniform_rotations(config.registration.starts, fixed).to(points)
    registration = config.registration
    # The grid once, for the fit and the alternatives (kept where the rows carry it).
    templates = templates.to(points.device, points.dtype).with_grid(
        registration.grid_cells, registration.grid_neighbours
    )
    fit = fit_template(observed, templates, starts, depth, intrinsics, config.registration)
    fit = with_alternatives(
        observed, templates, fit, depth, intrinsics, config.registration, config.alternatives
    )
    if config.colour_margin is not None and colours is not None and templates.colours is not None:
        alternatives, alternative_mask = posed_alternatives(points.mean(1), templates, fit)
        fit = decided_by_colour(
            observed,
            colours.gather(1, subset).to(points.dtype),
            templates,
            fit,
            same_plane_sets(
                alternatives, alternative_mask, config.agreement_angle, config.same_plane_distance
            ),
            depth,
            intrinsics,
            registration,
            config.consensus_margin,
            config.colour_margin,
            config.colour_contrast,
            config.alternatives.footprint,
        )
    normals, centres = pose_planes(  # (B, P, K, 3) each
        templates.plane_normals[:, None],
        templates.plane_points[:, None],
        fit.rotations,
        fit.translations,
    )
    planes = plane_from_normal_point(normals, centres).flatten(1, 2)
    poses, planes_per_pose = fit.inliers.shape[1], templates.plane_mask.shape[1]
    mask = templates.plane_mask[:, None].expand(-1, poses, -1).flatten(1)
    consensus = pose_consensus(points.mean(1), normals, centres, templates, fit, config)
    axes = None
    if templates.axis_mask is not None:
        # A line poses like a plane: direction R a through R c + t (the best pose).
        directions, through = pose_planes(
            templates.axis_directions[:, None],
            templates.axis_points[:, None],
            fit.rotations[:, 0],
            fit.translations[:, 0],
        )
        has_axis = templates.axis_mask[:, None]
        confidence = fit.inliers[:, :1] * (1 - fit.violation[:, :1])
        axes = FusedAxes(
            directions=directions,
            points=through,
            confidence=torch.where(has_axis, confidence, 0.0),
            mask=has_axis,
        )
    return TemplateCandidates(
        planes=planes,
        mask=mask,
        inliers=fit.inliers[..., None].expand(-1, -1, planes_per_pose).flatten(1),
        violation=fit.violation[..., None].expand(-1, -1, planes_per_pose).flatten(1),
        consensus=consensus,
        axes=axes,
        planes_per_pose=planes_per_pose,
    )


def posed_alternatives(
    centroid: Tensor, templates: Templates, fit: TemplateFit
) -> tuple[Tensor, Tensor]:
    """The annotated planes posed by each alternative pose of ``fit``, in a frame centred
    on ``centroid`` (B, 3), camera axes: (B, A, K, 4) and their (B, A, K) mask."""
    normals, centres = pose_planes(
        templates.plane_normals[:, None],
        templates.plane_points[:, None],
        fit.alternative_rotations,
        fit.alternative_translations,
    )
    planes = plane_from_normal_point(normals, centres - centroid[:, None, None])
    return planes, templates.plane_mask[:, None].expand(-1, planes.shape[1], -1)


def pose_consensus(
    centroid: Tensor,
    normals: Tensor,
    centres: Tensor,
    templates: Templates,
    fit: TemplateFit,
    config: TemplateConfig,
) -> Tensor:
    """(B, P * K) the consensus of each posed plane (:attr:`TemplateCandidates.consensus`):
    the share of the alternative poses ranked within ``consensus_margin`` of the best that
    pose the plane too.

    Args:
        centroid: (B, 3) the observed points' centroid, camera frame, metres.
        normals, centres: (B, P, K, 3) the planes of the best poses, camera frame.
        templates: one row per object; fit: its registration with its alternatives.
    """
    alternatives, mask = posed_alternatives(centroid, templates, fit)
    at_object = centroid[:, None, None]
    ranking = fit.alternative_ranking  # the first is the best pose's
    near_best = ranking >= ranking[:, :1] - config.consensus_margin
    # Poses that hold the same planes are one explanation of the view: it votes once, by
    # the best pose where that is one of them.
    priority = ranking.clone()
    priority[:, 0] = torch.inf
    near_best = near_best & distinct_plane_sets(
        alternatives, mask, priority, config.agreement_angle, config.same_plane_distance
    )
    return plane_consensus(
        plane_from_normal_point(normals, centres - at_object).flatten(1, 2),
        alternatives,
        mask,
        near_best,
        config.agreement_angle,
        config.same_plane_distance,
    )

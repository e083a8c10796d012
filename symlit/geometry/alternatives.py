"""The poses a view leaves open: alternatives to a registration's best pose.

A partial view may fit several poses of a model equally well: a mug turned about its axis
while its handle stays hidden behind its body, a box whose faces look alike. The best pose
is turned about each principal axis of its model, each turned pose registered again by a
few ICP steps and ranked with the registration's refined poses
(:func:`symlit.geometry.registration.score_poses`, each model point explaining its
footprint on its tangent plane, so that how densely a model is sampled does not rank its
poses). The poses ranked about as well as the best one are what the view cannot tell
apart; how many of them pose the same plane is that plane's consensus
(:func:`symlit.geometry.plane_sets.plane_consensus`). Batched over objects ``B``; camera
frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import Tensor

from symlit.geometry.planes import axis_angle_rotations, principal_frame
from symlit.geometry.registration import (
    RegistrationConfig,
    TemplateFit,
    colour_agreement,
    icp,
    score_poses,
    take_poses,
)
from symlit.geometry.templates import SPACING_NEIGHBOURS, Templates


@dataclass(frozen=True)
class AlternativesConfig:
    """Settings of :func:`with_alternatives` (the values live in
    ``conf/verification/default.yaml``, ``templates.alternatives``).

    Attributes:
        turns: turns about each principal axis of the model by every multiple of
            ``360 / turns`` degrees (0 or 1: none).
        footprint: how the alternatives, the refined poses among them, are ranked:
            :func:`~symlit.geometry.registration.score_poses`'s ``footprint`` (None: by
            the registration's own test).
    """

    turns: int
    footprint: int | None

    def __post_init__(self) -> None:
        if self.turns < 0:
            raise ValueError(f"alternatives need turns >= 0, got {self.turns}")
        if self.footprint is not None and not 1 <= self.footprint <= SPACING_NEIGHBOURS:
            raise ValueError(
                f"alternatives.footprint must be null or 1 to {SPACING_NEIGHBOURS}, "
                f"got {self.footprint}"
            )


def turned_poses(
    rotations: Tensor, translations: Tensor, model_points: Tensor, turns: int
) -> tuple[Tensor, Tensor]:
    """Each pose turned about each principal axis of its posed model, through the posed
    model's centroid, by every multiple of ``360 / turns`` degrees but 0.

    Args:
        rotations: (B, 3, 3) model-to-camera rotations; translations (B, 3), metres.
        model_points: (B, T, 3) each object's model points, model frame.
        turns: steps per full turn.

    Returns:
        (B, 3 * (turns - 1), 3, 3) rotations and (B, 3 * (turns - 1), 3) translations.
    """
    centroid = model_points.mean(1)  # (B, 3)
    axes = principal_frame(model_points - centroid[:, None]).transpose(1, 2)  # (B, 3, 3) rows
    angles = torch.arange(1, turns, dtype=rotations.dtype, device=rotations.device)
    angles = angles * (2 * torch.pi / turns)
    posed_axes = axes @ rotations.transpose(1, 2)  # (B, 3, 3): rows R a
    turn = axis_angle_rotations(posed_axes[:, :, None] * angles[:, None])  # (B, 3, turns - 1, 3, 3)
    turn = turn.flatten(1, 2)  # (B, A, 3, 3)
    pivot = (rotations @ centroid[..., None])[..., 0] + translations  # (B, 3)
    turned_rotations = turn @ rotations[:, None]
    offset = (translations - pivot)[:, None, :, None]
    turned_translations = (turn @ offset)[..., 0] + pivot[:, None]
    return turned_rotations, turned_translations


def with_alternatives(
    observed: Tensor,
    templates: Templates,
    fit: TemplateFit,
    depth: Tensor,
    intrinsics: Tensor,
    registration: RegistrationConfig,
    config: AlternativesConfig,
) -> TemplateFit:
    """``fit`` with its best pose's turned poses (:func:`turned_poses`), each registered
    again in ``coarse_iterations`` ICP steps with all the observed points, added to its
    alternatives, and every alternative ranked by ``config.footprint``'s test. They never
    replace the best poses: letting a turned pose that ranks higher take the best pose's
    place lowers the real frames' Table 1 (docs/results.md).

    Args:
        observed: (B, N, 3) observed points, camera frame, metres.
        templates: one row per object (its grid built where it has none of
            ``registration``'s size); fit: their registration.
        depth: (B, S, S) depth windows, metres; intrinsics (B, 3, 3).
        registration: the registration's settings; config: the alternatives'.
    """
    templates = templates.with_grid(registration.grid_cells, registration.grid_neighbours)
    rotations, translations = fit.alternative_rotations, fit.alternative_translations
    ranking = fit.alternative_ranking
    if config.footprint is not None:
        *_, ranking = score_poses(
            observed,
            templates,
            rotations,
            translations,
            depth,
            intrinsics,
            registration,
            config.footprint,
        )
    if config.turns >= 2:
        turned = turned_poses(
            fit.rotations[:, 0], fit.translations[:, 0], templates.points, config.turns
        )
        steps = registration.coarse_iterations
        turned = icp(observed, templates, *turned, steps, registration)
        *_, turned_ranking = score_poses(
            observed, templates, *turned, depth, intrinsics, registration, config.footprint
        )
        rotations = torch.cat([rotations, turned[0]], 1)
        translations = torch.cat([translations, turned[1]], 1)
        ranking = torch.cat([ranking, turned_ranking], 1)
    return replace(
        fit,
        alternative_rotations=rotations,
        alternative_translations=translations,
        alternative_ranking=ranking,
    )


def decided_by_colour(
    observed: Tensor,
    colours: Tensor,
    templates: Templates,
    fit: TemplateFit,
    same_planes: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    registration: RegistrationConfig,
    consensus_margin: float,
    colour_margin: float,
    min_contrast: float,
    footprint: int | None,
) -> TemplateFit:
    """``fit`` with the poses the colour rules out dropped from the alternatives: of the
    poses ranked within ``consensus_margin`` of the best (those the shape cannot tell
    apart), each whose planes no such pose holds with colours that correlate with the
    view's (:func:`symlit.geometry.registration.colour_agreement`, ``min_contrast`` its)
    within ``colour_margin`` of the best correlation among them. Where that rules out the
    best pose, the best-ranked pose left takes its place (first, refined by
    ``registration.iterations`` ICP steps; the others follow). The colour decides between
    sets of planes only: a box turned half about a plane's normal holds the same planes,
    and its print deciding the turn would move nothing but the pose.

    Args:
        observed: (B, N, 3) observed points, camera frame, metres; colours (B, N) their
            grey levels in [0, 1].
        templates: one row per object, with colours; fit: their registration with its
            alternatives (:func:`with_alternatives`).
        same_planes: (B, A, A) whether two alternatives hold the same planes
            (:func:`symlit.geometry.plane_sets.same_plane_sets`).
        depth: (B, S, S) depth windows, metres; intrinsics (B, 3, 3).
        registration: the registration's settings; consensus_margin and colour_margin as
            above (ranking score and correlation); footprint: the alternatives' ranking
            test (:class:`AlternativesConfig`).

    Returns:
        the fit, its ruled-out alternatives ranked ``-inf``.
    """
    ranking = fit.alternative_ranking  # (B, A), the first the best pose's
    agreement = colour_agreement(
        observed,
        colours,
        templates,
        fit.alternative_rotations,
        fit.alternative_translations,
        registration,
        min_contrast,
    )
    open_poses = ranking >= ranking[:, :1] - consensus_margin
    open_agreement = torch.where(open_poses, agreement, -torch.inf)  # (B, A)
    best_colour = open_agreement.amax(1, keepdim=True)
    # Each pose's planes by the best correlation of the open poses that hold them.
    held = torch.where(same_planes, open_agreement[:, None], -torch.inf).amax(-1)
    ruled_out = open_poses & (held < best_colour - colour_margin)
    ranking = torch.where(ruled_out, -torch.inf, ranking)
    # The best pose stays first (a turned pose may rank higher: with_alternatives) unless
    # the colour rules it out; then the best-ranked pose left takes its place.
    chosen = torch.where(ruled_out[:, :1], ranking.argmax(1, keepdim=True), 0)[:, 0]
    return promoted(
        observed, templates, replace(fit, alternative_ranking=ranking), chosen, depth,
        intrinsics, registration, footprint,
    )  # fmt: skip


def promoted(
    observed: Tensor,
    templates: Templates,
    fit: TemplateFit,
    chosen: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    registration: RegistrationConfig,
    footprint: int | None,
) -> TemplateFit:
    """``fit`` with each object's alternative ``chosen`` (B,) as its best pose: first,
    refined by ``registration.iterations`` ICP steps (a turned pose had a few only) and
    scored again, the other alternatives after it in their order. An object whose choice
    is 0, the best pose, keeps its fit as it is.

    Args:
        observed: (B, N, 3) observed points, camera frame, metres.
        templates: one row per object; fit: their registration with its alternatives.
        chosen: (B,) int64 index into the alternatives.
        depth: (B, S, S) depth windows, metres; intrinsics (B, 3, 3).
        registration: the registration's settings; footprint: the alternatives' ranking
            test (:class:`AlternativesConfig`).
    """
    moved = (chosen != 0).nonzero()[:, 0]
    if len(moved) == 0:  # every best pose stays: its poses and their scores are the fit's
        return fit
    ranking = fit.alternative_ranking
    positions = torch.arange(ranking.shape[1], device=ranking.device).expand_as(ranking)
    order = torch.where(positions == chosen[:, None], -1, positions).argsort(1)
    rotations = take_poses(fit.alternative_rotations, order)
    translations = take_poses(fit.alternative_translations, order)
    best = fit.rotations.shape[1]
    moved_templates = templates.rows(moved)
    rotations[moved, :1], translations[moved, :1] = icp(
        observed[moved],
        moved_templates,
        rotations[moved, :1],
        translations[moved, :1],
        registration.iterations,
        registration,
    )
    # Only the moved objects' poses changed: their registration poses are scored again by
    # the registration's test, their new best pose by the alternatives' ranking.
    view = (observed[moved], moved_templates)
    window = (depth[moved], intrinsics[moved])
    inliers, violation = fit.inliers.clone(), fit.violation.clone()
    inliers[moved], violation[moved], _ = score_poses(
        *view, rotations[moved, :best], translations[moved, :best], *window, registration
    )
    ranking = ranking.gather(1, order)
    ranking[moved, :1] = score_poses(
        *view, rotations[moved, :1], translations[moved, :1], *window, registration, footprint
    )[2]
    return TemplateFit(
        rotations=rotations[:, :best],
        translations=translations[:, :best],
        inliers=inliers,
        violation=violation,
        alternative_rotations=rotations,
        alternative_translations=translations,
        alternative_ranking=ranking,
    )

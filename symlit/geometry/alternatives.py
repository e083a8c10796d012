"""The poses a view leaves open: alternatives to a registration's best pose.

A partial view may fit several poses of a model equally well: a mug turned about its axis
while its handle stays hidden behind its body, a box whose faces look alike. The best pose
is turned about each principal axis of its model, each turned pose registered again by a
few ICP steps and ranked like the registration's own poses
(:func:`symlit.geometry.registration.score_poses`). The poses ranked about as well as the
best one are what the view cannot tell apart; how many of them pose the same plane is that
plane's consensus (:func:`symlit.geometry.symmetry.plane_consensus`). Batched over objects
``B``; camera frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import Tensor

from symlit.geometry.planes import axis_angle_rotations, principal_frame
from symlit.geometry.registration import (
    RegistrationConfig,
    TemplateFit,
    Templates,
    icp,
    score_poses,
)


@dataclass(frozen=True)
class AlternativesConfig:
    """Settings of :func:`with_alternatives` (the values live in
    ``conf/verification/default.yaml``, ``templates.alternatives``).

    Attributes:
        turns: turns about each principal axis of the model by every multiple of
            ``360 / turns`` degrees (0 or 1: none).
    """

    turns: int

    def __post_init__(self) -> None:
        if self.turns < 0:
            raise ValueError(f"alternatives need turns >= 0, got {self.turns}")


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
    again in ``coarse_iterations`` ICP steps with all the observed points and ranked, added
    to its alternatives. They never replace the best poses: letting a turned pose that
    ranks higher take the best pose's place lowers the real frames' Table 1
    (docs/results.md).

    Args:
        observed: (B, N, 3) observed points, camera frame, metres.
        templates: one row per object (its grid built where it has none of
            ``registration``'s size); fit: their registration.
        depth: (B, S, S) depth windows, metres; intrinsics (B, 3, 3).
        registration: the registration's settings; config: the alternatives'.
    """
    if config.turns < 2:
        return fit
    rotations, translations = turned_poses(
        fit.rotations[:, 0], fit.translations[:, 0], templates.points, config.turns
    )
    templates = templates.with_grid(registration.grid_cells, registration.grid_neighbours)
    steps = registration.coarse_iterations
    rotations, translations = icp(observed, templates, rotations, translations, steps, registration)
    *_, ranking = score_poses(
        observed, templates, rotations, translations, depth, intrinsics, registration
    )
    return replace(
        fit,
        alternative_rotations=torch.cat([fit.alternative_rotations, rotations], 1),
        alternative_translations=torch.cat([fit.alternative_translations, translations], 1),
        alternative_ranking=torch.cat([fit.alternative_ranking, ranking], 1),
    )

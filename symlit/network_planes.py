"""From the network's outputs to planes: the RANSAC of its point-wise votes (the paper's
fusion), then, with a verification, every candidate (the RANSAC's planes, the network's
proposals, the class model's posed planes: :mod:`symlit.class_prior`) scored against the
frame (:mod:`symlit.verification`), and the axes. Batched over objects ``B``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

import torch
from torch import Tensor

from symlit.axis_fusion import AxisFusionConfig, fuse_axes
from symlit.class_prior import TemplateCandidates, template_candidates
from symlit.detections import FusedAxes, FusedPlanes
from symlit.geometry import Templates, plane_from_normal_point, principal_planes
from symlit.inference import RansacConfig, fuse_planes
from symlit.verification import (
    ORIGIN_SCORES,
    PRINCIPAL,
    PROPOSAL,
    RANSAC,
    TEMPLATE,
    TEMPLATE_CONSENSUS,
    TEMPLATE_LATER,
    CandidateFeatures,
    VerificationConfig,
    frame_axes,
    verify_planes,
)


@dataclass(frozen=True)
class InferenceConfig:
    """From the network's outputs to planes (the values live in ``conf/inference/``; built
    by ``hydra.utils.instantiate(cfg.inference)``).

    Attributes:
        ransac: the three-step RANSAC of the point-wise votes.
        verification: the verification of its planes and of the other candidates, or
            None for the RANSAC's planes and confidences alone (the paper's fusion).
        axes: the fusion of the axis head's votes (networks with axes), or None.
    """

    ransac: RansacConfig
    verification: VerificationConfig | None
    axes: AxisFusionConfig | None


def candidate_planes(
    points: Tensor,
    fused: FusedPlanes,
    proposal_normals: Tensor | None,
    proposal_points: Tensor | None,
    principal: bool,
    template: TemplateCandidates | None = None,
) -> tuple[Tensor, Tensor, Tensor, dict[str, Tensor]]:
    """Every candidate of each object: the RANSAC planes, the proposals, the principal
    planes and the model's posed planes (``template``).

    Returns:
        planes (B, H, 4) camera frame, mask (B, H), source codes (B, H), and the
        :data:`ORIGIN_SCORES` and :data:`TEMPLATE_CONSENSUS` (B, H) each.
    """
    parts = [plane_from_normal_point(fused.normals, fused.points)]
    masks = [fused.mask]
    codes = [torch.full_like(fused.mask, RANSAC, dtype=torch.int64)]
    scores = {
        name: [torch.zeros_like(fused.confidence)] for name in (*ORIGIN_SCORES, TEMPLATE_CONSENSUS)
    }
    scores["ransac_score"] = [fused.confidence]
    extra = []
    if proposal_normals is not None and proposal_points is not None:
        extra.append((plane_from_normal_point(proposal_normals, proposal_points), PROPOSAL))
    if principal:
        extra.append((principal_planes(points), PRINCIPAL))
    for planes, code in extra:
        parts.append(planes.to(points.dtype))
        masks.append(torch.ones_like(planes[..., 0], dtype=torch.bool))
        codes.append(torch.full_like(planes[..., 0], code, dtype=torch.int64))
        for name in scores:
            scores[name].append(torch.zeros_like(planes[..., 0]))
    if template is not None:
        parts.append(template.planes)
        masks.append(template.mask)
        later = torch.arange(template.mask.shape[1], device=template.mask.device)
        later = later >= template.planes_per_pose  # poses best first
        codes.append(torch.where(later, TEMPLATE_LATER, TEMPLATE).expand_as(template.mask))
        scores["ransac_score"].append(torch.zeros_like(template.inliers))
        scores["template_inliers"].append(template.inliers)
        scores["template_violation"].append(template.violation)
        scores[TEMPLATE_CONSENSUS].append(template.consensus)
    return (
        torch.cat(parts, 1),
        torch.cat(masks, 1),
        torch.cat(codes, 1),
        {name: torch.cat(values, 1) for name, values in scores.items()},
    )


def verify_network_planes(
    points: Tensor,
    outputs: Mapping[str, Tensor],
    depth: Tensor,
    intrinsics: Tensor,
    config: InferenceConfig,
    generator: torch.Generator | None = None,
    plane_limits: Tensor | None = None,
    templates: Templates | None = None,
    registration_generator: torch.Generator | None = None,
    colours: Tensor | None = None,
) -> tuple[FusedPlanes, FusedPlanes, CandidateFeatures]:
    """RANSAC fusion of the network's votes, then verification of every candidate
    (:func:`verify_planes`; ``config.verification`` must be set).

    Args:
        points: (B, N, 3) camera frame, metres.
        outputs: the network's outputs (``onplane_logits``, ``normals``, optionally
            ``proposal_normals`` and ``proposal_points``), any float dtype.
        depth: (B, S, S) depth windows, metres; intrinsics (B, 3, 3) their camera matrices.
        config: settings.
        generator: seeds the hypothesis draws and point subsets (on the points' device).
        plane_limits: optional (B,) the most planes per object (:func:`class_plane_limits`).
        templates: optional, each object's class model (one row per object); its planes
            are candidates where ``config.verification.templates`` is set.
        registration_generator: seeds the templates' registration apart from the fusion,
            so that its poses do not depend on the network's outputs (those of
            ``method=registration`` with the same seed); None: ``generator``.
        colours: optional (B, N) the points' grey levels in [0, 1], for the templates'
            registration (:func:`symlit.class_prior.template_candidates`).

    Returns:
        what :func:`verify_planes` returns: the kept planes, every scored candidate and the
        candidates' features.
    """
    return _verify(
        points,
        outputs,
        depth,
        intrinsics,
        config,
        generator,
        plane_limits,
        templates,
        registration_generator,
        colours,
    )[:3]


def _verify(
    points: Tensor,
    outputs: Mapping[str, Tensor],
    depth: Tensor,
    intrinsics: Tensor,
    config: InferenceConfig,
    generator: torch.Generator | None,
    plane_limits: Tensor | None,
    templates: Templates | None,
    registration_generator: torch.Generator | None,
    colours: Tensor | None,
) -> tuple[FusedPlanes, FusedPlanes, CandidateFeatures, TemplateCandidates | None]:
    """:func:`verify_network_planes`, and what the templates' registration gave (None
    without templates)."""
    verification = config.verification
    if verification is None:
        raise ValueError("verify_network_planes needs an inference config with verification")
    fused, onplane, normals = _fuse_outputs(points, outputs, config, generator)
    proposals = [outputs.get(key) for key in ("proposal_normals", "proposal_points")]
    if proposals[0] is not None and proposals[1] is not None:
        proposals = [tensor.to(points.dtype) for tensor in proposals]
    template = None
    if verification.templates is not None and templates is not None:
        registering = generator if registration_generator is None else registration_generator
        template = template_candidates(
            points, templates, depth, intrinsics, verification.templates, registering, colours
        )
    planes, mask, sources, scores = candidate_planes(
        points, fused, *proposals, verification.principal_planes, template
    )
    verified = verify_planes(
        points,
        onplane,
        normals,
        planes,
        mask,
        sources,
        scores,
        depth,
        intrinsics,
        verification,
        generator,
        plane_limits,
    )
    return (*verified, template)


def _fuse_outputs(
    points: Tensor,
    outputs: Mapping[str, Tensor],
    config: InferenceConfig,
    generator: torch.Generator | None,
) -> tuple[FusedPlanes, Tensor, Tensor]:
    """The RANSAC planes of the outputs, and the on-plane probabilities and normals in the
    points' dtype (the fusion measures millimetres: float32 under mixed precision too)."""
    onplane = torch.sigmoid(outputs["onplane_logits"].to(points.dtype))
    normals = outputs["normals"].to(points.dtype)
    return (
        fuse_planes(points, onplane, normals, config.ransac, generator=generator),
        onplane,
        normals,
    )


def detect_network(
    points: Tensor,
    outputs: Mapping[str, Tensor],
    depth: Tensor,
    intrinsics: Tensor,
    config: InferenceConfig,
    generator: torch.Generator | None = None,
    plane_limits: Tensor | None = None,
    templates: Templates | None = None,
    registration_generator: torch.Generator | None = None,
    colours: Tensor | None = None,
    axis_generator: torch.Generator | None = None,
    axis_prior: Tensor | None = None,
) -> tuple[FusedPlanes, FusedAxes | None]:
    """The network's planes and axes (the arguments are :func:`verify_network_planes`',
    and ``axis_generator``: seeds the axis search apart from the planes, so that searching
    axes leaves the planes as they are, None: ``generator``; ``axis_prior``: optional (B,)
    bool, False where the object's class has no axis (:func:`class_axis_prior`), used
    with ``config.verification.class_prior``).

    Planes: RANSAC fusion of the votes, then (unless ``config.verification`` is None)
    verification of every candidate. Axes: an object of a known class with templates
    registered (that know the axes) gets its class's annotated axis as posed by the best
    registration (or no axis, where the class has none); the others the fused votes of
    the axis head (:func:`detect_network_axes`), or, for a network without it, the axis
    searched in the frame (``config.verification.axes``:
    :func:`symlit.verification.frame_axes`; none for a class without an axis under the
    class prior); None where none of these gives any.
    """
    head = detect_network_axes(points, outputs, config)
    if config.verification is None:
        return _fuse_outputs(points, outputs, config, generator)[0], head
    detected, _, _, template = _verify(
        points,
        outputs,
        depth,
        intrinsics,
        config,
        generator,
        plane_limits,
        templates,
        registration_generator,
        colours,
    )
    prior = None if template is None else template.axes
    # An object whose class model is registered has its class's axis, or none.
    known = None if prior is None else template.mask.any(-1, keepdim=True) | prior.mask  # (B, 1)
    votes = head
    if votes is None and config.verification.axes is not None:
        searching = generator if axis_generator is None else axis_generator
        skipped = known
        if axis_prior is not None and config.verification.class_prior:
            ruled_out = ~axis_prior[:, None]
            skipped = ruled_out if skipped is None else skipped | ruled_out
        votes = _searched_axes(points, depth, intrinsics, config, searching, skipped)
    if prior is None:
        return detected, votes
    if votes is None:
        return detected, prior
    return detected, FusedAxes(
        directions=torch.where(known[..., None], prior.directions, votes.directions),
        points=torch.where(known[..., None], prior.points, votes.points),
        confidence=torch.where(known, prior.confidence, votes.confidence),
        mask=torch.where(known, prior.mask, votes.mask),
    )


def _searched_axes(
    points: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: InferenceConfig,
    generator: torch.Generator | None,
    skipped: Tensor | None,
) -> FusedAxes:
    """:func:`symlit.verification.frame_axes` of the objects not ``skipped`` (B, 1) (all
    where None), no axis for the others."""
    rows = torch.arange(points.shape[0], device=points.device)
    if skipped is not None:
        rows = rows[~skipped[:, 0]]
    axes = FusedAxes.empty(points.shape[0], 1, device=points.device)
    if len(rows) == 0:
        return axes
    found = frame_axes(points[rows], depth[rows], intrinsics[rows], config.verification, generator)
    if len(rows) == points.shape[0]:
        return found
    for field in fields(FusedAxes):
        slots = getattr(axes, field.name)
        slots[rows] = getattr(found, field.name).to(slots.dtype)
    return axes


def detect_network_axes(
    points: Tensor, outputs: Mapping[str, Tensor], config: InferenceConfig
) -> FusedAxes | None:
    """The axes of a network with the axis head (:func:`symlit.axis_fusion.fuse_axes`), or
    None for a network without it or an inference config without ``axes``."""
    if config.axes is None or "axis_logits" not in outputs:
        return None
    return fuse_axes(
        points,
        torch.sigmoid(outputs["axis_logits"].to(points.dtype)),
        outputs["axis_directions"].to(points.dtype),
        outputs["axis_feet"].to(points.dtype),
        config.axes,
    )


def class_plane_limits(planes_per_class: Sequence[int] | None, class_ids: Tensor) -> Tensor | None:
    """(B,) the annotated plane count of each object's class (``planes_per_class[c - 1]``;
    no limit for class 0, unknown, nor for an id the table does not cover), or None where
    no table is known (e.g. checkpoints written before it was stored)."""
    if planes_per_class is None:
        return None
    unlimited = torch.iinfo(torch.int64).max
    table = torch.tensor([unlimited, *planes_per_class], device=class_ids.device)
    known = (class_ids >= 0) & (class_ids < len(table))
    return table[torch.where(known, class_ids, 0)]


def class_axis_prior(axis_mask: Tensor | None, class_ids: Tensor) -> Tensor | None:
    """(B,) bool, whether each object's class may have a rotation axis: False for a known
    class whose annotation has none (``axis_mask`` (C + 1,), the class templates' rows,
    row 0 the unknown class), True for class 0 and for an id the rows do not cover; None
    where no table is known (templates stored before they held axes, or none)."""
    if axis_mask is None:
        return None
    known = (class_ids > 0) & (class_ids < len(axis_mask))
    return ~known | axis_mask.to(class_ids.device)[torch.where(known, class_ids, 0)]

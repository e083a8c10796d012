"""Verification of candidate planes against the frame, and their calibrated confidence.

Batched over objects ``B`` and candidates ``H`` (CPU or GPU). Per object:

1. candidates: the RANSAC planes of the network's votes, the network's plane proposals,
   the three principal planes of the observed cloud, the modes of the planes proposed
   by point pairs whose normals mirror each other (the geometric baseline's hypotheses;
   normals estimated from the points themselves) and, where the object's class is known,
   the annotated planes of its model registered to the observed points (the class
   prior: :func:`symlit.geometry.registration.fit_template`, a few poses each); for an
   object without posed model planes, each candidate also turned onto the nearest of the
   most common directions of the object's surface normals, where one lies within
   ``snap_angle`` (a box's mirror planes lie parallel to its faces:
   :func:`symlit.geometry.snapped_planes`);
2. each is refined on the observed points by a light symmetric fit
   (:func:`symlit.geometry.symmetric_fit`: the mirrored cloud is pulled onto the observed
   one) and, with ``keep_unrefined``, scored both as proposed and as fitted;
3. evidence from the frame (:class:`CandidateFeatures`): the share of points whose mirror
   image lands on the observed surface with a compatible normal, the share whose mirror
   image lands in space the depth image saw as empty, the share of points far enough from
   the plane to tell, the agreement of the network's point-wise votes and, for a model's
   planes, how well its pose explains the view;
4. a calibrated confidence, ``sigmoid(bias + sum_k w_k feature_k)``: a logistic model
   fitted on candidates of a synthetic validation split labelled by Table 1's matching
   rule (``benchmarks/calibrate_verification.py``; the weights live in
   ``conf/verification/default.yaml``), one for the objects a class model poses planes for
   and one, fitted on their candidates alone, for the others (no class model: the
   network's votes and the frame decide), times, for a candidate that agrees with a posed
   model plane, that plane's consensus (:attr:`TemplateCandidates.consensus`): the share
   of the poses that explain the view about as well that pose it too, 1 where the view
   decides and less where it cannot (a mug whose handle is hidden); any other candidate
   of an object with posed planes takes the least of their consensuses;
5. greedy selection: a candidate is dropped when a more confident kept plane is a
   near-duplicate of it or oblique to it (a bounded object's reflective planes are
   mutually perpendicular), and, with the class prior, once the object has as many planes
   as its class has in the training annotation.

An object no class model poses an axis for may get one searched in its frame
(:func:`frame_axes`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

import torch
from torch import Tensor

from symlit.class_prior import TemplateConfig
from symlit.detections import FusedAxes, FusedPlanes
from symlit.geometry import (
    estimate_normals,
    landing_distance,
    mirror_evidence,
    mirror_pair_planes,
    plane_from_normal_point,
    plane_modes,
    plane_normal_point,
    same_plane,
    select_planes,
    signed_distance,
    snapped_planes,
    surface_directions,
    symmetric_fit,
    with_perpendicular,
)
from symlit.geometry.axis_search import AxisSearchConfig, axis_hypotheses, score_axes
from symlit.geometry.sampling import random_subset

#: Where a candidate comes from (the ``sources`` codes of :func:`verify_planes`): the
#: RANSAC, a plane proposal, a principal plane, a mirror-pair mode, an annotated plane of
#: the class model in the registration's best pose or in one of its later poses.
RANSAC, PROPOSAL, PRINCIPAL, MIRROR_PAIRS, TEMPLATE, TEMPLATE_LATER = 0, 1, 2, 3, 4, 5

#: The per-candidate scores its origin gives (0 for candidates of other origins).
ORIGIN_SCORES = ("ransac_score", "template_inliers", "template_violation")

#: The origin score of a model plane that is no feature itself: its consensus
#: (:attr:`TemplateCandidates.consensus`), which scales the confidence of the candidates
#: that agree with it.
TEMPLATE_CONSENSUS = "template_consensus"


@dataclass(frozen=True)
class VerificationConfig:
    """Settings of the verification (the values live in ``conf/verification/default.yaml``).

    Attributes:
        evidence_points: points per object the candidates are tested against (a random
            subset of the sample's).
        scored_points: of those, points reflected to score each candidate.
        fit_points: of those, points reflected in each fitting step.
        neighbours: k of the normal estimate.
        fit_radii: correspondence radius of each symmetric-fitting step, metres (empty:
            no refinement).
        correspondence_angle: a correspondence's normals must agree this well, degrees.
        normal_weight: metres per unit of mirrored-normal residual in the fit.
        keep_unrefined: score every candidate both as proposed and after fitting.
        match_spacing: a mirrored point lands on the surface within this many point
            spacings ...
        min_match_distance: ... and at least this distance, metres.
        free_space_margin: a mirrored point this far (metres) in front of the measured
            depth contradicts the plane.
        vote_distance: points this close to a plane (metres) are its votes.
        vote_angle: a vote's predicted normal agrees within this many degrees.
        principal_planes: add the observed cloud's three principal planes as candidates.
        pair_hypotheses: add this many modes of the planes proposed by point pairs whose
            estimated normals mirror each other (the geometric baseline's hypotheses; 0:
            none) ...
        pair_samples: ... from this many random pairs ...
        pair_normal_angle: ... whose normals mirror each other within this, degrees ...
        min_pair_separation: ... at least this far apart, metres;
        cluster_angle: planes closer than this (degrees) ...
        cluster_distance: ... and this (metres) vote for one mode.
        surface_directions: the candidates of an object without posed model planes (and
            with planes to keep, under the class prior) are also tried turned onto the
            nearest of this many most common directions of the object's surface normals
            (:func:`symlit.geometry.surface_directions`; from 2, and the direction
            perpendicular to the first two, :func:`symlit.geometry.with_perpendicular`;
            0: none) ...
        snap_angle: ... within this, degrees.
        templates: the class prior, or None for none.
        axes: the rotation axis of an object no class model poses one for, searched in
            the frame (:func:`frame_axes`), or None for none.
        calibration: the logistic model of the candidates of an object a class model
            poses planes for, ``bias`` and one weight per :class:`CandidateFeatures` field.
        calibration_without_model: the same for the candidates of every other object
            (``templates`` None, or a class without a model), fitted on such candidates
            alone: their features lack the model's evidence.
        merge_angle: kept planes closer than this (degrees) ...
        merge_distance: ... and this (metres, offsets at the centroid) are duplicates.
        orthogonal_tolerance: kept planes are perpendicular within this, degrees.
        min_confidence: candidates below this confidence are dropped.
        class_prior: keep at most as many planes per object as its class has in the
            training data's annotation (where the caller knows them).
        max_planes: planes returned per object.
    """

    evidence_points: int
    scored_points: int
    fit_points: int
    neighbours: int
    fit_radii: Sequence[float]
    correspondence_angle: float
    normal_weight: float
    keep_unrefined: bool
    match_spacing: float
    min_match_distance: float
    free_space_margin: float
    vote_distance: float
    vote_angle: float
    principal_planes: bool
    pair_hypotheses: int
    pair_samples: int
    pair_normal_angle: float
    min_pair_separation: float
    cluster_angle: float
    cluster_distance: float
    surface_directions: int
    snap_angle: float
    templates: TemplateConfig | None
    axes: AxisSearchConfig | None
    calibration: Mapping[str, float]
    calibration_without_model: Mapping[str, float]
    merge_angle: float
    merge_distance: float
    orthogonal_tolerance: float
    min_confidence: float
    class_prior: bool
    max_planes: int

    def __post_init__(self) -> None:
        expected = {"bias", *CandidateFeatures.names()}
        for name in ("calibration", "calibration_without_model"):
            given = set(getattr(self, name))
            if given != expected:
                raise ValueError(
                    f"verification.{name} needs exactly the keys {sorted(expected)}, got "
                    f"{sorted(given)}"
                )
        if self.surface_directions < 0 or not 0 <= self.snap_angle <= 90:
            raise ValueError(
                "verification needs surface_directions >= 0 and snap_angle in 0..90 degrees, "
                f"got {self.surface_directions} and {self.snap_angle}"
            )
        for name in ("scored_points", "fit_points"):
            if not 0 < getattr(self, name) <= self.evidence_points:
                raise ValueError(
                    f"verification.{name} must lie in 1..evidence_points "
                    f"({self.evidence_points}), got {getattr(self, name)}"
                )


@dataclass
class CandidateFeatures:
    """The evidence for each candidate, (B, H) each, the inputs of the calibrated score.

    Attributes:
        fit: share of the informative points whose mirror image lands on the surface.
        violation: share of the informative points whose mirror image lands in free space.
        informative: share of the points far enough from the plane to tell.
        onplane: mean on-plane probability of the points near the plane.
        support: share of the object's on-plane probability mass near the plane with
            agreeing predicted normals.
        ransac_score: the RANSAC's own confidence (0 for other candidates).
        template_inliers: for a model's plane, the share of the observed points its
            model's pose explains (0 for other candidates) ...
        template_violation: ... and the share of the posed model the camera saw through.
        template_agreement: 1 where the candidate is one of the model planes of the best
            pose (as posed) within the agreement thresholds, else 0 (0 without templates);
            the later poses' planes are candidates, but lend no agreement.
        is_ransac, is_proposal, is_principal, is_pair, is_template: the candidate's
            origin, 0 or 1 (is_template: a model plane of any pose).
        is_refined: 1 for a candidate after symmetric fitting, 0 as proposed.
    """

    fit: Tensor
    violation: Tensor
    informative: Tensor
    onplane: Tensor
    support: Tensor
    ransac_score: Tensor
    template_inliers: Tensor
    template_violation: Tensor
    template_agreement: Tensor
    is_ransac: Tensor
    is_proposal: Tensor
    is_principal: Tensor
    is_pair: Tensor
    is_template: Tensor
    is_refined: Tensor

    @classmethod
    def names(cls) -> list[str]:
        return [field.name for field in fields(cls)]

    def stack(self) -> Tensor:
        """(B, H, F) in :meth:`names` order."""
        return torch.stack([getattr(self, name) for name in self.names()], dim=-1)


def without_model_planes(is_model_plane: Tensor, candidate_mask: Tensor) -> Tensor:
    """(B, 1) bool: the objects none of whose candidates (B, H) is a posed model plane,
    whose candidates ``calibration_without_model`` scores."""
    return ~(candidate_mask & is_model_plane).any(1, keepdim=True)


def calibrated_confidence(features: CandidateFeatures, calibration: Mapping[str, float]) -> Tensor:
    """``sigmoid(bias + sum_k w_k f_k)``: (B, H) in (0, 1)."""
    logit = torch.full_like(features.fit, float(calibration["bias"]))
    for name in features.names():
        logit = logit + float(calibration[name]) * getattr(features, name)
    return torch.sigmoid(logit)


def vote_features(
    points: Tensor,
    onplane: Tensor,
    predicted_normals: Tensor,
    planes: Tensor,
    config: VerificationConfig,
) -> tuple[Tensor, Tensor]:
    """How the network's point-wise votes agree with each plane.

    Args:
        points: (B, N, 3), onplane: (B, N) probabilities, predicted_normals: (B, N, 3).
        planes: (B, H, 4) in the points' frame.

    Returns:
        onplane (B, H): mean probability of the points within ``vote_distance``; support
        (B, H): their probability mass whose normals agree within ``vote_angle``, over the
        object's whole mass.
    """
    near = signed_distance(points[:, None], planes).abs() < config.vote_distance  # (B, H, N)
    agreement = (planes[..., :3] @ predicted_normals.transpose(1, 2)).abs()
    agrees = near & (agreement >= math.cos(math.radians(config.vote_angle)))
    mass = onplane[:, None]
    near_count = near.sum(-1).clamp_min(1).to(points.dtype)
    mean_onplane = (mass * near).sum(-1) / near_count
    support = (mass * agrees).sum(-1) / onplane.sum(-1, keepdim=True).clamp_min(1e-9)
    return mean_onplane, support


def pair_candidates(
    points: Tensor,
    normals: Tensor,
    config: VerificationConfig,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor]:
    """The modes of the mirror-pair planes of each object (object-centred), padded.

    Args:
        points: (B, N, 3) object-centred, metres; normals: (B, N, 3) estimated unit normals.

    Returns:
        planes (B, K, 4) and mask (B, K), ``K = pair_hypotheses``.
    """
    planes, keep = mirror_pair_planes(
        points,
        normals,
        config.pair_samples,
        config.pair_normal_angle,
        config.min_pair_separation,
        generator,
    )
    return plane_modes(
        planes, keep, config.pair_hypotheses, config.cluster_angle, config.cluster_distance
    )


def verify_planes(
    points: Tensor,
    onplane: Tensor,
    predicted_normals: Tensor,
    candidates: Tensor,
    candidate_mask: Tensor,
    sources: Tensor,
    origin_scores: Mapping[str, Tensor],
    depth: Tensor,
    intrinsics: Tensor,
    config: VerificationConfig,
    generator: torch.Generator | None = None,
    plane_limits: Tensor | None = None,
) -> tuple[FusedPlanes, FusedPlanes, CandidateFeatures]:
    """Refine, score and select candidate planes (see the module docstring).

    Args:
        points: (B, N, 3) the objects' observed points, camera frame, metres.
        onplane: (B, N) the network's on-plane probabilities; predicted_normals (B, N, 3).
        candidates: (B, H, 4) camera-frame planes; candidate_mask (B, H) real ones.
        sources: (B, H) int64 origin codes (:data:`RANSAC`, :data:`PROPOSAL`,
            :data:`PRINCIPAL`, :data:`TEMPLATE`, :data:`TEMPLATE_LATER`; the
            :data:`MIRROR_PAIRS` candidates are added here).
        origin_scores: (B, H) each, the scores of :data:`ORIGIN_SCORES` and
            :data:`TEMPLATE_CONSENSUS` (0 where the candidate's origin gives none).
        depth: (B, S, S) each object's depth window, metres (0: no reading);
            intrinsics (B, 3, 3) its camera matrix.
        config: settings.
        generator: draws the point subsets (on the points' device).
        plane_limits: optional (B,) int64, the most planes kept per object (the class
            prior; used when ``config.class_prior``).

    Returns:
        the kept planes (``max_planes`` slots, best first); every scored candidate with
        its confidence (the H given, then the mirror-pair modes, then with
        ``surface_directions``, where an object has no posed model planes, all of these
        turned onto the surface directions; with
        ``keep_unrefined`` all of these as proposed, then as fitted); and their features.
    """
    batch, count, _ = points.shape
    device, dtype = points.device, points.dtype
    centroid = points.mean(dim=1)
    centred = points - centroid[:, None]
    # Padded slots carry any plane (their normals may be zero); they are never kept.
    placeholder = plane_from_normal_point(torch.eye(3, dtype=dtype, device=device)[0], centroid)
    candidates = torch.where(candidate_mask[..., None], candidates, placeholder[:, None])
    # Planes in the object-centred frame: n . (x + c) + d = n . x + (d + n . c).
    planes = torch.cat(
        [
            candidates[..., :3],
            candidates[..., 3:] + (candidates[..., :3] * centroid[:, None]).sum(-1, keepdim=True),
        ],
        dim=-1,
    )
    keep = min(config.evidence_points, count)
    evidence_points, subset = random_subset(centred, keep, generator)
    normals, spacing = estimate_normals(evidence_points, min(config.neighbours, keep - 1))
    if config.pair_hypotheses > 0:
        pairs = pair_candidates(evidence_points, normals, config, generator)
        planes = torch.cat([planes, pairs[0]], dim=1)
        candidate_mask = torch.cat([candidate_mask, pairs[1]], dim=1)
        sources = torch.cat(
            [sources, torch.full_like(pairs[1], MIRROR_PAIRS, dtype=torch.int64)], 1
        )
        origin_scores = {
            name: torch.cat([score, torch.zeros_like(pairs[1], dtype=dtype)], 1)
            for name, score in origin_scores.items()
        }
    # The turns serve the objects without posed model planes: where the class model is
    # registered its planes are the view's, and the turns add nothing but time (as for an
    # object whose class keeps no plane).
    limits = plane_limits if config.class_prior else None
    model = (sources == TEMPLATE) | (sources == TEMPLATE_LATER)
    without_model = without_model_planes(model, candidate_mask)
    unposed = without_model if limits is None else without_model & (limits[:, None] > 0)
    if config.surface_directions > 0 and bool(unposed.any()):
        directions = surface_directions(normals, config.surface_directions, config.cluster_angle)
        if config.surface_directions >= 2:
            directions = with_perpendicular(*directions)
        own = candidate_mask & ~model & unposed
        turned, turned_mask = snapped_planes(planes, own, *directions, config.snap_angle)
        planes = torch.cat([planes, turned], dim=1)
        candidate_mask = torch.cat([candidate_mask, turned_mask], dim=1)
        sources = sources.repeat(1, 2)
        origin_scores = {name: score.repeat(1, 2) for name, score in origin_scores.items()}
    refined = torch.zeros_like(candidate_mask, dtype=dtype)
    if config.fit_radii:
        fitted = symmetric_fit(
            evidence_points,
            normals,
            planes,
            # The subset is in random order: its first points are a random sample too.
            subset.new_tensor(range(min(config.fit_points, keep))).expand(batch, -1),
            [float(r) for r in config.fit_radii],
            config.correspondence_angle,
            config.normal_weight,
            candidate_mask,
        )
        if config.keep_unrefined:  # the evidence decides between a candidate and its fit
            planes = torch.cat([planes, fitted], dim=1)
            candidate_mask = candidate_mask.repeat(1, 2)
            sources = sources.repeat(1, 2)
            origin_scores = {name: score.repeat(1, 2) for name, score in origin_scores.items()}
            refined = torch.cat([refined, torch.ones_like(refined)], dim=1)
        else:
            planes = fitted
            refined = torch.ones_like(refined)
    match_distance = landing_distance(spacing, config.match_spacing, config.min_match_distance)
    evidence = mirror_evidence(
        evidence_points,
        normals,
        planes,
        match_distance.to(dtype),
        config.correspondence_angle,
        free_space=(centroid, depth, intrinsics, config.free_space_margin),
        sources=subset.new_tensor(range(min(config.scored_points, keep))).expand(batch, -1),
        hypothesis_mask=candidate_mask,
    )
    mean_onplane, support = vote_features(centred, onplane, predicted_normals, planes, config)
    agreement = torch.zeros_like(refined)
    held = torch.ones_like(refined)  # the consensus the confidence is scaled by
    if config.templates is not None:
        posed = candidate_mask & (sources == TEMPLATE) & (refined == 0)
        close = same_plane(
            planes, planes, config.templates.agreement_angle, config.templates.agreement_distance
        )
        agrees = close & posed[:, None, :]
        agreement = agrees.any(-1).to(dtype)
        consensus = origin_scores[TEMPLATE_CONSENSUS].to(dtype)
        # A candidate of no posed plane is held no surer than the least sure of them, so
        # that the consensus never ranks it above a posed plane it did not rank above.
        least = torch.where(posed, consensus, torch.inf).amin(-1, keepdim=True)
        least = torch.where(least.isinf(), 1.0, least)
        held = torch.where(agrees, consensus[:, None, :], 0.0).amax(-1)
        held = torch.where(agrees.any(-1), held, least)
    features = CandidateFeatures(
        fit=evidence.fit,
        violation=evidence.violation,
        informative=evidence.informative,
        onplane=mean_onplane,
        support=support,
        **{name: origin_scores[name].to(dtype) for name in ORIGIN_SCORES},
        template_agreement=agreement,
        is_ransac=(sources == RANSAC).to(dtype),
        is_proposal=(sources == PROPOSAL).to(dtype),
        is_principal=(sources == PRINCIPAL).to(dtype),
        is_pair=(sources == MIRROR_PAIRS).to(dtype),
        is_template=((sources == TEMPLATE) | (sources == TEMPLATE_LATER)).to(dtype),
        is_refined=refined,
    )
    confidence = torch.where(
        without_model,
        calibrated_confidence(features, config.calibration_without_model),
        calibrated_confidence(features, config.calibration),
    )
    confidence = confidence * held
    confidence = torch.where(candidate_mask, confidence, torch.zeros_like(confidence))
    normals_out, closest = plane_normal_point(planes)
    # Every candidate, refined and scored, its point the plane's nearest to the centroid
    # (Table 1 measures offsets at the predicted point).
    scored = FusedPlanes(
        normals=normals_out,
        points=closest + centroid[:, None],
        confidence=confidence,
        mask=candidate_mask,
    )
    picks, kept = select_planes(
        planes,
        confidence,
        candidate_mask & (confidence >= config.min_confidence),
        config.max_planes,
        config.merge_angle,
        config.merge_distance,
        config.orthogonal_tolerance,
        limits,
    )
    index = picks[..., None].expand(-1, -1, 3)
    detected = FusedPlanes(
        normals=scored.normals.gather(1, index),
        points=scored.points.gather(1, index),
        confidence=torch.where(
            kept, confidence.gather(1, picks), torch.zeros_like(picks, dtype=dtype)
        ),
        mask=kept,
    )
    return detected, scored, features


def frame_axes(
    points: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: VerificationConfig,
    generator: torch.Generator | None = None,
) -> FusedAxes:
    """Each object's rotation axis from its frame alone (``config.axes``; the search of
    :mod:`symlit.geometry.axis_search`): hypotheses from the normal lines of
    ``evidence_points`` of its points (normals estimated as for the planes), scored by
    rotating the points about them and by how many of the normal lines meet them.

    Args:
        points: (B, N, 3) the objects' observed points, camera frame, metres.
        depth: (B, S, S) depth windows, metres; intrinsics (B, 3, 3).
        config: settings (``axes`` must be set).
        generator: draws the point subsets (on the points' device).

    Returns:
        one axis slot per object (camera frame), masked where every hypothesis scores 0.
    """
    search = config.axes
    if search is None:
        raise ValueError("frame_axes needs verification.axes")
    centroid = points.mean(dim=1)
    keep = min(config.evidence_points, points.shape[1])
    evidence_points, _ = random_subset(points - centroid[:, None], keep, generator)
    normals, spacing = estimate_normals(evidence_points, min(config.neighbours, keep - 1))
    hypotheses = axis_hypotheses(evidence_points, normals, search, generator)
    match_distance = landing_distance(spacing, config.match_spacing, config.min_match_distance)
    # The subset is in random order: its first points are a random sample too.
    sources = torch.arange(min(search.evidence_points, keep), device=points.device)
    direction, point, confidence = score_axes(
        evidence_points,
        normals,
        hypotheses,
        search,
        match_distance.to(points.dtype),
        config.correspondence_angle,
        sources.expand(points.shape[0], -1),
        (centroid, depth, intrinsics, config.free_space_margin),
    )
    return FusedAxes(
        directions=direction[:, None],
        points=(point + centroid)[:, None],
        confidence=confidence[:, None],
        mask=(confidence > 0)[:, None],
    )

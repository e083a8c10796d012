"""The field's other plane figures, on the same predictions as Table 1.

- **One-to-one F1** (``fscore``): per instance, the predictions at or above a confidence
  threshold are matched one to one to the GT planes (Hungarian assignment,
  ``scipy.optimize.linear_sum_assignment``) among the pairs that match by the paper's rule
  (within ``angle_threshold`` degrees and ``d_th`` metres, DESIGN.md section 4); matched
  pairs are true positives, the other predictions false positives, the other GT planes
  false negatives. F1 = 2 TP / (2 TP + FP + FN), summed over instances, at the threshold
  that maximises it. Unlike Table 1's rule, a second prediction of one GT plane is a false
  positive here.
- **Errors of matched planes** (``errors``): for every GT plane matched by the paper's rule,
  the angle (degrees, sign-free) and offset (metres, ``|n_gt . (c - c_gt)|``) of its most
  confident matching prediction: median, and the share within 5, 10 and 15 degrees.

- **SymmetryNet's dense reflective error** (``symmetrynet``; Shi et al., SIGGRAPH Asia
  2020, public code ``tools/evaluation/eval_ref_ycb.py``): the instance's observed points
  are mirrored by the predicted and by the GT plane; the error is the mean distance
  between the two mirror images over the largest distance a point moves under the GT
  mirror, and a prediction matches a GT plane when it is at most ``tan(error_angle)``
  (their 15 degrees). A GT plane's score is the best confidence among the predictions that
  match it (their loop takes the first match in prediction order); a prediction that
  matches none is a false positive. PR over the confidence grid, P x R and F1 at their
  best thresholds, and AP.

- **SHREC / Symmetria** (``shrec``; the SHREC 2023 symmetry-detection track and the
  Symmetria benchmark): a prediction is correct when ``1 - |n . n_gt| <= theta`` and its
  point is within ``epsilon`` times the object's bounding-box diagonal of the GT plane
  (``|n_gt . (c - c_gt)|``). Per instance, predictions ranked by confidence claim GT planes
  greedily (a second one of a claimed plane is wrong); AP is the mean of the precisions at
  the correct ones over the GT count; MAP is its mean over instances, PHC the share of
  instances whose most confident prediction is correct.

- **Symmetry distance error** (``sde``; PRS-Net, Gao et al. 2020, and E3Sym): the
  instance's full class model, posed by its GT pose, is mirrored by a plane; the SDE is
  the mean distance from the mirrored points to the nearest model point (metres). For
  every GT plane matched by the paper's rule, the SDE of its most confident matching
  prediction; and, as the floor a real model allows (no model is exactly symmetric), the
  SDE of the GT planes themselves. Median and mean.

All per occlusion bin (``all`` and the configured bins: ``occ_lt60``, ``occ_60_80``, ``occ_ge80``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor
from torchmetrics import Metric

from symlit.detections import FusedPlanes
from symlit.geometry import (
    plane_from_normal_point,
    plane_match_errors,
    reflect_points,
    transform_points,
)
from symlit.metrics import (
    bin_edges,
    occlusion_keys,
    occlusion_membership,
    pr_from_histograms,
    score_bins,
)

#: Angle limits of the ``within_<k>_deg`` shares.
ANGLE_LIMITS = (5.0, 10.0, 15.0)


class OcclusionBinnedMetric(Metric):
    """A metric reported per occlusion bin: its checked ``occlusion_edges`` and the
    ``bin_keys`` named from them (``all`` first)."""

    def __init__(self, occlusion_edges: Sequence[float], **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.occlusion_edges = bin_edges(occlusion_edges, "bins.occlusion")
        self.bin_keys = occlusion_keys(self.occlusion_edges)


def paper_matches(
    planes: FusedPlanes,
    gt_normals: Tensor,
    gt_points: Tensor,
    gt_mask: Tensor,
    angle_threshold: float,
    distance_threshold: float,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The pairs that match by the paper's rule, and each GT plane's best match.

    Args:
        planes: B instances' detections; gt_normals, gt_points (B, G, 3), gt_mask (B, G).
        angle_threshold: degrees; distance_threshold: d_th, metres.

    Returns:
        angles and offsets (B, P, G) of :func:`plane_match_errors`; admissible (B, P, G)
        bool, real pairs within both thresholds; best (B, G) int64, each GT plane's most
        confident admissible prediction (meaningful where ``admissible.any(1)``).
    """
    angles, offsets = plane_match_errors(
        planes.normals.to(gt_points.dtype), planes.points.to(gt_points.dtype), gt_normals, gt_points
    )
    admissible = (
        (angles <= angle_threshold)
        & (offsets <= distance_threshold)
        & planes.mask[:, :, None]
        & gt_mask[:, None]
    )
    confidence = torch.where(admissible, planes.confidence[:, :, None].to(angles.dtype), -1.0)
    return angles, offsets, admissible, confidence.argmax(dim=1)


def one_to_one_counts(
    admissible: np.ndarray, confidence_bins: np.ndarray, num_gt: int, num_thresholds: int
) -> np.ndarray:
    """TP, FP, FN of one instance at every confidence threshold.

    Args:
        admissible: (P, G) bool, pairs that match by the paper's rule (real ones only).
        confidence_bins: (P,) :func:`symlit.metrics.score_bins` of the predictions'
            confidences (a prediction passes thresholds ``1 .. bin``).
        num_gt: the instance's GT planes.
        num_thresholds: T.

    Returns:
        (T, 3) int64: TP, FP, FN at thresholds ``1 .. T``.
    """
    order = np.argsort(-confidence_bins, kind="stable")
    # The predictions kept at a threshold are always the k most confident.
    table = np.zeros((len(order) + 1, 3), dtype=np.int64)
    for k in range(len(order) + 1):
        kept = admissible[order[:k]]
        rows, cols = linear_sum_assignment(kept, maximize=True) if k else ([], [])
        tp = int(kept[rows, cols].sum()) if k else 0
        table[k] = (tp, k - tp, num_gt - tp)
    thresholds = np.arange(1, num_thresholds + 1)
    kept_count = (confidence_bins[None, :] >= thresholds[:, None]).sum(1)
    return table[kept_count]


def best_f1(counts: Tensor) -> dict[str, float]:
    """F1, precision and recall at the threshold maximising F1 (the lowest on ties).

    Args:
        counts: (T, 3) summed TP, FP, FN per threshold ``k / T``.
    """
    tp, fp, fn = counts.double().unbind(-1)
    f1 = 2 * tp / (2 * tp + fp + fn).clamp_min(1)
    best = int(f1.argmax())
    return {
        "f1": float(f1[best]),
        "precision": float(tp[best] / (tp[best] + fp[best]).clamp_min(1)),
        "recall": float(tp[best] / (tp[best] + fn[best]).clamp_min(1)),
        "threshold": (best + 1) / counts.shape[0],
    }


def error_summary(angles: Tensor, offsets: Tensor) -> dict[str, float | int | None]:
    """Median angle (degrees) and offset (mm) of matched planes and the share of angles
    within each of :data:`ANGLE_LIMITS`; None (no figure) where no plane matched."""
    summary: dict[str, float | int | None] = {"matched": int(angles.numel())}
    empty = angles.numel() == 0
    summary["median_angle_deg"] = None if empty else float(angles.median())
    summary["median_offset_mm"] = None if empty else float(offsets.median() * 1000)
    for limit in ANGLE_LIMITS:
        share = None if empty else float((angles <= limit).double().mean())
        summary[f"within_{limit:g}_deg"] = share
    return summary


class PlaneErrors(OcclusionBinnedMetric):
    """One-to-one F1 and the errors of matched planes (see the module docstring), per
    occlusion bin, at one distance threshold. DDP-safe: TP / FP / FN per threshold are
    summed, the matched planes' errors concatenated.

    Args:
        distance_threshold: d_th, metres (Table 1's first, 0.01).
        angle_threshold: degrees (20).
        occlusion_edges: occlusion bin edges (0.6, 0.8).
        num_thresholds: confidence grid size (1000: 0.001 ... 1.000).
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(
        self,
        distance_threshold: float,
        angle_threshold: float,
        occlusion_edges: Sequence[float],
        num_thresholds: int,
        **kwargs: Any,
    ) -> None:
        super().__init__(occlusion_edges, **kwargs)
        self.distance_threshold = float(distance_threshold)
        self.angle_threshold = float(angle_threshold)
        self.num_thresholds = num_thresholds
        shape = (len(self.bin_keys), num_thresholds, 3)
        self.add_state("counts", torch.zeros(shape, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("angles", [], dist_reduce_fx="cat")
        self.add_state("offsets", [], dist_reduce_fx="cat")
        self.add_state("bins", [], dist_reduce_fx="cat")

    @classmethod
    def like(cls, metric: Any) -> PlaneErrors:
        """The figures at the settings of a :class:`symlit.metrics.SymmetryPR`, at its
        first distance threshold."""
        return cls(
            metric.distance_thresholds[0],
            metric.angle_threshold,
            metric.occlusion_edges,
            metric.num_thresholds,
        )

    def update(
        self,
        gt_normals: Tensor,
        gt_points: Tensor,
        gt_mask: Tensor,
        occlusion: Tensor,
        planes: FusedPlanes,
    ) -> None:
        """Add a batch: GT planes (B, G, 3) with ``gt_mask`` (B, G), occlusion (B,), and the
        instances' detections."""
        angles, offsets, admissible, best = paper_matches(
            planes, gt_normals, gt_points, gt_mask, self.angle_threshold, self.distance_threshold
        )
        membership = occlusion_membership(occlusion, self.occlusion_edges)  # (B, 4)
        confidence_bins = score_bins(planes.confidence, self.num_thresholds)
        confidence_bins = torch.where(planes.mask, confidence_bins, 0)
        for b in range(gt_mask.shape[0]):
            num_gt = int(gt_mask[b].sum())
            if num_gt == 0:  # instances without reflective planes do not count
                continue
            counts = one_to_one_counts(
                admissible[b].cpu().numpy(),
                confidence_bins[b].cpu().numpy(),
                num_gt,
                self.num_thresholds,
            )
            self.counts[membership[b]] += torch.from_numpy(counts).to(self.counts.device)
        # Each matched GT plane's most confident matching prediction.
        matched = admissible.any(dim=1)  # (B, G)
        self.angles.append(angles.gather(1, best[:, None])[:, 0][matched])
        self.offsets.append(offsets.gather(1, best[:, None])[:, 0][matched])
        self.bins.append(membership[:, None].expand(-1, gt_mask.shape[1], -1)[matched])

    def compute(self) -> dict[str, dict[str, dict[str, float]]]:
        """``{"fscore": {bin: {f1, precision, recall, threshold}}, "errors": {bin: ...}}``."""
        angles = _cat(self.angles)
        offsets = _cat(self.offsets)
        bins = _cat(self.bins).reshape(-1, len(self.bin_keys)).bool()
        fscore, errors = {}, {}
        for index, key in enumerate(self.bin_keys):
            fscore[key] = best_f1(self.counts[index])
            errors[key] = error_summary(angles[bins[:, index]], offsets[bins[:, index]])
        return {"fscore": fscore, "errors": errors}


def _cat(values: Tensor | list[Tensor]) -> Tensor:
    """A list state concatenated (after a DDP sync it is one tensor already)."""
    if isinstance(values, Tensor):
        return values
    return torch.cat(values) if values else torch.zeros(0)


def reflection_errors(
    points: Tensor,
    pred_normals: Tensor,
    pred_points: Tensor,
    gt_normals: Tensor,
    gt_points: Tensor,
    eps: float = 1e-12,
) -> Tensor:
    """SymmetryNet's dense reflective error of every prediction against every GT plane.

    ``e[b, p, g] = mean_i |M_p x_i - M_g x_i| / max_i |M_g x_i - x_i|`` over the instance's
    observed points ``x_i``, with ``M`` the mirror about a plane.

    Args:
        points: (B, N, 3) observed points, metres.
        pred_normals, pred_points: (B, P, 3) predicted planes (normals of any length).
        gt_normals, gt_points: (B, G, 3) GT planes.

    Returns:
        (B, P, G) unitless errors (0: the same mirror on these points).
    """
    pred = plane_from_normal_point(pred_normals, pred_points, eps)  # (B, P, 4)
    gt = plane_from_normal_point(gt_normals, gt_points, eps)
    mirrored_pred = reflect_points(points[:, None], pred)  # (B, P, N, 3)
    mirrored_gt = reflect_points(points[:, None], gt)  # (B, G, N, 3)
    gap = (mirrored_pred[:, :, None] - mirrored_gt[:, None]).norm(dim=-1).mean(-1)
    reach = (mirrored_gt - points[:, None]).norm(dim=-1).amax(-1)  # (B, G)
    return gap / reach[:, None].clamp_min(eps)


def best_f1_of_curve(precision: Tensor, recall: Tensor) -> dict[str, float]:
    """F1 and its precision and recall at the threshold maximising F1 (the lowest on ties)
    of a PR curve over the confidence grid (NaN where nothing is predicted)."""
    f1 = torch.nan_to_num(2 * precision * recall / (precision + recall).clamp_min(1e-12))
    best = int(f1.argmax())
    if not bool(torch.isfinite(precision[best])):
        return {"f1": 0.0, "precision": 0.0, "recall": 0.0}
    return {
        "f1": float(f1[best]),
        "precision": float(precision[best]),
        "recall": float(recall[best]),
    }


class ReflectionPR(OcclusionBinnedMetric):
    """SymmetryNet's protocol (see the module docstring) per occlusion bin. DDP-safe: two
    histograms of scores over the confidence grid and GT counts, summed.

    Args:
        error_angle: a prediction matches when its error is at most ``tan(error_angle)``
            (degrees; SymmetryNet's 15).
        occlusion_edges: occlusion bin edges (0.6, 0.8).
        num_thresholds: confidence grid size (1000: 0.001 ... 1.000).
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(
        self,
        error_angle: float,
        occlusion_edges: Sequence[float],
        num_thresholds: int,
        **kwargs: Any,
    ) -> None:
        super().__init__(occlusion_edges, **kwargs)
        if not 0 < error_angle < 90:
            raise ValueError(f"error_angle must be in (0, 90) degrees, got {error_angle}")
        self.error_angle = float(error_angle)
        self.num_thresholds = num_thresholds
        shape = (len(self.bin_keys), num_thresholds + 1)
        self.add_state("gt_hist", torch.zeros(shape, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("fp_hist", torch.zeros(shape, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state(
            "num_gt", torch.zeros(len(self.bin_keys), dtype=torch.long), dist_reduce_fx="sum"
        )

    def update(
        self,
        points: Tensor,
        gt_normals: Tensor,
        gt_points: Tensor,
        gt_mask: Tensor,
        occlusion: Tensor,
        planes: FusedPlanes,
    ) -> None:
        """Add a batch: observed points (B, N, 3), GT planes (B, G, 3) with ``gt_mask``
        (B, G), occlusion (B,), and the instances' detections."""
        errors = reflection_errors(
            points,
            planes.normals.to(points.dtype),
            planes.points.to(points.dtype),
            gt_normals.to(points.dtype),
            gt_points.to(points.dtype),
        )
        matches = (
            (errors <= math.tan(math.radians(self.error_angle)))
            & planes.mask[:, :, None]
            & gt_mask[:, None]
        )  # (B, P, G)
        evaluated = gt_mask.any(dim=1)  # instances without reflective planes do not count
        confidence = torch.where(matches, planes.confidence[:, :, None].to(points.dtype), 0.0)
        gt_score = (
            confidence.amax(dim=1)
            if confidence.shape[1]
            else torch.zeros_like(gt_mask, dtype=points.dtype)
        )
        false_positive = planes.mask & ~matches.any(dim=2) & evaluated[:, None]
        membership = occlusion_membership(
            occlusion.to(points.dtype), self.occlusion_edges
        )  # (B, 4)
        gt_bins = score_bins(gt_score, self.num_thresholds)
        confidence_bins = score_bins(planes.confidence, self.num_thresholds)
        size = self.num_thresholds + 1
        for index in range(len(self.bin_keys)):
            members = gt_mask & membership[:, index : index + 1]
            self.num_gt[index] += members.sum()
            self.gt_hist[index] += torch.bincount(gt_bins[members], minlength=size)
            chosen = false_positive & membership[:, index : index + 1]
            self.fp_hist[index] += torch.bincount(confidence_bins[chosen], minlength=size)

    def compute(self) -> dict[str, dict[str, float]]:
        """Per bin: P, R and their product at the best P x R, F1 (with its P and R) at the
        best F1, AP and the GT count."""
        curves = pr_from_histograms(self.gt_hist, self.fp_hist, self.num_gt)
        table = {}
        for index, key in enumerate(self.bin_keys):
            f1 = best_f1_of_curve(curves["precision"][index], curves["recall"][index])
            table[key] = {
                "precision": float(curves["best_precision"][index]),
                "recall": float(curves["best_recall"][index]),
                "pxr": float(curves["pxr"][index]),
                "f1": f1["f1"],
                "f1_precision": f1["precision"],
                "f1_recall": f1["recall"],
                "ap": float(curves["ap"][index]),
                "num_gt": int(self.num_gt[index]),
            }
        return table


def ranked_precision(correct: np.ndarray, num_gt: int) -> tuple[float, bool]:
    """AP and the top hit of one instance's predictions in confidence order.

    Args:
        correct: (P, G) bool, whether each prediction (most confident first) matches each
            GT plane.
        num_gt: the instance's GT planes (>= 1).

    Returns:
        AP (the precisions at each prediction that claims a GT plane not yet claimed,
        summed, over ``num_gt``) and whether the first prediction claims one.
    """
    claimed = np.zeros(correct.shape[1], dtype=bool)
    hits, total = 0, 0.0
    first = False
    for rank, row in enumerate(correct):
        free = row & ~claimed
        if free.any():
            claimed[np.argmax(free)] = True
            hits += 1
            total += hits / (rank + 1)
            first = first or rank == 0
    return total / num_gt, first


class ShrecScores(OcclusionBinnedMetric):
    """MAP and PHC of the SHREC / Symmetria rule (see the module docstring) per occlusion
    bin. DDP-safe: each instance's AP and top hit, concatenated.

    Args:
        theta: the normals match when ``1 - |n . n_gt| <= theta``.
        epsilon: the offset limit as a fraction of the object's bounding-box diagonal.
        occlusion_edges: occlusion bin edges (0.6, 0.8).
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(
        self, theta: float, epsilon: float, occlusion_edges: Sequence[float], **kwargs: Any
    ) -> None:
        super().__init__(occlusion_edges, **kwargs)
        self.theta = float(theta)
        self.epsilon = float(epsilon)
        self.add_state("ap", [], dist_reduce_fx="cat")
        self.add_state("top_hit", [], dist_reduce_fx="cat")
        self.add_state("bins", [], dist_reduce_fx="cat")

    def update(
        self,
        gt_normals: Tensor,
        gt_points: Tensor,
        gt_mask: Tensor,
        occlusion: Tensor,
        diagonal: Tensor,
        planes: FusedPlanes,
    ) -> None:
        """Add a batch: GT planes (B, G, 3) with ``gt_mask`` (B, G), occlusion (B,), each
        object's bounding-box diagonal (B,) in metres, and the instances' detections."""
        normals = torch.nn.functional.normalize(planes.normals.to(gt_points.dtype), dim=-1)
        cosine = (normals[:, :, None] * gt_normals[:, None]).sum(-1).abs()
        offsets = plane_match_errors(
            normals, planes.points.to(gt_points.dtype), gt_normals, gt_points
        )[1]
        limit = self.epsilon * diagonal.to(gt_points.dtype)[:, None, None]
        correct = (1 - cosine <= self.theta) & (offsets <= limit)
        correct = correct & planes.mask[:, :, None] & gt_mask[:, None]
        membership = occlusion_membership(
            occlusion.to(gt_points.dtype), self.occlusion_edges
        )  # (B, 4)
        confidence = torch.where(planes.mask, planes.confidence, -1.0)
        order = torch.argsort(confidence, dim=1, descending=True, stable=True)
        aps, hits, kept = [], [], []
        for b in range(gt_mask.shape[0]):
            num_gt = int(gt_mask[b].sum())
            if num_gt == 0:  # instances without reflective planes do not count
                continue
            ranked = order[b][planes.mask[b][order[b]]]
            ap, hit = ranked_precision(correct[b][ranked].cpu().numpy(), num_gt)
            aps.append(ap)
            hits.append(float(hit))
            kept.append(b)
        self.ap.append(torch.tensor(aps, dtype=torch.float64))
        self.top_hit.append(torch.tensor(hits, dtype=torch.float64))
        self.bins.append(membership[kept].reshape(-1, len(self.bin_keys)))

    def compute(self) -> dict[str, dict[str, float | int | None]]:
        """Per bin: ``map``, ``phc`` (None where the bin has no instance) and ``instances``."""
        ap, hit = _cat(self.ap), _cat(self.top_hit)
        bins = _cat(self.bins).reshape(-1, len(self.bin_keys)).bool()
        table: dict[str, dict[str, float | int | None]] = {}
        for index, key in enumerate(self.bin_keys):
            members = bins[:, index]
            count = int(members.sum())
            table[key] = {
                "map": float(ap[members].mean()) if count else None,
                "phc": float(hit[members].mean()) if count else None,
                "instances": count,
            }
        return table


def symmetry_distance(model_points: Tensor, planes: Tensor) -> Tensor:
    """PRS-Net's symmetry distance error of planes on full models.

    Args:
        model_points: (B, M, 3) each instance's model points, posed (camera frame), metres.
        planes: (B, K, 4) planes with unit normals, same frame.

    Returns:
        (B, K) the mean distance from the mirrored model points to the nearest model
        point, metres.
    """
    errors = []
    for points, item_planes in zip(model_points, planes, strict=True):  # one (K M, M) at a time
        mirrored = reflect_points(points[None], item_planes)  # (K, M, 3)
        nearest = torch.cdist(mirrored.flatten(0, 1), points).amin(-1)
        errors.append(nearest.view(len(item_planes), -1).mean(-1))
    return torch.stack(errors) if errors else planes.new_zeros(planes.shape[:2])


def distance_summary(values: Tensor) -> dict[str, float | int | None]:
    """Count, median and mean of SDE values (millimetres; None where there are none)."""
    empty = values.numel() == 0
    return {
        "count": int(values.numel()),
        "median_mm": None if empty else float(values.median() * 1000),
        "mean_mm": None if empty else float(values.mean() * 1000),
    }


class SymmetryDistance(OcclusionBinnedMetric):
    """The SDE of matched predictions and of the GT planes (see the module docstring) per
    occlusion bin. DDP-safe: the values and their bins, concatenated.

    Args:
        distance_threshold: d_th of the paper's match rule, metres (Table 1's first, 0.01).
        angle_threshold: degrees (20).
        occlusion_edges: occlusion bin edges (0.6, 0.8).
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    def __init__(
        self,
        distance_threshold: float,
        angle_threshold: float,
        occlusion_edges: Sequence[float],
        **kwargs: Any,
    ) -> None:
        super().__init__(occlusion_edges, **kwargs)
        self.distance_threshold = float(distance_threshold)
        self.angle_threshold = float(angle_threshold)
        for name in ("predicted", "predicted_bins", "truth", "truth_bins"):
            self.add_state(name, [], dist_reduce_fx="cat")

    def update(
        self,
        model_points: Tensor,
        model_pose: Tensor,
        gt_normals: Tensor,
        gt_points: Tensor,
        gt_mask: Tensor,
        occlusion: Tensor,
        planes: FusedPlanes,
    ) -> None:
        """Add a batch: each instance's model points in its model frame (B, M, 3) and GT
        pose (B, 3, 4) ``[R | t]`` (instances with a NaN pose are left out), GT planes
        (B, G, 3) with ``gt_mask`` (B, G), occlusion (B,), and the detections."""
        known = torch.isfinite(model_pose).flatten(1).all(1) & gt_mask.any(1)
        if not bool(known.any()):
            return
        pose = model_pose[known].to(gt_points.dtype)
        posed = transform_points(model_points[known].to(pose.dtype), pose[..., :3], pose[..., 3])
        gt_mask, occlusion = gt_mask[known], occlusion[known]
        gt_normals, gt_points = gt_normals[known].to(pose.dtype), gt_points[known].to(pose.dtype)
        planes = planes.select(known)
        _, _, admissible, best = paper_matches(
            planes, gt_normals, gt_points, gt_mask, self.angle_threshold, self.distance_threshold
        )
        normals, points = planes.normals.to(pose.dtype), planes.points.to(pose.dtype)
        membership = occlusion_membership(occlusion.to(pose.dtype), self.occlusion_edges)[
            :, None
        ].expand(-1, gt_mask.shape[1], -1)  # (B, G, 4)
        matched = admissible.any(dim=1)
        chosen = plane_from_normal_point(
            normals.gather(1, best[..., None].expand(-1, -1, 3)),
            points.gather(1, best[..., None].expand(-1, -1, 3)),
        )
        truth = plane_from_normal_point(
            gt_normals + (~gt_mask[..., None]).to(pose.dtype), gt_points
        )
        self.predicted.append(symmetry_distance(posed, chosen)[matched])
        self.predicted_bins.append(membership[matched])
        self.truth.append(symmetry_distance(posed, truth)[gt_mask])
        self.truth_bins.append(membership[gt_mask])

    def compute(self) -> dict[str, dict[str, dict[str, float | int | None]]]:
        """Per bin: ``predicted`` and ``gt`` SDE summaries (count, median and mean, mm)."""
        keys = len(self.bin_keys)
        predicted, truth = _cat(self.predicted), _cat(self.truth)
        predicted_bins = _cat(self.predicted_bins).reshape(-1, keys).bool()
        truth_bins = _cat(self.truth_bins).reshape(-1, keys).bool()
        return {
            key: {
                "predicted": distance_summary(predicted[predicted_bins[:, index]]),
                "gt": distance_summary(truth[truth_bins[:, index]]),
            }
            for index, key in enumerate(self.bin_keys)
        }

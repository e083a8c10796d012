"""`SymmetryPR`: precision-recall of detected planes per occlusion and circumference bin;
`BinnedAUROC`: the point-wise on-plane AUROC, updated from histograms.

The protocol of DESIGN.md section 4. A prediction ``(c1, n1)`` matches GT ``(c2, n2)`` at
``d_th`` when ``angle(n1, +-n2) <= angle_th`` and ``|n2 . (c1 - c2)| <= d_th``; each
prediction is compared with the GT plane of its instance whose normal is closest. A GT
plane's score is the best confidence among the predictions that match it (0 if none); a
prediction matching nothing is a false positive at its confidence (binned by the GT plane
it was compared with); extra matches of a matched GT plane are ignored. For a threshold t:
TP = GT planes with score >= t, FN = the others, FP = false positives with confidence
>= t, over t = 0.001 ... 1.000.

State is two histograms of scores over that grid (GT scores and false-positive
confidences) per bin and ``d_th``, plus GT counts: constant memory, summed across DDP
ranks whatever the number of instances each holds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import pairwise
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.classification import BinaryAUROC

from symlit.detections import FusedAxes, FusedPlanes
from symlit.errors import require
from symlit.geometry import axis_match_errors, extent_along, plane_match_errors


def bin_edges(edges: Sequence[float], key: str) -> list[float]:
    """``edges`` as floats, checked: at least one, strictly increasing (``key`` names
    the config entry in the error)."""
    values = [float(edge) for edge in edges]
    increasing = bool(values) and all(a < b for a, b in pairwise(values))
    require(increasing, key, list(edges), "one or more increasing bin edges")
    return values


def bin_keys(edges: Sequence[float], prefix: str, scale: float) -> tuple[str, ...]:
    """The keys of the bins split at ``edges`` (shown times ``scale``), e.g. (0.6, 0.8),
    ``"occ"``, 100: ``occ_lt60``, ``occ_60_80``, ``occ_ge80`` (DESIGN.md section 5)."""
    names = [f"{edge * scale:.6g}".replace(".", "p") for edge in edges]
    inner = [f"{prefix}_{low}_{high}" for low, high in pairwise(names)]
    return (f"{prefix}_lt{names[0]}", *inner, f"{prefix}_ge{names[-1]}")


def bin_labels(edges: Sequence[float], scale: float, unit: str) -> tuple[str, ...]:
    """The printed names of the same bins, e.g. ``< 60 %``, ``60-80 %``, ``>= 80 %``."""
    names = [f"{edge * scale:.6g}" for edge in edges]
    inner = [f"{low}-{high} {unit}" for low, high in pairwise(names)]
    return (f"< {names[0]} {unit}", *inner, f">= {names[-1]} {unit}")


def occlusion_keys(edges: Sequence[float]) -> tuple[str, ...]:
    """``all``, then the occlusion bins (edges as fractions): the bins of the figures per
    instance (axes have no visible circumference)."""
    return ("all", *bin_keys(edges, "occ", 100))


def occlusion_labels(edges: Sequence[float]) -> dict[str, str]:
    """The printed name of each of :func:`occlusion_keys`."""
    return dict(zip(occlusion_keys(edges), ("all", *bin_labels(edges, 100, "%")), strict=True))


def table_keys(
    occlusion_edges: Sequence[float], circumference_edges: Sequence[float]
) -> tuple[str, ...]:
    """The bins of Table 1's plane figures in the metrics file, in order: ``all``, the
    occlusion bins, the visible-circumference bins (edges in metres, keys in cm)."""
    return (*occlusion_keys(occlusion_edges), *bin_keys(circumference_edges, "circ", 100))


def match_planes(
    pred_normals: Tensor,
    pred_points: Tensor,
    pred_mask: Tensor,
    gt_normals: Tensor,
    gt_points: Tensor,
    gt_mask: Tensor,
    angle_threshold: float,
    distance_thresholds: Tensor,
) -> tuple[Tensor, Tensor]:
    """Compare every prediction with its closest-normal GT plane.

    Args:
        pred_normals, pred_points: (B, P, 3) predicted planes; pred_mask (B, P) real ones.
        gt_normals, gt_points: (B, G, 3) GT planes; gt_mask (B, G) real ones.
        angle_threshold: degrees.
        distance_thresholds: (D,) metres.

    Returns:
        compared (B, P) int64 index of the GT plane each prediction is compared with, and
        matched (B, P, D) bool.
    """
    angles, offsets = plane_match_errors(pred_normals, pred_points, gt_normals, gt_points)
    angles = torch.where(gt_mask[:, None], angles, torch.full_like(angles, torch.inf))
    best_angle, compared = angles.min(dim=2)
    offset = offsets.gather(2, compared[..., None])[..., 0]  # (B, P)
    matched = (best_angle <= angle_threshold)[..., None] & (
        offset[..., None] <= distance_thresholds
    )
    usable = pred_mask & gt_mask.any(dim=1, keepdim=True)
    return compared, matched & usable[..., None]


def planes_through_axis(
    planes: FusedPlanes,
    axis_directions: Tensor,
    axis_points: Tensor,
    has_axis: Tensor,
    angle_threshold: float,
    distance_thresholds: Tensor,
) -> Tensor:
    """(B, P, D) whether each predicted plane contains its instance's rotation axis: the
    normal within ``angle_threshold`` degrees of perpendicular to the axis direction, and
    the axis's point within ``d_th`` metres of the plane."""
    normals = torch.nn.functional.normalize(planes.normals.to(axis_points.dtype), dim=-1)
    along = (normals * axis_directions[:, None]).sum(-1).abs()  # (B, P)
    parallel = along <= math.sin(math.radians(angle_threshold))
    gap = (normals * (axis_points[:, None] - planes.points.to(axis_points.dtype))).sum(-1).abs()
    near = gap[..., None] <= distance_thresholds
    return (parallel & has_axis[:, None] & planes.mask)[..., None] & near


def score_bins(scores: Tensor, num_thresholds: int) -> Tensor:
    """Histogram bin of a score: ``j`` such that the score passes thresholds ``1..j`` of
    ``k / num_thresholds`` (0: passes none)."""
    return torch.floor(scores.clamp(0, 1) * num_thresholds + 1e-6).long()


def bin_membership(values: Tensor, edges: Sequence[float]) -> Tensor:
    """(*, len(edges) + 1) bool: which of the bins split at ``edges`` each value is in."""
    index = torch.bucketize(values, torch.tensor(edges, dtype=values.dtype), right=True)
    return torch.nn.functional.one_hot(index, len(edges) + 1).bool()


def occlusion_membership(occlusion: Tensor, edges: Sequence[float]) -> Tensor:
    """(B, 1 + bins) bool: which of :func:`occlusion_keys` each instance is in (``all``
    always)."""
    everything = torch.ones_like(occlusion, dtype=torch.bool)[:, None]
    return torch.cat([everything, bin_membership(occlusion, edges)], dim=1)


def pr_from_histograms(gt_hist: Tensor, fp_hist: Tensor, num_gt: Tensor) -> dict[str, Tensor]:
    """Precision-recall over the threshold grid and the summary figures.

    Args:
        gt_hist: (..., T + 1) counts of GT scores per bin (bin 0 = passes no threshold).
        fp_hist: (..., T + 1) counts of false-positive confidences per bin.
        num_gt: (...) GT planes.

    Returns:
        ``thresholds`` (T,), ``precision`` / ``recall`` (..., T) (NaN where TP + FP = 0),
        and at the threshold maximising precision x recall (the lowest on ties):
        ``best_precision``, ``best_recall``, ``pxr``, ``best_threshold``; ``ap``, the
        step-wise area walking the thresholds downwards.
    """
    steps = gt_hist.shape[-1] - 1
    thresholds = torch.arange(1, steps + 1, dtype=torch.float64) / steps
    # Counts at or above threshold k / T, for k = 1 .. T.
    tp = gt_hist.flip(-1).cumsum(-1).flip(-1)[..., 1:].double()
    fp = fp_hist.flip(-1).cumsum(-1).flip(-1)[..., 1:].double()
    predicted = tp + fp
    defined = predicted > 0
    precision = torch.where(defined, tp / predicted.clamp_min(1), torch.nan)
    recall = torch.where(defined, tp / num_gt.double().clamp_min(1)[..., None], torch.nan)
    product = torch.where(defined, precision * recall, torch.full_like(tp, -1.0))
    # argmax returns the first maximum: the lowest threshold on ties.
    best = product.argmax(dim=-1, keepdim=True)
    has_any = defined.any(-1)
    best_precision = torch.where(has_any, precision.gather(-1, best)[..., 0], 0.0)
    best_recall = torch.where(has_any, recall.gather(-1, best)[..., 0], 0.0)
    # AP: walk thresholds from 1.000 down, sum (R_k - R_(k-1)) P_k over defined ones.
    ap_precision = torch.where(defined, precision, 0.0).flip(-1)
    ap_recall = torch.where(defined, recall, torch.nan).flip(-1)
    previous = torch.cummax(torch.nan_to_num(ap_recall, nan=0.0), dim=-1).values
    previous = torch.cat([torch.zeros_like(previous[..., :1]), previous[..., :-1]], dim=-1)
    gain = torch.where(defined.flip(-1), torch.nan_to_num(ap_recall) - previous, 0.0)
    ap = (gain * ap_precision).sum(-1)
    return {
        "thresholds": thresholds,
        "precision": precision,
        "recall": recall,
        "best_precision": best_precision,
        "best_recall": best_recall,
        "pxr": best_precision * best_recall,
        "best_threshold": torch.where(has_any, thresholds[best[..., 0]], torch.nan),
        "ap": ap,
    }


def precision_at(curves: dict[str, Tensor], bin_index: int, d_index: int, threshold: float):
    """The precision of the planes at least ``threshold`` confident, from
    :meth:`SymmetryPR.compute`'s ``curves``, or None where there are none.

    Args:
        curves: ``thresholds`` (T,), ``precision`` (bins, D, T).
        bin_index, d_index: the bin and ``d_th``.
        threshold: a confidence in (0, 1].
    """
    thresholds = curves["thresholds"]
    index = int(
        torch.searchsorted(thresholds, torch.tensor(threshold, dtype=thresholds.dtype) - 1e-9)
    )
    value = float(curves["precision"][bin_index, d_index, min(index, len(thresholds) - 1)])
    return None if math.isnan(value) else value


def binned_confusion_matrix(scores: Tensor, labels: Tensor, thresholds: Tensor) -> Tensor:
    """Confusion matrices of ``scores >= t`` against ``labels`` at every threshold ``t``.

    The state of torchmetrics' binned curves, from two histograms of the scores
    (O(N log T) instead of an (N, T) comparison).

    Args:
        scores: (N,) scores.
        labels: (N,) bool or 0/1 targets.
        thresholds: (T,) increasing thresholds.

    Returns:
        (T, 2, 2) int64 counts indexed [threshold, target, prediction]:
        ``[[TN, FP], [FN, TP]]``.
    """
    passed = torch.bucketize(scores, thresholds, right=True)  # thresholds <= score
    labels = labels.bool()
    size = len(thresholds) + 1
    positives = torch.bincount(passed[labels], minlength=size)
    negatives = torch.bincount(passed[~labels], minlength=size)
    # A score passes threshold j when more than j thresholds lie at or below it.
    tp = positives.flip(0).cumsum(0).flip(0)[1:]
    fp = negatives.flip(0).cumsum(0).flip(0)[1:]
    fn, tn = positives.sum() - tp, negatives.sum() - fp
    return torch.stack([torch.stack([tn, fp], dim=-1), torch.stack([fn, tp], dim=-1)], dim=-2)


class BinnedAUROC(BinaryAUROC):
    """torchmetrics' ``BinaryAUROC(thresholds=T)``, the same state and figures, with an
    update that costs O(N log T) instead of O(N T) (:func:`binned_confusion_matrix`):
    about 20 ms less per training step of 16 000 points at T = 200.

    ``update`` takes probabilities in [0, 1] (no logits) and no ``ignore_index``.
    """

    def __init__(self, thresholds: int = 200, **kwargs: Any) -> None:
        if kwargs.get("ignore_index") is not None:
            raise ValueError("BinnedAUROC does not support ignore_index")
        super().__init__(thresholds=thresholds, **kwargs)

    def update(self, preds: Tensor, target: Tensor) -> None:
        preds, target = preds.flatten(), target.flatten()
        if preds.shape != target.shape:
            raise ValueError(
                f"preds and target need the same number of values, got {preds.numel()} "
                f"and {target.numel()}"
            )
        if preds.numel() and (preds.min() < 0 or preds.max() > 1):
            raise ValueError("BinnedAUROC takes probabilities in [0, 1], not logits")
        self.confmat += binned_confusion_matrix(preds, target, self.thresholds)


class _BinnedPR(Metric):
    """Histogram state, ``compute`` and ``plot`` shared by the PR metrics of planes and
    axes: per key of :attr:`bin_keys` and ``d_th``, two histograms of scores over the
    confidence grid (GT scores, false positives' confidences) and the GT counts."""

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(
        self,
        bin_keys: Sequence[str],
        distance_thresholds: Sequence[float],
        num_thresholds: int,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        self.bin_keys = tuple(bin_keys)
        self.distance_thresholds = [float(d) for d in distance_thresholds]
        self.num_thresholds = num_thresholds
        shape = (len(self.bin_keys), len(self.distance_thresholds), num_thresholds + 1)
        self.add_state("gt_hist", torch.zeros(shape, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("fp_hist", torch.zeros(shape, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state(
            "num_gt", torch.zeros(len(self.bin_keys), dtype=torch.long), dist_reduce_fx="sum"
        )

    def _add(
        self, gt_score: Tensor, gt_member: Tensor, fp_confidence: Tensor, fp_member: Tensor
    ) -> None:
        """Add GT scores (G, D) of GT items in bins ``gt_member`` (G, bins) and the
        confidences (F,) of predictions that are false positives at each ``d_th``
        (``fp_member``: (F, D, bins))."""
        size = self.num_thresholds + 1
        gt_bins = score_bins(gt_score, self.num_thresholds)
        confidence_bins = score_bins(fp_confidence, self.num_thresholds)
        for bin_index in range(len(self.bin_keys)):
            members = gt_member[:, bin_index]
            self.num_gt[bin_index] += members.sum()
            for d in range(len(self.distance_thresholds)):
                self.gt_hist[bin_index, d] += torch.bincount(gt_bins[members, d], minlength=size)
                chosen = fp_member[:, d, bin_index]
                self.fp_hist[bin_index, d] += torch.bincount(
                    confidence_bins[chosen], minlength=size
                )

    def compute(self) -> dict[str, Any]:
        """Per bin key and ``d_th`` key (``"0.01"`` ...): precision, recall, pxr, ap,
        num_gt (floats); and ``curves`` with the full precision and recall arrays."""
        result = pr_from_histograms(self.gt_hist, self.fp_hist, self.num_gt[:, None])
        table: dict[str, Any] = {}
        for b, key in enumerate(self.bin_keys):
            table[key] = {
                f"{d:.2f}": {
                    "precision": float(result["best_precision"][b, i]),
                    "recall": float(result["best_recall"][b, i]),
                    "pxr": float(result["pxr"][b, i]),
                    "ap": float(result["ap"][b, i]),
                    "num_gt": int(self.num_gt[b]),
                    "threshold": float(result["best_threshold"][b, i]),
                }
                for i, d in enumerate(self.distance_thresholds)
            }
        table["curves"] = {
            "thresholds": result["thresholds"],
            "precision": result["precision"],
            "recall": result["recall"],
        }
        return table

    def plot(self, value: dict[str, Any] | None = None, bins: Sequence[str] | None = None):
        """PR curves, one panel per bin, one line per d_th (like the paper's figures).

        Returns:
            the matplotlib figure.
        """
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        value = value if value is not None else self.compute()
        bins = self.bin_keys if bins is None else bins
        curves = value["curves"]
        figure, axes = plt.subplots(1, len(bins), figsize=(3.2 * len(bins), 3.2), squeeze=False)
        for axis, key in zip(axes[0], bins, strict=True):
            b = self.bin_keys.index(key)
            for i, d in enumerate(self.distance_thresholds):
                recall = curves["recall"][b, i].numpy()
                precision = curves["precision"][b, i].numpy()
                axis.plot(recall, precision, label=f"d_th={d:.2f}")
            count = value[key][f"{self.distance_thresholds[0]:.2f}"]["num_gt"]
            axis.set_title(f"{key} (n={count})")
            axis.set_xlim(0, 1)
            axis.set_ylim(0, 1.02)
            axis.set_xlabel("recall")
            axis.grid(alpha=0.3)
        axes[0, 0].set_ylabel("precision")
        axes[0, -1].legend(loc="lower left", fontsize=7)
        # Fixed margins (inches) in place of tight_layout, which draws the figure once more.
        width = figure.get_figwidth()
        figure.subplots_adjust(
            left=0.6 / width, right=1 - 0.15 / width, bottom=0.16, top=0.9, wspace=0.3
        )
        return figure


class SymmetryPR(_BinnedPR):
    """Precision-recall of reflective-plane detection per bin and distance threshold.

    ``update`` takes detected planes with confidences (:class:`FusedPlanes`, e.g. from
    :func:`symlit.network_planes.detect_network`) together with the GT. ``compute``
    returns, per bin key of :func:`table_keys` and ``d_th``, the precision and recall at the
    threshold maximising their product, that product, AP and the GT count, plus the curves.

    Args:
        distance_thresholds: d_th values, metres (0.01 ... 0.05).
        angle_threshold: degrees (20).
        occlusion_edges: occlusion bin edges (0.6, 0.8).
        circumference_edges: visible-circumference bin edges, metres (0.10, 0.15).
        num_thresholds: confidence grid size (1000: 0.001 ... 1.000).
        axis_planes: the variant for objects with a rotation axis: a prediction whose plane
            contains the GT axis (its normal within ``angle_threshold`` of perpendicular to
            the axis, the axis's point within ``d_th`` of it) is no false positive, since
            every plane through the axis of a can mirrors it; GT planes are unchanged.
    """

    def __init__(
        self,
        distance_thresholds: Sequence[float],
        angle_threshold: float,
        occlusion_edges: Sequence[float],
        circumference_edges: Sequence[float],
        num_thresholds: int = 1000,
        axis_planes: bool = False,
        **kwargs: Any,
    ) -> None:
        occlusion = bin_edges(occlusion_edges, "bins.occlusion")
        circumference = bin_edges(circumference_edges, "bins.circumference")
        super().__init__(
            table_keys(occlusion, circumference), distance_thresholds, num_thresholds, **kwargs
        )
        self.angle_threshold = float(angle_threshold)
        self.occlusion_edges = occlusion
        self.circumference_edges = circumference
        self.axis_planes = axis_planes

    def update(
        self,
        gt_normals: Tensor,
        gt_points: Tensor,
        gt_mask: Tensor,
        occlusion: Tensor,
        visible_circumference: Tensor,
        planes: FusedPlanes,
        axis: tuple[Tensor, Tensor, Tensor] | None = None,
    ) -> None:
        """Add a batch of instances.

        Args:
            gt_normals, gt_points: (B, G, 3) GT planes; gt_mask (B, G) real ones.
            occlusion: (B,) occlusion degree of each instance.
            visible_circumference: (B, G) metres.
            planes: the detections of the B instances.
            axis: with ``axis_planes``, each instance's GT rotation axis: direction (B, 3),
                point (B, 3) and whether it has one (B,).
        """
        if self.axis_planes and axis is None:
            raise ValueError("SymmetryPR(axis_planes=True) needs the GT axes")
        distance = torch.tensor(
            self.distance_thresholds, device=gt_points.device, dtype=gt_points.dtype
        )
        compared, matched = match_planes(
            planes.normals.to(gt_points.dtype),
            planes.points.to(gt_points.dtype),
            planes.mask,
            gt_normals,
            gt_points,
            gt_mask,
            self.angle_threshold,
            distance,
        )
        evaluated = gt_mask.any(dim=1)  # instances without reflective planes do not count
        # GT scores: best confidence among matching predictions compared with that plane.
        num_gt_planes = gt_mask.shape[1]
        compared_one_hot = torch.nn.functional.one_hot(compared, num_gt_planes).bool()
        hits = matched[:, :, None, :] & compared_one_hot[..., None]  # (B, P, G, D)
        scores = torch.where(hits, planes.confidence[:, :, None, None].to(gt_points.dtype), 0.0)
        gt_score = (
            scores.amax(dim=1)
            if scores.shape[1]
            else torch.zeros(
                (*gt_mask.shape, len(self.distance_thresholds)),
                dtype=gt_points.dtype,
                device=gt_points.device,
            )
        )  # (B, G, D)
        false_positive = planes.mask[..., None] & ~matched & evaluated[:, None, None]
        if self.axis_planes:
            false_positive &= ~planes_through_axis(planes, *axis, self.angle_threshold, distance)

        occlusion_bins = bin_membership(occlusion.to(gt_points.dtype), self.occlusion_edges)
        circumference_bins = bin_membership(
            visible_circumference.to(gt_points.dtype), self.circumference_edges
        )  # (B, G, 3)
        # Membership of each GT plane and of each prediction in the 7 bins.
        ones_gt = torch.ones_like(gt_mask)[..., None]
        gt_member = torch.cat(
            [ones_gt, occlusion_bins[:, None].expand(-1, num_gt_planes, -1), circumference_bins],
            dim=-1,
        )  # (B, G, 7)
        pred_circumference = circumference_bins.gather(
            1, compared[..., None].expand(-1, -1, circumference_bins.shape[-1])
        )
        pred_member = torch.cat(
            [
                torch.ones_like(planes.mask)[..., None],
                occlusion_bins[:, None].expand(-1, planes.mask.shape[1], -1),
                pred_circumference,
            ],
            dim=-1,
        )  # (B, P, 7)
        self._add(
            gt_score[gt_mask],
            gt_member[gt_mask],
            planes.confidence.reshape(-1),
            (false_positive[..., None] & pred_member[:, :, None]).flatten(0, 1),
        )


def match_axes(
    axes: FusedAxes,
    gt_directions: Tensor,
    gt_points: Tensor,
    gt_extent: Tensor,
    has_axis: Tensor,
    angle_threshold: float,
    distance_thresholds: Tensor,
) -> Tensor:
    """(B, A, D) bool: which predicted axes match their instance's GT axis: the angle at
    most ``angle_threshold`` degrees and the lines at most ``d_th`` apart over the object's
    extent (:func:`symlit.geometry.axis_match_errors`)."""
    angles, distance = axis_match_errors(
        axes.directions.to(gt_points.dtype),
        axes.points.to(gt_points.dtype),
        gt_directions,
        gt_points,
        gt_extent,
    )
    close = (angles <= angle_threshold)[..., None] & (distance[..., None] <= distance_thresholds)
    return close & (axes.mask & has_axis[:, None])[..., None]


class AxisPR(_BinnedPR):
    """Precision-recall of rotation-axis detection per occlusion bin and distance threshold.

    An instance with a GT axis is one GT item: its score is the best confidence among its
    predicted axes that match it (:func:`match_axes`), 0 if none; every other predicted axis
    of an annotated instance (on an instance without an axis, or not matching) is a false
    positive at its confidence. ``compute`` gives the same table as :class:`SymmetryPR`
    for :func:`occlusion_keys`.

    Args:
        distance_thresholds: d_th values, metres.
        angle_threshold: degrees.
        occlusion_edges: occlusion bin edges (0.6, 0.8).
        num_thresholds: confidence grid size.
    """

    def __init__(
        self,
        distance_thresholds: Sequence[float],
        angle_threshold: float,
        occlusion_edges: Sequence[float],
        num_thresholds: int = 1000,
        **kwargs: Any,
    ) -> None:
        occlusion = bin_edges(occlusion_edges, "bins.occlusion")
        super().__init__(occlusion_keys(occlusion), distance_thresholds, num_thresholds, **kwargs)
        self.angle_threshold = float(angle_threshold)
        self.occlusion_edges = occlusion

    def update(
        self,
        gt_directions: Tensor,
        gt_points: Tensor,
        has_axis: Tensor,
        points: Tensor,
        occlusion: Tensor,
        axes: FusedAxes,
    ) -> None:
        """Add a batch of instances.

        Args:
            gt_directions: (B, 3) unit GT axes, gt_points: (B, 3) a point on each, has_axis:
                (B,) bool, the instances that have one.
            points: (B, N, 3) each instance's observed points (the extent along its axis).
            occlusion: (B,) occlusion degree; NaN for unannotated instances, which count
                nowhere.
            axes: the detections of the B instances.
        """
        distance = torch.tensor(
            self.distance_thresholds, device=gt_points.device, dtype=gt_points.dtype
        )
        extent = extent_along(points.to(gt_points.dtype), gt_points, gt_directions)
        matched = match_axes(
            axes, gt_directions, gt_points, extent, has_axis, self.angle_threshold, distance
        )  # (B, A, D)
        confidence = axes.confidence.to(gt_points.dtype)
        annotated = occlusion.isfinite()
        gt_score = torch.where(matched, confidence[..., None], 0.0).amax(dim=1)  # (B, D)
        if not axes.mask.shape[1]:
            gt_score = torch.zeros_like(gt_score)
        false_positive = axes.mask[..., None] & ~matched & annotated[:, None, None]
        member = occlusion_membership(occlusion.to(gt_points.dtype), self.occlusion_edges)
        gt_items = has_axis & annotated
        self._add(
            gt_score[gt_items],
            member[gt_items],
            confidence.reshape(-1),
            (false_positive[..., None] & member[:, None, None]).flatten(0, 1),
        )

"""SymmetryPR on hand-built cases whose PR values are worked out here."""

from __future__ import annotations

import math

import pytest
import torch

from symlit.detections import FusedPlanes
from symlit.inference import fuse_planes
from symlit.metrics import (
    AxisPR,
    BinnedAUROC,
    SymmetryPR,
    bin_labels,
    occlusion_labels,
    pr_from_histograms,
    precision_at,
)

from .test_inference import ransac_config

X, Y, Z = torch.eye(3)


#: The bins of the paper's Table 1 (conf/bins/paper.yaml) as the metrics file names them.
PAPER_BIN_KEYS = (
    "all", "occ_lt60", "occ_60_80", "occ_ge80", "circ_lt10", "circ_10_15", "circ_ge15",
)  # fmt: skip


def flat(tree: dict, prefix: str = "") -> dict[str, float]:
    """Nested metrics as one level, for approximate comparison (lists, such as the
    skipped frames, are left out)."""
    items: dict[str, float] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            items.update(flat(value, f"{prefix}{key}/"))
        elif not isinstance(value, list):
            items[f"{prefix}{key}"] = value
    return items


def make_metric(occlusion_edges=(0.6, 0.8), circumference_edges=(0.10, 0.15)) -> SymmetryPR:
    return SymmetryPR(
        distance_thresholds=[0.01, 0.02, 0.03, 0.04, 0.05],
        angle_threshold=20.0,
        occlusion_edges=occlusion_edges,
        circumference_edges=circumference_edges,
    )


def planes(entries: list[list[tuple]], max_planes: int = 3) -> FusedPlanes:
    """entries[b] = [(normal, point, confidence), ...] per instance."""
    batch = len(entries)
    normals = torch.zeros(batch, max_planes, 3)
    points = torch.zeros(batch, max_planes, 3)
    confidence = torch.zeros(batch, max_planes)
    mask = torch.zeros(batch, max_planes, dtype=torch.bool)
    for b, items in enumerate(entries):
        for k, (normal, point, score) in enumerate(items):
            normals[b, k], points[b, k] = torch.as_tensor(normal), torch.as_tensor(point)
            confidence[b, k], mask[b, k] = score, True
    return FusedPlanes(normals, points, confidence, mask)


def ground_truth(entries: list[list[tuple]], max_planes: int = 3):
    """entries[b] = [(normal, point, visible_circumference), ...]."""
    batch = len(entries)
    normals = torch.zeros(batch, max_planes, 3)
    points = torch.zeros(batch, max_planes, 3)
    circumference = torch.zeros(batch, max_planes)
    mask = torch.zeros(batch, max_planes, dtype=torch.bool)
    for b, items in enumerate(entries):
        for k, (normal, point, circ) in enumerate(items):
            normals[b, k], points[b, k] = torch.as_tensor(normal), torch.as_tensor(point)
            circumference[b, k], mask[b, k] = circ, True
    return normals, points, mask, circumference


def update(metric, predictions, gt, occlusion):
    normals, points, mask, circumference = ground_truth(gt)
    metric.update(
        normals, points, mask, torch.tensor(occlusion), circumference, planes=planes(predictions)
    )


def test_hand_built_case():
    """Two instances, three GT planes.

    Instance 0 (occlusion 0.5): GT x = 0 (circ 0.20 m) and y = 0 (circ 0.05 m).
      - a prediction of x = 0 offset 5 mm at confidence 0.9: matches x at every d_th;
      - a duplicate of x = 0 offset 15 mm at confidence 0.95: matches from d_th = 0.02 on;
        at 0.01 it is a false positive (compared with x, binned circ >= 15);
      - a prediction 30 degrees off y at confidence 0.4: a false positive everywhere,
        compared with y (circ < 10 cm).
    Instance 1 (occlusion 0.9): GT z = 0 (circ 0.12 m) and no prediction: a false negative.

    At d_th = 0.01, bin all: GT scores 0.9, 0, 0; FPs 0.95, 0.4.
      t in (0.9, 0.95]: TP 0, FP 1 -> P 0, R 0; t in (0.4, 0.9]: TP 1, FP 1 -> P 1/2,
      R 1/3, PxR 1/6 (best, lowest t = 0.401); t <= 0.4: TP 1, FP 2 -> P 1/3, R 1/3.
      AP = (1/3 - 0) * 1/2 = 1/6.
    At d_th = 0.02 the duplicate now matches x (ignored, x keeps score 0.95):
      t <= 0.95: TP 1; t <= 0.4: FP 1 -> best t = 0.401: P 1, R 1/3; AP = 1/3.
    """
    metric = make_metric()
    tilted = [0.0, math.cos(math.radians(30)), math.sin(math.radians(30))]
    update(
        metric,
        predictions=[
            [(X, [0.005, 0, 0], 0.9), (-X, [0.015, 0.3, 0], 0.95), (tilted, [0, 0, 0], 0.4)],
            [],
        ],
        gt=[[(X, [0, 0, 0], 0.20), (Y, [0, 0, 0], 0.05)], [(Z, [0, 0, 0.1], 0.12)]],
        occlusion=[0.5, 0.9],
    )
    result = metric.compute()
    at_1cm, at_2cm = result["all"]["0.01"], result["all"]["0.02"]
    assert at_1cm["num_gt"] == 3
    assert at_1cm["precision"] == pytest.approx(0.5)
    assert at_1cm["recall"] == pytest.approx(1 / 3)
    assert at_1cm["pxr"] == pytest.approx(1 / 6)
    assert at_1cm["threshold"] == pytest.approx(0.401)
    assert at_1cm["ap"] == pytest.approx(1 / 6)
    assert at_2cm["precision"] == pytest.approx(1.0)
    assert at_2cm["recall"] == pytest.approx(1 / 3)
    assert at_2cm["ap"] == pytest.approx(1 / 3)
    # Occlusion bins: instance 0 is < 60 % (2 GT planes), instance 1 >= 80 % (1 plane).
    assert result["occ_lt60"]["0.01"]["num_gt"] == 2
    assert result["occ_60_80"]["0.01"]["num_gt"] == 0
    assert result["occ_ge80"]["0.01"] == pytest.approx(
        {
            "precision": 0.0,
            "recall": 0.0,
            "pxr": 0.0,
            "ap": 0.0,
            "num_gt": 1,
            "threshold": math.nan,
        },
        nan_ok=True,
    )
    # Circumference bins: the 1 cm false positive duplicate is binned with x (>= 15 cm), the
    # tilted one with y (< 10 cm).
    ge15 = result["circ_ge15"]["0.01"]
    assert (ge15["num_gt"], ge15["precision"], ge15["recall"]) == (1, pytest.approx(0.5), 1.0)
    lt10 = result["circ_lt10"]["0.01"]
    assert (lt10["num_gt"], lt10["precision"], lt10["recall"]) == (1, 0.0, 0.0)
    assert result["circ_10_15"]["0.01"]["num_gt"] == 1


def test_flipped_gt_normal_and_duplicates_change_nothing():
    base, flipped = make_metric(), make_metric()
    prediction = [[(X, [0.004, 0, 0], 0.7), (X, [0.0, 0.1, 0], 0.6)]]
    update(base, prediction, [[(X, [0, 0, 0], 0.2)]], [0.3])
    update(flipped, prediction, [[(-X, [0, 0.2, 0], 0.2)]], [0.3])
    assert base.bin_keys == PAPER_BIN_KEYS
    for key in PAPER_BIN_KEYS:
        assert base.compute()[key]["0.01"] == pytest.approx(
            flipped.compute()[key]["0.01"], nan_ok=True
        )
    at_1cm = base.compute()["all"]["0.01"]
    # The second prediction duplicates a matched plane: ignored, not a false positive.
    assert at_1cm["precision"] == 1.0 and at_1cm["recall"] == 1.0
    assert at_1cm["ap"] == pytest.approx(1.0)


def test_instances_without_reflective_planes_are_not_counted():
    metric = make_metric()
    update(metric, [[(X, [0, 0, 0], 0.9)]], [[]], [0.5])
    result = metric.compute()["all"]["0.01"]
    assert result["num_gt"] == 0 and result["precision"] == 0.0


def test_ransac_planes_of_exact_votes_score_one():
    """Exact votes for the plane x = 0.01 on 200 points: one confident, correct plane."""
    generator = torch.Generator().manual_seed(0)
    points = torch.rand(1, 400, 3, generator=generator) * 0.1
    points[0, :200, 0] = 0.01
    confidence = torch.zeros(1, 400)
    confidence[0, :200] = 0.95
    normals = X.expand(1, 400, 3).clone()
    metric = make_metric()
    gt_normals, gt_points, gt_mask, circumference = ground_truth([[(X, [0.01, 0, 0], 0.3)]])
    metric.update(
        gt_normals,
        gt_points,
        gt_mask,
        torch.tensor([0.5]),
        circumference,
        planes=fuse_planes(points, confidence, normals, ransac_config()),
    )
    result = metric.compute()["all"]["0.01"]
    assert result["recall"] == 1.0 and result["precision"] == 1.0


def test_pr_from_histograms_skips_empty_thresholds_and_breaks_ties_low():
    # 4 thresholds (0.25 ... 1.0); GT scores 0.5 and 1.0; no FP; 2 GT planes.
    gt_hist = torch.tensor([0, 0, 1, 0, 1])
    fp_hist = torch.zeros(5, dtype=torch.long)
    result = pr_from_histograms(gt_hist, fp_hist, torch.tensor(2))
    assert torch.isnan(result["precision"]).sum() == 0  # TP > 0 at every threshold here
    assert result["recall"].tolist() == [1.0, 1.0, 0.5, 0.5]
    assert float(result["best_threshold"]) == 0.25  # PxR = 1 at 0.25 and 0.5: lowest
    assert float(result["ap"]) == pytest.approx(1.0)
    empty = pr_from_histograms(torch.zeros(5, dtype=torch.long), fp_hist, torch.tensor(2))
    assert float(empty["pxr"]) == 0.0 and float(empty["ap"]) == 0.0


def test_precision_at_a_confidence_counts_the_planes_at_least_that_confident():
    # 4 thresholds (0.25 ... 1.0): GT scores 0.5 and 1.0, a false positive at 0.25.
    gt_hist = torch.tensor([0, 0, 1, 0, 1])
    fp_hist = torch.tensor([0, 1, 0, 0, 0])
    result = pr_from_histograms(gt_hist, fp_hist, torch.tensor(2))
    curves = {"thresholds": result["thresholds"], "precision": result["precision"][None, None]}
    assert precision_at(curves, 0, 0, 0.5) == 1.0
    assert precision_at(curves, 0, 0, 0.3) == 1.0  # the next threshold up: 0.5
    assert precision_at(curves, 0, 0, 0.25) == pytest.approx(2 / 3)
    empty = pr_from_histograms(torch.zeros(5, dtype=torch.long), fp_hist, torch.tensor(2))
    curves = {"thresholds": empty["thresholds"], "precision": empty["precision"][None, None]}
    assert precision_at(curves, 0, 0, 0.5) is None  # no plane that confident


def test_binned_auroc_equals_torchmetrics_binned_auroc() -> None:
    from torchmetrics.classification import BinaryAUROC

    generator = torch.Generator().manual_seed(0)
    fast, reference = BinnedAUROC(thresholds=50), BinaryAUROC(thresholds=50)
    for size in (3000, 500):
        labels = torch.rand(size, generator=generator) < 0.1
        # Informative but imperfect scores, with values exactly on thresholds and at 0 and 1.
        scores = (labels.float() * 0.3 + torch.rand(size, generator=generator) * 0.7).clamp(0, 1)
        scores[:60] = fast.thresholds[torch.arange(60) % 50]
        scores[60:70], scores[70:80] = 0.0, 1.0
        fast.update(scores, labels)
        reference.update(scores, labels.long())
    assert torch.equal(fast.confmat, reference.confmat)
    assert 0.7 < float(fast.compute()) < 1.0
    assert float(fast.compute()) == pytest.approx(float(reference.compute()), abs=1e-7)


def test_binned_auroc_rejects_logits() -> None:
    with pytest.raises(ValueError, match="probabilities"):
        BinnedAUROC().update(torch.tensor([-2.0, 3.0]), torch.tensor([0, 1]))


def test_planes_through_a_gt_axis_are_no_false_positives_in_the_axis_variant():
    """A can: one GT plane, the cross-section z = 0, and its axis z through the origin.
    Predictions: a plane through the axis (x = 0, 0.8), the cross-section (0.5), and a
    plane parallel to the axis but 5 cm from it (y = 0.05, 0.3). Table 1: P 1/3 or 1/2 at
    best, PxR 0.5; the variant drops the first from the false positives: P 1 at 0.5."""
    predictions = [[(X, (0, 0, 0), 0.8), (Z, (0, 0, 0), 0.5), (Y, (0, 0.05, 0), 0.3)]]
    gt = [[(Z, (0, 0, 0), 0.2)]]
    normals, points, mask, circumference = ground_truth(gt)
    axis = (Z[None], torch.zeros(1, 3), torch.tensor([True]))
    results = {}
    for variant in (False, True):
        metric = make_metric()
        metric.axis_planes = variant
        metric.update(
            normals, points, mask, torch.tensor([0.3]), circumference,
            planes=planes(predictions), axis=axis,
        )  # fmt: skip
        results[variant] = metric.compute()["all"]["0.01"]
    assert results[False]["pxr"] == pytest.approx(0.5) and results[False]["precision"] == 0.5
    assert results[True]["pxr"] == pytest.approx(1.0) and results[True]["precision"] == 1.0
    with pytest.raises(ValueError, match="needs the GT axes"):
        SymmetryPR([0.01], 20.0, [0.6, 0.8], [0.1, 0.15], axis_planes=True).update(
            normals, points, mask, torch.tensor([0.3]), circumference, planes=planes(predictions)
        )


def test_the_bins_are_named_by_their_configured_edges():
    assert occlusion_labels([0.6, 0.8]) == {
        "all": "all", "occ_lt60": "< 60 %", "occ_60_80": "60-80 %", "occ_ge80": ">= 80 %",
    }  # fmt: skip
    assert bin_labels([0.10, 0.125, 0.15], 100, "cm") == (
        "< 10 cm", "10-12.5 cm", "12.5-15 cm", ">= 15 cm",
    )  # fmt: skip
    metric = make_metric(occlusion_edges=[0.5], circumference_edges=[0.10, 0.125, 0.15])
    assert metric.bin_keys == (
        "all", "occ_lt50", "occ_ge50", "circ_lt10", "circ_10_12p5", "circ_12p5_15", "circ_ge15",
    )  # fmt: skip
    # Instances at occlusion 0.3 (found, circumference 0.2 m) and 0.7 (missed, 0.12 m).
    gt = [[(X, [0, 0, 0], 0.2)], [(X, [0, 0, 0], 0.12)]]
    update(metric, [[(X, [0, 0, 0], 0.9)], []], gt, [0.3, 0.7])
    result = {key: value["0.01"] for key, value in metric.compute().items() if key != "curves"}
    assert (result["occ_lt50"]["num_gt"], result["occ_lt50"]["recall"]) == (1, 1.0)
    assert (result["occ_ge50"]["num_gt"], result["occ_ge50"]["recall"]) == (1, 0.0)
    counts = [result[key]["num_gt"] for key in metric.bin_keys[3:]]
    assert counts == [0, 1, 0, 1]  # < 10, 10-12.5, 12.5-15, >= 15 cm
    axes = AxisPR([0.01], 20.0, occlusion_edges=[0.4, 0.6, 0.9])
    assert axes.bin_keys == ("all", "occ_lt40", "occ_40_60", "occ_60_90", "occ_ge90")
    for edges in ([], [0.8, 0.6], [0.6, 0.6]):
        with pytest.raises(ValueError, match=r"bins.occlusion: expected one or more increasing"):
            make_metric(occlusion_edges=edges)

"""One-to-one F1 and matched-plane errors on hand-built cases worked out here."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from symlit.detections import FusedPlanes
from symlit.metrics import score_bins
from symlit.plane_errors import PlaneErrors, best_f1, one_to_one_counts


def test_one_to_one_counts_by_threshold():
    # GT 0 is matched by predictions 0 (0.9) and 1 (0.8), GT 1 by prediction 2 (0.5).
    admissible = np.array([[True, False], [True, False], [False, True]])
    bins = score_bins(torch.tensor([0.9, 0.8, 0.5]), 10).numpy()
    counts = one_to_one_counts(admissible, bins, num_gt=2, num_thresholds=10)
    # Thresholds 0.1 ... 1.0: TP, FP, FN.
    assert counts[9].tolist() == [0, 0, 2]  # 1.0 keeps nothing
    assert counts[8].tolist() == [1, 0, 1]  # 0.9: prediction 0
    assert counts[7].tolist() == [1, 1, 1]  # 0.8: the duplicate is a false positive
    assert counts[4].tolist() == [2, 1, 0]  # 0.5: all three
    assert counts[0].tolist() == [2, 1, 0]


def test_the_assignment_is_one_to_one_where_greedy_would_miss():
    # The most confident prediction fits both GT planes, the other only GT 0: greedy by
    # confidence would pair the first with GT 0 and leave the second unmatched.
    admissible = np.array([[True, True], [True, False]])
    bins = np.array([9, 8])
    counts = one_to_one_counts(admissible, bins, num_gt=2, num_thresholds=10)
    assert counts[7].tolist() == [2, 0, 0]


def test_best_f1_picks_the_threshold_of_the_highest_f1():
    counts = torch.tensor([[2, 1, 0], [1, 0, 1], [0, 0, 2]])  # thresholds 1/3, 2/3, 1
    result = best_f1(counts)
    # F1 = 4/5 at 1/3, 2/3 at 2/3, 0 at 1.
    assert result == pytest.approx(
        {"f1": 0.8, "precision": 2 / 3, "recall": 1.0, "threshold": 1 / 3}
    )


def plane(normal, point, confidence):
    return (
        torch.tensor(normal, dtype=torch.float64),
        torch.tensor(point, dtype=torch.float64),
        confidence,
    )


def batch(predictions, gt):
    """One instance: predictions [(normal, point, confidence)], GT [(normal, point)]."""
    normals = torch.stack([p[0] for p in predictions])[None]
    points = torch.stack([p[1] for p in predictions])[None]
    confidence = torch.tensor([[p[2] for p in predictions]], dtype=torch.float64)
    planes = FusedPlanes(normals, points, confidence, torch.ones_like(confidence, dtype=torch.bool))
    gt_normals = torch.tensor([[g[0] for g in gt]], dtype=torch.float64)
    gt_points = torch.tensor([[g[1] for g in gt]], dtype=torch.float64)
    return gt_normals, gt_points, torch.ones(1, len(gt), dtype=torch.bool), planes


def test_errors_and_f1_of_a_tilted_and_shifted_plane():
    tilt = math.radians(3.0)
    predictions = [
        plane([math.sin(tilt), 0.0, math.cos(tilt)], [0.0, 0.0, 0.002], 0.9),  # 3 deg, 2 mm
        plane([0.0, 0.0, -1.0], [0.0, 0.0, 0.008], 0.6),  # the same GT, 0 deg, 8 mm
        plane([1.0, 0.0, 0.0], [0.05, 0.0, 0.0], 0.7),  # 5 cm off the second GT plane
    ]
    gt = [([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]), ([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])]
    metric = PlaneErrors(0.01, 20.0, [0.6, 0.8], num_thresholds=1000)
    gt_normals, gt_points, gt_mask, planes = batch(predictions, gt)
    metric.update(gt_normals, gt_points, gt_mask, torch.tensor([0.7]), planes=planes)
    result = metric.compute()
    errors = result["errors"]
    # GT 0: its most confident match is the 3-degree plane; GT 1 is not matched.
    assert errors["all"]["matched"] == 1
    assert errors["all"]["median_angle_deg"] == pytest.approx(3.0, abs=1e-4)
    assert errors["all"]["median_offset_mm"] == pytest.approx(2.0, abs=1e-6)
    assert errors["all"]["within_5_deg"] == 1.0
    assert errors["occ_60_80"] == errors["all"]
    assert errors["occ_lt60"]["matched"] == 0 and errors["occ_lt60"]["median_angle_deg"] is None
    # Thresholds in (0.7, 0.9] keep the 3-degree plane alone: TP 1, FP 0, FN 1 -> F1 2/3,
    # read at the lowest of them; lower ones add the two others as false positives.
    assert result["fscore"]["all"] == pytest.approx(
        {"f1": 2 / 3, "precision": 1.0, "recall": 0.5, "threshold": 0.701}
    )
    assert result["fscore"]["occ_lt60"]["f1"] == 0.0


def test_updates_in_parts_add_up_to_one_update():
    torch.manual_seed(0)
    normals = torch.nn.functional.normalize(torch.randn(6, 3, 3, dtype=torch.float64), dim=-1)
    points = 0.01 * torch.randn(6, 3, 3, dtype=torch.float64)
    noisy = torch.nn.functional.normalize(normals + 0.1 * torch.randn_like(normals), dim=-1)
    planes = FusedPlanes(
        noisy,
        points + 0.003,
        torch.rand(6, 3, dtype=torch.float64),
        torch.ones(6, 3, dtype=torch.bool),
    )
    mask = torch.ones(6, 3, dtype=torch.bool)
    occlusion = torch.linspace(0.3, 0.9, 6)
    whole = PlaneErrors(0.01, 20.0, [0.6, 0.8], 100)
    whole.update(normals, points, mask, occlusion, planes=planes)
    parts = PlaneErrors(0.01, 20.0, [0.6, 0.8], 100)
    for rows in (slice(0, 2), slice(2, 6)):
        part = FusedPlanes(
            noisy[rows], points[rows] + 0.003, planes.confidence[rows], planes.mask[rows]
        )
        parts.update(normals[rows], points[rows], mask[rows], occlusion[rows], planes=part)
    assert parts.compute() == whole.compute()
    assert whole.compute()["errors"]["all"]["matched"] > 0

"""One-to-one F1 and matched-plane errors on hand-built cases worked out here."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from symlit.detections import FusedPlanes
from symlit.metrics import score_bins
from symlit.plane_errors import (
    PlaneErrors,
    ReflectionPR,
    ShrecScores,
    SymmetryDistance,
    best_f1,
    one_to_one_counts,
    ranked_precision,
    reflection_errors,
)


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


def test_reflection_error_of_a_shifted_mirror_is_the_shift_over_the_reach():
    """One point at x = a, GT mirror x = 0 (it moves the point 2a), a predicted mirror
    x = delta (its image is 2 delta from the GT's): the error is delta / a."""
    a = 0.1
    points = torch.tensor([[[a, 0.0, 0.0]]], dtype=torch.float64)
    shifts = torch.tensor([0.0, 0.02, 0.03], dtype=torch.float64)
    pred_points = torch.zeros(1, 3, 3, dtype=torch.float64)
    pred_points[0, :, 0] = shifts
    pred_normals = torch.tensor([[[2.0, 0.0, 0.0]] * 3], dtype=torch.float64)  # any length
    gt = torch.tensor([[[1.0, 0.0, 0.0]]], dtype=torch.float64), torch.zeros(1, 1, 3)
    errors = reflection_errors(points, pred_normals, pred_points, gt[0], gt[1].double())
    torch.testing.assert_close(errors[0, :, 0], shifts / a)


def symmetrynet_numpy(points, pred, gt):
    """A direct transcription of SymmetryNet's rule (eval_ref_ycb.py): mirror about a
    plane through ``c`` with normal ``n``, mean gap over the largest GT displacement."""

    def reflect(x, centre, normal):
        normal = normal / np.linalg.norm(normal)
        return x - 2 * ((x - centre) @ normal)[:, None] * normal

    errors = np.zeros((len(pred), len(gt)))
    for i, (pred_normal, pred_centre) in enumerate(pred):
        for j, (gt_normal, gt_centre) in enumerate(gt):
            target = reflect(points, gt_centre, gt_normal)
            max_len = np.max(np.linalg.norm(target - points, axis=1))
            dense = np.linalg.norm(reflect(points, pred_centre, pred_normal) - target, axis=1)
            errors[i, j] = np.mean(dense) / max_len
    return errors


def test_reflection_errors_agree_with_a_numpy_transcription_of_symmetrynet():
    rng = np.random.default_rng(4)
    points = rng.normal(size=(200, 3)) * 0.05 + [0.0, 0.0, 0.8]
    pred = [(rng.normal(size=3), rng.normal(size=3) * 0.02 + [0, 0, 0.8]) for _ in range(4)]
    gt = [(rng.normal(size=3), rng.normal(size=3) * 0.02 + [0, 0, 0.8]) for _ in range(2)]
    ours = reflection_errors(
        torch.tensor(points)[None],
        torch.tensor(np.array([n for n, _ in pred]))[None],
        torch.tensor(np.array([c for _, c in pred]))[None],
        torch.tensor(np.array([n for n, _ in gt]))[None],
        torch.tensor(np.array([c for _, c in gt]))[None],
    )[0]
    np.testing.assert_allclose(ours.numpy(), symmetrynet_numpy(points, pred, gt), rtol=1e-9)


def test_symmetrynet_pr_of_one_true_and_one_false_prediction():
    """GT mirror x = 0 of a point at x = 0.1; predictions x = 0.03 (error 0.3 > tan 15 deg:
    a false positive at 0.9) and x = 0.02 (0.2: the true one, at 0.6). Below 0.6: P 0.5,
    R 1; above: nothing right. So P x R 0.5, F1 2/3, AP 0.5, in bins all and 60-80 %."""
    metric = ReflectionPR(15.0, [0.6, 0.8], 1000)
    planes = FusedPlanes(
        normals=torch.tensor([[[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]]]),
        points=torch.tensor([[[0.03, 0, 0], [0.02, 0, 0], [0.5, 0, 0]]]),
        confidence=torch.tensor([[0.9, 0.6, 0.0]]),
        mask=torch.tensor([[True, True, False]]),
    )
    metric.update(
        torch.tensor([[[0.1, 0.0, 0.0]]]),
        torch.tensor([[[1.0, 0, 0], [0, 0, 0]]]),
        torch.zeros(1, 2, 3),
        torch.tensor([[True, False]]),
        torch.tensor([0.7]),
        planes=planes,
    )
    table = metric.compute()
    row = table["occ_60_80"]
    assert (row["precision"], row["recall"], row["num_gt"]) == (0.5, 1.0, 1)
    assert row["pxr"] == pytest.approx(0.5) and row["ap"] == pytest.approx(0.5)
    assert row["f1"] == pytest.approx(2 / 3)
    assert table["all"] == row
    assert table["occ_lt60"]["num_gt"] == 0 and table["occ_lt60"]["pxr"] == 0.0


def test_ranked_precision_claims_each_gt_plane_once():
    # Most confident first: wrong, GT 0, GT 0 again (wrong now), GT 1.
    correct = np.array([[False, False], [True, False], [True, False], [False, True]])
    ap, top = ranked_precision(correct, 2)
    assert ap == pytest.approx((1 / 2 + 2 / 4) / 2) and not top
    assert ranked_precision(correct[1:], 2) == (pytest.approx((1 + 2 / 3) / 2), True)
    assert ranked_precision(np.zeros((0, 1), dtype=bool), 1) == (0.0, False)


def test_shrec_map_and_phc_of_two_instances():
    """Instance 0 (occlusion 0.3, 2 GT planes x = 0 and y = 0, diagonal 0.2 m, so 1 cm at
    epsilon 0.05): predictions tilted 30 deg (wrong, 0.9), x = 0.005 (right, 0.8), y = 0.02
    (2 cm: wrong, 0.7), y = 0 (right, 0.6): AP (1/2 + 2/4) / 2 = 0.5, top wrong. Instance
    1 (occlusion 0.9, x = 0): its one prediction right: AP 1, top right."""
    tilted = [math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0]
    planes = FusedPlanes(
        normals=torch.tensor(
            [[tilted, [1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]], [[-1.0, 0, 0]] + [[1.0, 0, 0]] * 3]
        ),
        points=torch.tensor(
            [
                [[0, 0, 0], [0.005, 0, 0], [0, 0.02, 0], [0, 0, 0.5]],
                [[0, 0, 0]] * 4,
            ]
        ).float(),
        confidence=torch.tensor([[0.9, 0.8, 0.7, 0.6], [0.5, 0.0, 0.0, 0.0]]),
        mask=torch.tensor([[True] * 4, [True, False, False, False]]),
    )
    metric = ShrecScores(
        theta=1 - math.cos(math.radians(20)), epsilon=0.05, occlusion_edges=[0.6, 0.8]
    )
    metric.update(
        torch.tensor([[[1.0, 0, 0], [0, 1.0, 0]], [[1.0, 0, 0], [0, 0, 0]]]),
        torch.zeros(2, 2, 3),
        torch.tensor([[True, True], [True, False]]),
        torch.tensor([0.3, 0.9]),
        torch.tensor([0.2, 0.2]),
        planes=planes,
    )
    table = metric.compute()
    assert table["occ_lt60"] == {"map": pytest.approx(0.5), "phc": 0.0, "instances": 1}
    assert table["occ_ge80"] == {"map": 1.0, "phc": 1.0, "instances": 1}
    assert table["all"] == {"map": pytest.approx(0.75), "phc": 0.5, "instances": 2}
    assert table["occ_60_80"] == {"map": None, "phc": None, "instances": 0}


def test_symmetry_distance_of_a_shifted_mirror_is_twice_the_shift():
    """A model symmetric about x = 0 (pairs (+-a, y, z), far apart in y and z), posed by a
    random rotation and translation: its GT plane mirrors it onto itself (SDE 0); the
    plane x = delta moves every mirrored point 2 delta from its partner (SDE 2 delta)."""
    from scipy.spatial.transform import Rotation

    a, delta = 0.05, 0.002
    grid = torch.tensor([[y, z] for y in (-0.1, 0.0, 0.1) for z in (-0.1, 0.1)])
    half = torch.cat([torch.full((len(grid), 1), a), grid], dim=1)
    model = torch.cat([half, half * torch.tensor([-1.0, 1.0, 1.0])])[None].double()
    rotation = torch.from_numpy(Rotation.random(random_state=3).as_matrix())
    translation = torch.tensor([0.1, -0.05, 0.8], dtype=torch.float64)
    pose = torch.cat([rotation, translation[:, None]], dim=1)[None]
    gt_normal = (rotation @ torch.tensor([1.0, 0, 0], dtype=torch.float64))[None, None]
    gt_point = translation[None, None]
    planes = FusedPlanes(
        normals=gt_normal.expand(1, 2, 3),
        points=torch.cat([gt_point + delta * gt_normal, gt_point], dim=1),
        confidence=torch.tensor([[0.9, 0.5]]),
        mask=torch.tensor([[True, True]]),
    )
    metric = SymmetryDistance(0.01, 20.0, [0.6, 0.8])
    metric.update(
        model, pose, gt_normal, gt_point, torch.tensor([[True]]), torch.tensor([0.5]), planes=planes
    )
    row = metric.compute()["all"]
    # The most confident matching prediction (the shifted one) is the one measured.
    assert row["predicted"]["count"] == 1
    assert row["predicted"]["median_mm"] == pytest.approx(2 * delta * 1000)
    assert row["gt"]["median_mm"] == pytest.approx(0.0, abs=1e-9)
    assert metric.compute()["occ_ge80"]["predicted"] == {
        "count": 0,
        "median_mm": None,
        "mean_mm": None,
    }

"""Losses against hand-worked values and limiting cases."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from symlit.geometry import sign_invariant_l1
from symlit.losses import (
    axis_feet,
    axis_loss,
    normal_loss,
    onplane_loss,
    onplane_targets,
    plane_distances,
    plane_set_loss,
    slab_loss,
)


def tiny_case():
    """Four points and one plane x = 0 (plus a padded plane)."""
    points = torch.tensor(
        [[[0.001, 0.0, 0.0], [0.0025, 0.0, 0.0], [0.01, 0.0, 0.0], [-0.0005, 0.02, 0.0]]]
    )
    plane_normals = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    plane_points = torch.zeros(1, 2, 3)
    plane_mask = torch.tensor([[True, False]])
    return points, plane_normals, plane_points, plane_mask


def test_targets_use_the_nearest_real_plane():
    points, normals, plane_points, mask = tiny_case()
    distances = plane_distances(points, normals, plane_points, mask)
    assert torch.isinf(distances[..., 1]).all()  # the padded plane is never near
    labels, nearest = onplane_targets(distances, eps=0.002)
    assert labels.tolist() == [[True, False, False, True]]
    labels3, _ = onplane_targets(distances, eps=0.003)
    assert labels3.tolist() == [[True, True, False, True]]
    assert nearest[labels].tolist() == [0, 0]


def test_onplane_loss_equals_the_hand_value():
    labels = torch.tensor([[True, False, False, True]])
    logits = torch.tensor([[0.0, 0.0, math.log(3.0), 0.0]])
    # BCE per point: -log(1/2) for the three logits 0, -log(1 - 3/4) for log 3.
    # Positives weighted by pos_weight = 2: mean of 2 ln2, ln2, ln4, 2 ln2.
    expected = (2 * math.log(2) + math.log(2) + math.log(4) + 2 * math.log(2)) / 4
    assert math.isclose(float(onplane_loss(logits, labels, 2.0, 0.0)), expected, rel_tol=1e-6)
    # Balanced weight: negatives / positives = 2 / 2 = 1.
    balanced = (math.log(2) * 3 + math.log(4)) / 4
    assert math.isclose(float(onplane_loss(logits, labels, None, 0.0)), balanced, rel_tol=1e-6)


def test_focal_onplane_loss_scales_each_point_by_how_wrong_it_is():
    labels = torch.tensor([[True, False, False, True]])
    logits = torch.tensor([[0.0, 0.0, math.log(3.0), 0.0]])
    # p = 1/2, 1/2, 3/4, 1/2; p_t = 1/2, 1/2, 1/4, 1/2; (1 - p_t)^2 = 1/4, 1/4, 9/16, 1/4.
    expected = (
        2 * math.log(2) / 4 + math.log(2) / 4 + math.log(4) * 9 / 16 + 2 * math.log(2) / 4
    ) / 4
    assert math.isclose(float(onplane_loss(logits, labels, 2.0, 2.0)), expected, rel_tol=1e-6)


def test_onplane_loss_falls_to_zero_as_predictions_approach_labels():
    labels = torch.rand(2, 500, generator=torch.Generator().manual_seed(0)) < 0.1
    signs = labels.float() * 2 - 1
    losses = [float(onplane_loss(signs * scale, labels, None, 0.0)) for scale in (0, 1, 4, 16)]
    assert losses == sorted(losses, reverse=True)
    assert losses[-1] < 1e-5


def test_normal_loss_hand_value_gate_and_sign_invariance():
    points, normals, plane_points, mask = tiny_case()
    distances = plane_distances(points, normals, plane_points, mask)
    predicted = F.normalize(
        torch.tensor([[[1.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-0.6, 0.8, 0.0]]]),
        dim=-1,
    )
    confidence = torch.tensor([[0.9, 0.9, 0.9, 0.5]])
    loss, gate = normal_loss(
        predicted, confidence, distances, normals, eps=0.003, confidence_threshold=0.6
    )
    # Gated: points 0 and 1 (near and confident); 2 is far, 3 is not confident.
    assert gate.tolist() == [[True, True, False, False]]
    # Point 0: |(0.707, 0.707, 0) - (1, 0, 0)|_1 = 0.293 + 0.707 = 1 (the + sign is closer);
    # point 1 is exactly -n: 0. Mean over the two gated points: 0.5.
    assert math.isclose(float(loss), 0.5, rel_tol=1e-5)
    flipped, _ = normal_loss(-predicted, confidence, distances, normals, 0.003, 0.6)
    torch.testing.assert_close(flipped, loss)


def test_normal_loss_without_gated_points_is_zero_and_differentiable():
    points, normals, plane_points, mask = tiny_case()
    distances = plane_distances(points, normals, plane_points, mask)
    predicted = torch.randn(1, 4, 3, requires_grad=True)
    loss, gate = normal_loss(predicted, torch.zeros(1, 4), distances, normals, 0.003, 0.6)
    assert not gate.any() and float(loss) == 0.0
    loss.backward()
    # A finite zero gradient (no 0 / 0 of an empty mean), not a missing or NaN one.
    assert torch.equal(predicted.grad, torch.zeros_like(predicted))


def test_sign_invariant_l1_is_symmetric_under_flips():
    generator = torch.Generator().manual_seed(1)
    a, b = torch.randn(100, 3, generator=generator), torch.randn(100, 3, generator=generator)
    torch.testing.assert_close(sign_invariant_l1(a, b), sign_invariant_l1(-a, b))
    torch.testing.assert_close(sign_invariant_l1(a, b), sign_invariant_l1(a, -b))
    assert torch.all(sign_invariant_l1(a, a) == 0)


def _gt_planes():
    """Two GT planes of one sample, x = 0.01 and y = -0.02, and an empty second sample."""
    normals = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]] * 2])
    points = torch.tensor([[[0.01, 0.0, 0.0], [0.0, -0.02, 0.0]], [[0.0, 0.0, 0.0]] * 2])
    mask = torch.tensor([[True, True], [False, False]])
    return normals, points, mask


def test_plane_set_loss_is_zero_on_the_gt_planes_up_to_sign_and_point_choice():
    normals, points, mask = _gt_planes()
    reference = torch.tensor([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]])
    # The same planes, flipped, through other points, in another order, plus a duplicate.
    proposals = torch.tensor([[[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]] * 2)
    proposal_points = torch.tensor([[[0.3, -0.02, 0.5], [0.01, 0.7, -0.2], [0.01, 0, 0]]] * 2)
    loss = plane_set_loss(proposals, proposal_points, normals, points, mask, reference, 0.01)
    assert float(loss) < 1e-6


def test_plane_set_loss_equals_the_hand_value():
    normals, points, mask = _gt_planes()
    reference = torch.zeros(2, 3)
    # One proposal x = 0.015 (5 mm off the first plane), one z = 0 (normal L1 error 2 to
    # both GT planes plus offsets 1 cm and 2 cm to them).
    proposals = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]] * 2)
    proposal_points = torch.tensor([[[0.015, 0.0, 0.0], [0.0, 0.0, 0.0]]] * 2)
    loss = plane_set_loss(proposals, proposal_points, normals, points, mask, reference, 0.01)
    # x = 0.01 vs x = 0.015: 0.5; y = -0.02 vs z = 0: 2 + 2; vs x = 0.015: 2 + 3.5.
    covering = (0.5 + min(4.0, 5.5)) / 2
    accuracy = (0.5 + min(3.0, 4.0)) / 2
    assert abs(float(loss) - 0.5 * (covering + accuracy)) < 1e-5


def test_plane_set_loss_covers_every_gt_plane_and_ignores_samples_without_planes():
    normals, points, mask = _gt_planes()
    reference = torch.zeros(2, 3)
    both = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]] * 2)
    both_points = torch.tensor([[[0.01, 0.0, 0.0], [0.0, -0.02, 0.0]]] * 2)
    one = both[:, :1].expand(-1, 2, -1)
    one_points = both_points[:, :1].expand(-1, 2, -1)
    assert float(plane_set_loss(both, both_points, normals, points, mask, reference, 0.01)) < 1e-6
    missed = plane_set_loss(one, one_points, normals, points, mask, reference, 0.01)
    assert float(missed) > 0.5  # the y plane is covered by nobody
    # Whatever the proposals of the sample without GT planes, they cost nothing.
    moved = both.clone()
    moved[1] = torch.tensor([0.6, 0.8, 0.0])
    again = plane_set_loss(moved, both_points, normals, points, mask, reference, 0.01)
    assert float(again) < 1e-6
    none = plane_set_loss(
        both, both_points, normals, points, torch.zeros_like(mask), reference, 0.01
    )
    assert float(none) == 0.0
    proposals = both.clone().requires_grad_()
    plane_set_loss(
        proposals, both_points, normals, points, torch.zeros_like(mask), reference, 0.01
    ).backward()
    assert torch.equal(proposals.grad, torch.zeros_like(proposals))


def test_axis_loss_is_zero_presence_aside_on_exact_predictions_and_has_gradients():
    """A can (axis z through (0.1, 0, 0.5)) and a box: exact directions (either sign) and
    feet cost nothing but the cross-entropy; errors cost their hand value."""
    points = torch.tensor(
        [[[0.13, 0.0, 0.5], [0.1, -0.02, 0.45]], [[0.0, 0.0, 0.6], [0.01, 0, 0.6]]]
    )
    axis = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    axis_point = torch.tensor([[0.1, 0.0, 0.5], [0.0, 0.0, 0.0]])
    has_axis = torch.tensor([True, False])
    feet = axis_feet(points, axis, axis_point)
    assert torch.allclose(feet[0], torch.tensor([[-0.03, 0.0, 0.0], [0.0, 0.02, 0.0]]))
    directions = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]).expand(2, 2, 3)
    logits = torch.tensor([[20.0, 20.0], [-20.0, -20.0]], requires_grad=True)
    exact = axis_loss(logits, directions, feet, points, axis, axis_point, has_axis, 0.01)
    assert float(exact["direction"]) == 0.0 and float(exact["foot"]) == pytest.approx(0.0, abs=1e-6)
    assert float(exact["presence"]) < 1e-8
    # A 1 cm foot error at offset scale 1 cm costs 1; a perpendicular direction costs 2 (L1).
    wrong_feet = feet + torch.tensor([0.0, 0.01, 0.0])
    wrong_directions = torch.tensor([1.0, 0.0, 0.0]).expand(2, 2, 3).clone().requires_grad_()
    loss = axis_loss(
        logits * 0, wrong_directions, wrong_feet, points, axis, axis_point, has_axis, 0.01
    )
    assert float(loss["foot"]) == pytest.approx(1.0, rel=1e-5)
    assert float(loss["direction"]) == pytest.approx(2.0)
    assert float(loss["presence"]) == pytest.approx(math.log(2.0), rel=1e-5)
    loss["loss"].backward()
    assert float(wrong_directions.grad[0].abs().sum()) > 0  # the can's points are trained
    assert float(wrong_directions.grad[1].abs().sum()) == 0  # the box's are not


def x_plane() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One GT plane, x = 0: its normals, points and mask, batch of one."""
    return (
        torch.tensor([[[1.0, 0.0, 0.0]]]),
        torch.zeros(1, 1, 3),
        torch.ones(1, 1, dtype=torch.bool),
    )


def slab_case(face_confidence: float, plane_confidence: float):
    """A box 6 cm deep along x, its mirror plane x = 0: a face of 300 points at x = -3 cm
    and a strip of 300 across the top; every normal predicted as the plane's."""
    generator = torch.Generator().manual_seed(0)
    face = torch.stack(
        [
            torch.full((300,), -0.03),
            torch.rand(300, generator=generator) * 0.05,
            torch.rand(300, generator=generator) * 0.05,
        ],
        dim=-1,
    )
    top = torch.stack(
        [
            torch.linspace(-0.03, 0.03, 300),
            torch.rand(300, generator=generator) * 0.05,
            torch.full((300,), 0.05),
        ],
        dim=-1,
    )
    points = torch.cat([face, top])[None]
    on_plane = points[0, :, 0].abs() < 0.002
    confidence = torch.full((600,), 0.05)
    confidence[:300] = face_confidence
    confidence[on_plane] = plane_confidence
    normals = torch.tensor([1.0, 0.0, 0.0]).expand(1, 600, 3)
    plane = x_plane()
    return points, confidence[None].requires_grad_(True), normals, plane, on_plane


def test_slab_loss_equals_the_hand_value():
    # Two points: P = 0.9 on the plane x = 0, P = 0.5 at x = 2 cm (ten bandwidths away, so
    # neither reaches the other's slab); the rival slab is the second point's.
    points = torch.tensor([[[0.0, 0.0, 0.0], [0.02, 0.0, 0.0]]])
    confidence = torch.tensor([[0.9, 0.5]])
    normals = torch.tensor([[[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]])  # either sign votes
    loss = slab_loss(confidence, normals, points, *x_plane(), 0.002, 0.01, 0.6)
    expected = F.softplus(torch.tensor(math.log(1.5) - math.log(1.9)))
    assert float(loss) == pytest.approx(float(expected), rel=1e-5)


def test_slab_loss_penalises_confidence_on_a_face_parallel_to_the_plane():
    points, leaking, normals, plane, on_plane = slab_case(face_confidence=0.3, plane_confidence=0.6)
    _, sharp, _, _, _ = slab_case(face_confidence=0.05, plane_confidence=0.6)
    leak_loss = slab_loss(leaking, normals, points, *plane, 0.002, 0.01, 0.6)
    sharp_loss = slab_loss(sharp, normals, points, *plane, 0.002, 0.01, 0.6)
    assert float(leak_loss) > float(sharp_loss) + 0.5
    leak_loss.backward()
    # Descent lowers the face's confidence and raises the plane's points'.
    assert (leaking.grad[0, :300] > 0).all()
    assert (leaking.grad[0, on_plane] < 0).all()


def test_slab_loss_counts_only_the_points_that_vote_for_the_planes_normal():
    points, leaking, normals, plane, _ = slab_case(face_confidence=0.3, plane_confidence=0.6)
    _, sharp, _, _, _ = slab_case(face_confidence=0.05, plane_confidence=0.6)
    turned = normals.clone()
    turned[0, :300] = torch.tensor([0.0, 1.0, 0.0])  # the face votes for another plane
    leak_loss = slab_loss(leaking, turned, points, *plane, 0.002, 0.01, 0.6)
    sharp_loss = slab_loss(sharp, turned, points, *plane, 0.002, 0.01, 0.6)
    assert float(leak_loss) == pytest.approx(float(sharp_loss), abs=1e-3)


def test_slab_loss_of_a_cloud_thinner_than_the_separation_is_zero_and_differentiable():
    points = torch.rand(1, 50, 3) * torch.tensor([0.008, 0.05, 0.05]) - torch.tensor([0.004, 0, 0])
    confidence = torch.rand(1, 50, requires_grad=True)
    normals = torch.tensor([1.0, 0.0, 0.0]).expand(1, 50, 3)
    plane = x_plane()
    loss = slab_loss(confidence, normals, points, *plane, 0.002, 0.01, 0.6)
    assert float(loss) == 0.0
    loss.backward()
    assert torch.equal(confidence.grad, torch.zeros_like(confidence))

"""RANSAC fusion recovers planes from synthetic point-wise predictions."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from symlit.geometry import normal_angle_deg
from symlit.inference import RansacConfig, fuse_planes, proposal_proximity, refine_planes
from symlit.network_planes import InferenceConfig, detect_network
from symlit.paths import CONFIG_DIR
from symlit.testing import box_predictions


def ransac_config() -> RansacConfig:
    """The real `conf/ransac/paper.yaml`, as the default inference config composes it."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate")
    return instantiate(cfg.inference.ransac)


def test_recovers_the_three_planes_of_a_box_ordered_by_confidence():
    config = ransac_config()
    for seed in range(5):
        points, confidence, normals, gt_normals, centre = box_predictions(1, 1000, 5.0, seed)
        planes = fuse_planes(
            points, confidence, normals, config, generator=torch.Generator().manual_seed(seed)
        )
        assert planes.mask[0].tolist() == [True, True, True], seed
        scores = planes.confidence[0]
        assert torch.all(scores[:-1] >= scores[1:])
        assert float(scores.min()) > 0.2
        found = set()
        for k in range(3):
            angles = normal_angle_deg(planes.normals[0, k][None], gt_normals[0])
            match = int(angles.argmin())
            offset = ((planes.points[0, k] - centre[0]) * gt_normals[0, match]).sum().abs()
            assert float(angles.min()) < 2.0, (seed, k, float(angles.min()))
            assert float(offset) < 0.002, (seed, k, float(offset))
            found.add(match)
        assert found == {0, 1, 2}


def test_random_normals_give_nothing_confident():
    config = ransac_config()
    points, confidence, normals, _, _ = box_predictions(8, 1000, 5.0, 0, random_normals=True)
    planes = fuse_planes(
        points, confidence, normals, config, generator=torch.Generator().manual_seed(0)
    )
    assert float(planes.confidence.max()) < 0.2


def test_no_confident_points_give_no_planes():
    config = ransac_config()
    points, confidence, normals, _, _ = box_predictions(2, 500, 5.0, 1)
    planes = fuse_planes(points, torch.full_like(confidence, 0.3), normals, config)
    assert not planes.mask.any() and float(planes.confidence.max()) == 0.0


def test_batched_fusion_equals_per_object_fusion():
    config = ransac_config()
    points, confidence, normals, _, _ = box_predictions(4, 600, 5.0, 2)
    # Seeded: the draws of a batch and of one object differ, and rarely pick another plane.
    together = fuse_planes(
        points, confidence, normals, config, generator=torch.Generator().manual_seed(1)
    )
    for b in range(4):
        alone = fuse_planes(
            points[b : b + 1],
            confidence[b : b + 1],
            normals[b : b + 1],
            config,
            generator=torch.Generator().manual_seed(1),
        )
        assert alone.mask[0].any()  # a comparison, not a pass by default
        for k in range(3):
            if alone.mask[0, k]:
                # Each plane found alone is in the batch's: same normal, same confidence.
                angles = normal_angle_deg(alone.normals[0, k], together.normals[b])
                angles = torch.where(together.mask[b], angles, torch.inf)
                closest = int(angles.argmin())
                assert float(angles[closest]) < 2.0
                assert float(together.confidence[b, closest]) == pytest.approx(
                    float(alone.confidence[0, k]), abs=1e-3
                )


def test_refinement_fixes_collinear_votes_with_the_normals():
    """Votes on one line (a plane's cut through a flat face) leave a pencil of planes: the
    predicted normals pick the right one, a point-only fit could not."""
    config = ransac_config()
    t = torch.linspace(-0.05, 0.05, 50)
    points = torch.stack([torch.zeros(50), t, torch.full((50,), 0.8)], -1)[None]
    true_normal = torch.tensor([1.0, 0.0, 0.0])
    normals = true_normal.expand(1, 50, 3).clone()
    members = torch.ones(1, 50, dtype=torch.bool)
    start = F.normalize(torch.tensor([[1.0, 0.0, 0.3]]), dim=-1)  # 17 degrees off
    refined, point = refine_planes(points, normals, members, start, points[:, 0], config)
    assert float(normal_angle_deg(refined[0], true_normal)) < 0.5
    assert abs(float(point[0, 0])) < 1e-4


def test_fusion_is_seeded():
    config = ransac_config()
    points, confidence, normals, _, _ = box_predictions(3, 800, 10.0, 3)
    first = fuse_planes(
        points, confidence, normals, config, generator=torch.Generator().manual_seed(5)
    )
    again = fuse_planes(
        points, confidence, normals, config, generator=torch.Generator().manual_seed(5)
    )
    torch.testing.assert_close(first.normals, again.normals)
    torch.testing.assert_close(first.confidence, again.confidence)


def test_confidence_is_the_covered_share_minus_the_authors_deviation_penalty():
    # 300 votes on the plane z = 0 and 100 on a parallel sheet 2 cm away, every normal
    # tilted 0.1 rad from z (100 points of low P, far off, only lower the threshold): the
    # plane covers 3/4 of Vote(C), and the authors' penalty is 4.5 times the mean absolute
    # component difference (the L1 distance / 3) over Vote(C).
    config = ransac_config()
    generator = torch.Generator().manual_seed(0)
    spread = torch.rand(500, 2, generator=generator) * 0.06
    heights = torch.cat([torch.zeros(300), torch.full((100,), 0.02), torch.full((100,), 0.5)])
    points = torch.cat([spread, heights[:, None]], dim=1)[None]
    confidence = torch.cat([torch.full((400,), 0.9), torch.full((100,), 0.1)])[None]
    tilt = torch.tensor(0.1)
    normals = torch.stack([tilt.sin(), torch.tensor(0.0), tilt.cos()]).expand(1, 500, 3)
    planes = fuse_planes(points, confidence, normals.contiguous(), config, generator=generator)
    assert planes.mask[0].tolist() == [True, False, False]
    l1 = float(tilt.sin() + 1 - tilt.cos())
    expected = 300 / 400 - config.deviation_penalty * l1 / 3
    assert float(planes.confidence[0, 0]) == pytest.approx(expected, abs=0.01)
    assert float(planes.points[0, 0, 2]) == pytest.approx(0.0, abs=1e-4)


def test_proposal_proximity_is_one_on_a_proposal_and_falls_with_the_nearest_ones_distance():
    points = torch.tensor([[[0.0, 0.0, 0.0], [0.002, 0.0, 0.0], [0.010, 0.0, 0.004]]])
    normals = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])  # x = 0 and z = 0.004
    centres = torch.tensor([[[0.0, 0.5, 0.0], [0.3, 0.0, 0.004]]])
    proximity = proposal_proximity(points, normals, centres, 0.002)
    expected = torch.tensor([[1.0, math.exp(-0.5), 1.0]])
    torch.testing.assert_close(proximity, expected)


def test_votes_weighed_by_a_proposal_find_the_mid_plane_where_a_face_outvotes_it():
    """A box whose every point says on-plane with the x-plane's normal: the paper's fusion
    puts the plane at one of the box's faces parallel to it (all of a face's points lie in
    one slab); weighed by a proposal through the box's middle, at the middle."""
    points, _, _, gt_normals, centre = box_predictions(1, 3000, 0.0, 0)
    normal = gt_normals[:, 0]
    normals = normal[:, None].expand_as(points).contiguous()
    # Half the points above step 1's threshold (P > the mean of the largest and the mean).
    half = torch.rand(points.shape[:2], generator=torch.Generator().manual_seed(1)) < 0.5
    confidence = torch.where(half, 0.95, 0.85)

    def offset(config: RansacConfig) -> float:
        outputs = {
            "onplane_logits": torch.logit(confidence),
            "normals": normals,
            "proposal_normals": normal[:, None],
            "proposal_points": centre[:, None],
        }
        inference = InferenceConfig(ransac=config, verification=None, axes=None)
        planes, _ = detect_network(points, outputs, None, None, inference, torch.Generator())
        assert planes.mask[0].any()
        best = int(torch.where(planes.mask[0], planes.confidence[0], -1.0).argmax())
        return float(((planes.points[0, best] - centre[0]) * normal[0]).sum().abs())

    assert abs(offset(ransac_config()) - 0.05) < 0.003  # the face at half the 10 cm side
    assert offset(replace(ransac_config(), proposal_gate=0.002)) < 0.002


def test_a_proposal_gate_without_proposals_is_refused_naming_the_key():
    points, confidence, normals, _, _ = box_predictions(1, 200, 5.0, 0)
    outputs = {"onplane_logits": torch.logit(confidence), "normals": normals}
    inference = InferenceConfig(
        ransac=replace(ransac_config(), proposal_gate=0.002), verification=None, axes=None
    )
    with pytest.raises(ValueError, match=re.escape("proposal_gate=0.002 needs a network")):
        detect_network(points, outputs, None, None, inference)
    with pytest.raises(ValueError, match=re.escape("proposal_gate must be null")):
        replace(ransac_config(), proposal_gate=0.0)

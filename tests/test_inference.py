"""RANSAC fusion recovers planes from synthetic point-wise predictions."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from symlit.geometry import normal_angle_deg
from symlit.inference import RansacConfig, fuse_planes, refine_planes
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


def test_refinement_keeps_the_plane_of_a_band_of_votes_across_a_flat_face():
    """Votes within the refit's distance of a plane that cuts a flat face form a band on the
    face, spread along the plane's normal and not at all along the face's: the configured
    normal weight keeps the plane; one below refine_distance / sqrt(3) turns it onto the face."""
    config = ransac_config()
    generator = torch.Generator().manual_seed(0)
    across = (torch.rand(400, generator=generator) - 0.5) * 0.02  # x: 1 cm either side
    along = (torch.rand(400, generator=generator) - 0.5) * 0.1
    points = torch.stack([across, along, torch.full((400,), 0.8)], -1)[None]  # the face z = 0.8
    true_normal = torch.tensor([1.0, 0.0, 0.0])
    normals = true_normal.expand(1, 400, 3).clone()
    members = torch.ones(1, 400, dtype=torch.bool)
    start = true_normal[None].clone()
    centre = torch.tensor([[0.0, 0.0, 0.8]])
    refined, point = refine_planes(points, normals, members, start, centre, config)
    assert float(normal_angle_deg(refined[0], true_normal)) < 1.0
    assert abs(float(point[0, 0])) < 1e-3
    light = replace(config, normal_scale=0.5 * config.refine_distance / math.sqrt(3))
    turned, _ = refine_planes(points, normals, members, start, centre, light)
    assert float(normal_angle_deg(turned[0], torch.tensor([0.0, 0.0, 1.0]))) < 1.0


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
    # component difference (the L1 distance / 3) over Vote(C). The refit weighs the points
    # alone here (normal_scale 0), so that the plane is z = 0 whatever the normals say.
    config = replace(ransac_config(), normal_scale=0.0)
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

"""The geometric baseline on complete shapes and closed-form cases."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from symlit.baselines.geometric import (
    GeometricConfig,
    detect_planes,
    score_planes,
    symmetric_fit,
)
from symlit.geometry import (
    estimate_normals,
    free_space_violations,
    mirror_pair_planes,
    normal_angle_deg,
    plane_from_normal_point,
    plane_modes,
    reflect_normals,
    reflect_points,
)
from symlit.paths import CONFIG_DIR
from symlit.synth.shapes import ProceduralShape, procedural_library

CONFIG: GeometricConfig = instantiate(OmegaConf.load(CONFIG_DIR / "baseline" / "geometric.yaml"))
SHAPES = {shape.name: shape for shape in procedural_library()}
OFFSET = torch.tensor([0.04, -0.03, 0.8])


def posed_shape(shape: ProceduralShape, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The complete shape (3 mm samples) in a random pose, and the pose's rotation."""
    rotation = torch.tensor(Rotation.random(random_state=seed).as_matrix(), dtype=torch.float32)
    points = torch.tensor(shape.sample(0.003).points, dtype=torch.float32)
    return points @ rotation.T + OFFSET, rotation


def plane_errors(normal, point, true_normal, true_point) -> tuple[float, float]:
    """(angle in degrees, offset of the detected point from the true plane in metres)."""
    angle = float(normal_angle_deg(normal, true_normal))
    return angle, abs(float((point - true_point) @ true_normal))


def detections(planes) -> list[tuple[torch.Tensor, torch.Tensor, float]]:
    mask = planes.mask[0]
    confidence = planes.confidence[0][mask].tolist()
    return list(zip(planes.normals[0][mask], planes.points[0][mask], confidence, strict=True))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_complete_box_gives_its_three_planes(seed):
    shape = SHAPES["box_cereal"]  # 16 x 6 x 22 cm: no other mirror planes
    points, rotation = posed_shape(shape, seed)
    planes = detect_planes(points, CONFIG, generator=torch.Generator().manual_seed(seed))
    found = detections(planes)
    assert len(found) == 3
    for true_normal in torch.eye(3) @ rotation.T:
        best = min(plane_errors(n, p, true_normal, OFFSET) for n, p, _ in found)
        assert best[0] <= 2.0 and best[1] <= 0.002, best
    assert all(confidence > 0.5 for *_, confidence in found)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_complete_cylinder_gives_true_planes_only(seed):
    shape = SHAPES["can_soup"]
    points, rotation = posed_shape(shape, seed)
    axis = rotation[:, 2]
    config = replace(CONFIG, max_planes=8)
    planes = detect_planes(points, config, generator=torch.Generator().manual_seed(seed))
    found = detections(planes)
    across = [plane_errors(n, p, axis, OFFSET) for n, p, _ in found]
    assert min(across) <= (2.0, 0.002), "the plane across the axis is missing"
    for (normal, point, _), (angle, offset) in zip(found, across, strict=True):
        if angle <= 2.0 and offset <= 0.002:
            continue
        # Otherwise a plane through the axis: normal perpendicular to it, axis in the plane.
        assert 90.0 - float(normal_angle_deg(normal, axis)) <= 2.0
        assert abs(float((OFFSET - point) @ normal)) <= 0.002


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_complete_mug_gives_its_handle_plane_first(seed):
    shape = SHAPES["mug"]
    points, rotation = posed_shape(shape, seed)
    planes = detect_planes(points, CONFIG, generator=torch.Generator().manual_seed(seed))
    normal, point, _ = detections(planes)[0]
    angle, offset = plane_errors(normal, point, rotation[:, 1], OFFSET)
    assert angle <= 2.0 and offset <= 0.002, (angle, offset)


def test_symmetric_fit_recovers_a_box_plane_from_a_tilted_start():
    shape = SHAPES["box_sugar"]
    points = torch.tensor(shape.sample(0.003).points, dtype=torch.float32)
    normals = estimate_normals(points[None], CONFIG.normal_neighbours)[0][0]
    tilt = torch.tensor([1.0, math.tan(math.radians(8.0)), 0.0])
    start = plane_from_normal_point(tilt, torch.tensor([0.006, 0.0, 0.0]))[None]
    fitted = symmetric_fit(points, normals, start, CONFIG, torch.Generator().manual_seed(0))
    assert float(normal_angle_deg(fitted[0, :3], torch.tensor([1.0, 0.0, 0.0]))) < 0.5
    assert abs(float(fitted[0, 3])) < 5e-4


def test_mirrored_pairs_vote_for_their_plane():
    # Random oriented points and their mirror images about a known plane: only pairs whose
    # normals mirror each other propose planes, and the mirror pairs all propose that one.
    generator = torch.Generator().manual_seed(0)
    plane = plane_from_normal_point(torch.tensor([0.3, -0.5, 0.8]), torch.tensor([0.0, 0.01, 0]))
    half = torch.rand(150, 3, generator=generator) * 0.1
    normals = torch.nn.functional.normalize(torch.randn(150, 3, generator=generator), dim=-1)
    points = torch.cat([half, reflect_points(half[None], plane[None])[0]])
    normals = torch.cat([normals, reflect_normals(normals[None], plane[None])[0]])
    config = replace(CONFIG, pair_samples=40000)
    proposals, kept = mirror_pair_planes(
        points[None],
        normals[None],
        config.pair_samples,
        config.pair_normal_angle,
        config.min_pair_separation,
        generator,
    )
    # 1 in 300 draws is a mirror pair; random normals rarely pass the 10 degree test.
    assert 0 < int(kept.sum()) < 0.05 * config.pair_samples
    modes, found = plane_modes(proposals, kept, 1, config.cluster_angle, config.cluster_distance)
    assert bool(found[0, 0])
    mode = modes[0, 0]
    assert float(normal_angle_deg(mode[:3], plane[:3])) < 0.5
    assert abs(float(mode[3]) - float(plane[3]) * float(torch.sign(mode[:3] @ plane[:3]))) < 1e-3


def test_reflected_normals_follow_the_plane():
    plane = plane_from_normal_point(torch.tensor([0.0, 0.0, 1.0]), torch.zeros(3))[None]
    normals = torch.tensor([[[0.0, 0.6, 0.8], [1.0, 0.0, 0.0]]])
    expected = torch.tensor([[[0.0, 0.6, -0.8], [1.0, 0.0, 0.0]]])
    assert torch.allclose(reflect_normals(normals, plane), expected)


def test_free_space_is_in_front_of_the_measured_depth():
    intrinsics = torch.tensor([[500.0, 0.0, 32.0], [0.0, 500.0, 24.0], [0.0, 0.0, 1.0]])
    depth = torch.full((48, 64), 1.0)
    depth[:, :8] = 0.0  # no reading in the first columns
    points = torch.tensor(
        [
            [0.0, 0.0, 0.5],  # in front of the wall: the camera saw through it
            [0.0, 0.0, 0.995],  # on the wall, within the margin
            [0.0, 0.0, 1.5],  # behind the wall: hidden, no contradiction
            [1.0, 0.0, 0.5],  # column 1032: outside the image
            [-0.05, 0.0, 0.5],  # column -18: outside
            [-0.025, 0.0, 0.5],  # column 7: no reading there
        ]
    )
    violating = free_space_violations(points[None], depth[None], intrinsics[None], 0.01)[0]
    assert violating.tolist() == [True, False, False, False, False, False]


def test_the_depth_image_rejects_a_plane_whose_mirror_image_was_seen_through():
    # A flat square facing the camera; the plane of the square itself maps it onto itself
    # (no informative points), a plane behind it mirrors it further away (hidden: allowed)
    # and a plane in front of it mirrors it into free space (contradicted).
    grid = torch.linspace(-0.05, 0.05, 30)
    x, y = torch.meshgrid(grid, grid, indexing="ij")
    square = torch.stack([x.ravel(), y.ravel(), torch.full((900,), 1.0)], 1)
    slab = torch.cat([square, square + torch.tensor([0.0, 0.0, 0.02])])  # two parallel sheets
    intrinsics = torch.tensor([[500.0, 0.0, 64.0], [0.0, 500.0, 64.0], [0.0, 0.0, 1.0]])
    depth = torch.full((128, 128), 2.0)
    depth[39:90, 39:90] = 1.0  # the near sheet, seen; background at 2 m
    centroid = slab.mean(0)
    centred = slab - centroid
    normals = torch.tensor([0.0, 0.0, 1.0]).expand_as(centred).contiguous()
    z = torch.tensor([0.0, 0.0, 1.0])
    planes = plane_from_normal_point(z.expand(2, 3), torch.tensor([[0, 0, 0.0], [0, 0, -0.03]]))
    scores = score_planes(
        centred, normals, torch.tensor(0.0034), planes, CONFIG, centroid, depth, intrinsics
    )
    # The mid-plane between the sheets maps them onto each other: a perfect fit.
    assert scores.fit[0] > 0.95 and scores.violation[0] == 0
    # The plane 3 cm in front of the centre mirrors both sheets to 0.95 m and below: seen
    # through (the camera measured 1 m there).
    assert scores.violation[1] > 0.95 and scores.confidence[1] == 0
    without_depth = score_planes(centred, normals, torch.tensor(0.0034), planes, CONFIG, centroid)
    assert without_depth.violation.tolist() == [0.0, 0.0]


def test_too_few_points_give_no_planes():
    planes = detect_planes(torch.rand(CONFIG.normal_neighbours, 3), CONFIG)
    assert not planes.mask.any() and planes.normals.shape == (1, CONFIG.max_planes, 3)


def test_detection_is_seeded():
    points, _ = posed_shape(SHAPES["bottle_mustard"], 3)
    first = detect_planes(points, CONFIG, generator=torch.Generator().manual_seed(5))
    second = detect_planes(points, CONFIG, generator=torch.Generator().manual_seed(5))
    assert torch.equal(first.normals, second.normals)
    assert np.array_equal(first.confidence.numpy(), second.confidence.numpy())

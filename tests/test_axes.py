"""Rotation axes: the line geometry, the geometric baseline's search, the fusion of
point-wise axis votes and the axis metric, on analytic cases."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from symlit.axis_fusion import AxisFusionConfig, fuse_axes
from symlit.baselines.geometric import GeometricConfig, axis_of_cloud, prepare_cloud
from symlit.detections import FusedAxes
from symlit.geometry import (
    axis_from_normal_lines,
    axis_match_errors,
    backproject,
    normal_line_residuals,
    point_line_distance,
    project,
    rotate_about_axes,
)
from symlit.geometry.axis_search import AxisHypotheses, AxisSearchConfig, normal_line_share
from symlit.losses import axis_feet
from symlit.metrics import AxisPR
from symlit.network_planes import class_axis_prior, detect_network
from symlit.paths import CONFIG_DIR
from symlit.testing import can_view
from symlit.verification import VerificationConfig, frame_axes
from tests.test_registration import uninformative_outputs
from tests.test_verification import box_view, inference_config

BASELINE: GeometricConfig = instantiate(OmegaConf.load(CONFIG_DIR / "baseline" / "geometric.yaml"))
INTRINSICS = torch.tensor([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
HEIGHT = 0.10  # m, of the solids below, centred on the origin along z


def solid_of_revolution(kind: str, count: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Points and outward unit normals of a closed solid about the z axis: a cylinder
    (radius 3 cm) or a cone frustum (radius 4 cm at the bottom, 1 cm at the top), 10 cm
    high, with its flat caps; a fifth of the points on the caps."""
    generator = torch.Generator().manual_seed(seed)
    side = count - count // 5
    turn = torch.rand(side, generator=generator) * 2 * math.pi
    height = (torch.rand(side, generator=generator) - 0.5) * HEIGHT
    bottom, top = (0.03, 0.03) if kind == "cylinder" else (0.04, 0.01)
    slope = (bottom - top) / HEIGHT  # radius lost per metre of height
    radius = bottom - slope * (height + HEIGHT / 2)
    points = torch.stack([radius * turn.cos(), radius * turn.sin(), height], dim=-1)
    normals = torch.stack([turn.cos(), turn.sin(), torch.full_like(turn, slope)], dim=-1)
    caps = count // 5
    which = torch.rand(caps, generator=generator) < 0.5
    cap_radius = torch.where(which, top, bottom) * torch.rand(caps, generator=generator).sqrt()
    cap_turn = torch.rand(caps, generator=generator) * 2 * math.pi
    cap_height = torch.where(which, HEIGHT / 2, -HEIGHT / 2)
    cap_points = torch.stack(
        [cap_radius * cap_turn.cos(), cap_radius * cap_turn.sin(), cap_height], dim=-1
    )
    cap_normals = torch.zeros(caps, 3)
    cap_normals[:, 2] = torch.where(which, 1.0, -1.0)
    return (
        torch.cat([points, cap_points]),
        torch.nn.functional.normalize(torch.cat([normals, cap_normals]), dim=-1),
    )


def box_surface(count: int, seed: int) -> torch.Tensor:
    """Points on the faces of a 8 x 6 x 12 cm box centred on the origin."""
    generator = torch.Generator().manual_seed(seed)
    local = torch.rand(count, 3, generator=generator) * 2 - 1
    face = torch.randint(0, 3, (count,), generator=generator)
    sign = torch.where(torch.rand(count, generator=generator) < 0.5, -1.0, 1.0)
    local[torch.arange(count), face] = sign
    return local * torch.tensor([0.04, 0.03, 0.06])


def posed(points: torch.Tensor, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``points`` in a random pose 0.6 m in front of the camera; the rotation (3, 3) and the
    translation (3,)."""
    rotation = torch.from_numpy(Rotation.random(random_state=seed).as_matrix()).float()
    translation = torch.tensor([0.02, -0.01, 0.6])
    return points @ rotation.T + translation, rotation, translation


def camera_view(surface: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """What a camera sees of a dense ``surface`` (M, 3) in front of a wall at 1 m:
    z-buffered pixels' points (N, 3) and the depth image (480, 640), metres."""
    pixels = project(surface, INTRINSICS).round().long()
    flat = pixels[:, 1] * 640 + pixels[:, 0]
    depth = torch.full((480 * 640,), 1.0)
    depth = depth.scatter_reduce(0, flat, surface[:, 2], reduce="amin")
    seen = torch.zeros(480 * 640, dtype=torch.bool)
    seen[flat] = True
    index = seen.nonzero()[:, 0]
    points = backproject((index % 640).float(), (index // 640).float(), depth[index], INTRINSICS)
    return points, depth.view(480, 640)


def verification_config() -> VerificationConfig:
    """The default inference's verification (``conf/verification/default.yaml``)."""
    return inference_config("default").verification


def fusion_config(**changes) -> AxisFusionConfig:
    return instantiate(OmegaConf.load(CONFIG_DIR / "axis_fusion" / "default.yaml"), **changes)


def test_rotation_about_an_axis_is_rodrigues_closed_form():
    points = torch.tensor([[[1.0, 0.0, 0.5], [0.0, 2.0, -1.0]]])
    axis_point = torch.tensor([[[0.0, 0.0, 3.0]]])
    axis = torch.tensor([[[0.0, 0.0, 1.0]]])
    rotated = rotate_about_axes(points, axis_point, axis, [90.0, 180.0])[0, 0]
    expected = torch.tensor(
        [[[0.0, 1.0, 0.5], [-2.0, 0.0, -1.0]], [[-1.0, 0.0, 0.5], [0.0, -2.0, -1.0]]]
    )
    torch.testing.assert_close(rotated, expected, atol=1e-6, rtol=0)
    # A shifted axis: the distance to it is kept, the points on it stay.
    shifted = rotate_about_axes(points, torch.tensor([[[1.0, 0.0, 0.0]]]), axis, [57.0])[0, 0, 0]
    torch.testing.assert_close(shifted[0], points[0, 0])
    torch.testing.assert_close(
        point_line_distance(shifted[None], torch.tensor([1.0, 0.0, 0.0]), axis[0, 0]),
        point_line_distance(points, torch.tensor([1.0, 0.0, 0.0]), axis[0, 0]),
    )


def errors_to_the_posed_axis(
    axes: FusedAxes, rotation: torch.Tensor, translation: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Angle (degrees) and distance (metres, over the solid's height) of the first axis
    from the posed solid's axis."""
    return axis_match_errors(
        axes.directions,
        axes.points,
        rotation[:, 2][None],
        translation[None],
        torch.tensor([[-HEIGHT / 2, HEIGHT / 2]]),
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("kind", ["cylinder", "cone"])
def test_the_line_meeting_exact_normal_lines_is_the_axis(kind, dtype):
    surface, normals = solid_of_revolution(kind, 3000, seed=1)
    points, rotation, translation = posed(surface, seed=1)
    points, normals = points.to(dtype), (normals @ rotation.T).to(dtype)
    centroid = points.mean(0)
    weights = torch.ones(1, 1, len(points), dtype=dtype)
    direction, point = axis_from_normal_lines((points - centroid)[None], normals[None], weights)
    angle, distance = axis_match_errors(
        direction[0],
        point[0] + centroid,
        rotation[:, 2].to(dtype)[None],
        translation.to(dtype)[None],
        torch.tensor([[-HEIGHT / 2, HEIGHT / 2]], dtype=dtype),
    )
    assert float(angle) < 0.01 and float(distance) < 1e-5
    # The found line is the one the normal lines meet: no residual.
    residual = normal_line_residuals((points - centroid)[None], normals[None], point, direction)
    assert float(residual.max()) < 1e-4


@pytest.mark.parametrize("kind", ["cylinder", "cone"])
def test_baseline_finds_the_axis_of_a_complete_solid_of_revolution(kind):
    surface, _ = solid_of_revolution(kind, 4000, seed=2)
    points, rotation, translation = posed(surface, seed=2)
    generator = torch.Generator().manual_seed(0)
    axes = axis_of_cloud(prepare_cloud(points, BASELINE, generator), BASELINE, generator=generator)
    angle, distance = errors_to_the_posed_axis(axes, rotation, translation)
    assert bool(axes.mask[0, 0]) and float(angle) < 2.0 and float(distance) < 0.002
    assert float(axes.confidence[0, 0]) > 0.8


def test_baseline_gives_a_box_no_confident_axis():
    """Seen by a camera with its depth image, or complete: no rotation about any line maps
    a box onto itself, while a seen can keeps a confident axis."""
    for seed in range(3):
        points, depth = camera_view(posed(box_surface(200_000, seed), seed)[0])
        generator = torch.Generator().manual_seed(seed)
        cloud = prepare_cloud(points, BASELINE, generator)
        seen = axis_of_cloud(cloud, BASELINE, depth, INTRINSICS, generator)
        complete = prepare_cloud(posed(box_surface(4000, seed), seed)[0], BASELINE, generator)
        unseen = axis_of_cloud(complete, BASELINE, generator=generator)
        can_points, can_depth = camera_view(
            posed(solid_of_revolution("cylinder", 200_000, seed)[0], seed)[0]
        )
        can = axis_of_cloud(
            prepare_cloud(can_points, BASELINE, generator),
            BASELINE,
            can_depth,
            INTRINSICS,
            generator,
        )
        assert float(seen.confidence.max()) < 0.35, seed
        assert float(unseen.confidence.max()) < 0.35, seed
        assert float(can.confidence.max()) > 0.4, seed


def exact_votes(points: torch.Tensor, rotation: torch.Tensor, translation: torch.Tensor):
    """Perfect point-wise axis predictions: probability 1, the axis, each point's foot."""
    axis = rotation[:, 2][None]
    feet = axis_feet(points[None], axis, translation[None])
    return torch.ones(1, len(points)), axis[:, None].expand(1, len(points), 3), feet


@pytest.mark.parametrize("refine", [None, 0.004])
@pytest.mark.parametrize("kind", ["cylinder", "cone"])
def test_fusion_of_exact_point_predictions_gives_the_axis(kind, refine):
    surface, _ = solid_of_revolution(kind, 3000, seed=3)
    points, rotation, translation = posed(surface, seed=3)
    probability, directions, feet = exact_votes(points, rotation, translation)
    # Half the points vote for a wrong line 5 cm away: the fusion keeps the majority.
    wrong = torch.arange(len(points)) % 3 == 0
    directions = torch.where(wrong[None, :, None], torch.tensor([1.0, 0.0, 0.0]), directions)
    feet = torch.where(wrong[None, :, None], feet + 0.05, feet)
    axes = fuse_axes(
        points[None], probability, directions, feet, fusion_config(refine_residual=refine)
    )
    angle, distance = errors_to_the_posed_axis(axes, rotation, translation)
    assert bool(axes.mask[0, 0]) and float(angle) < 2.0 and float(distance) < 0.002
    # Confidence: the mean probability (1) times the share that voted for the axis.
    assert float(axes.confidence[0, 0]) == pytest.approx(1 - float(wrong.float().mean()), abs=0.01)


def test_fusion_gives_no_axis_where_the_points_say_there_is_none():
    surface, _ = solid_of_revolution("cylinder", 1000, seed=4)
    points, rotation, translation = posed(surface, seed=4)
    probability, directions, feet = exact_votes(points, rotation, translation)
    config = fusion_config()
    axes = fuse_axes(points[None], probability * 0.3, directions, feet, config)
    assert not bool(axes.mask.any()) and float(axes.confidence.max()) == 0.0
    padded = torch.zeros(1, len(points), dtype=torch.bool)
    padded[:, :10] = True  # ten real points, all sure: the padding does not dilute them
    axes = fuse_axes(points[None], probability, directions, feet, config, valid=padded)
    assert bool(axes.mask[0, 0]) and float(axes.confidence[0, 0]) == pytest.approx(1.0)


def hand_built_axes(*lines) -> FusedAxes:
    """One object per (direction, point, confidence); None: no axis."""
    axes = FusedAxes.empty(len(lines), 1)
    for row, line in enumerate(lines):
        if line is not None:
            direction, point, confidence = line
            axes.directions[row, 0] = torch.nn.functional.normalize(torch.tensor(direction), dim=0)
            axes.points[row, 0] = torch.tensor(point)
            axes.confidence[row, 0] = confidence
            axes.mask[row, 0] = True
    return axes


def test_axis_metric_on_hand_built_cases():
    """Four instances, all < 60 % occluded but the last: a can found exactly (0.9), a can
    found 15 degrees off through its centre (0.6: the lines are 12.9 mm apart at its ends,
    5 cm from the centre), a box given an axis (0.8), a can missed, 85 % occluded.

    At d_th = 3 cm: TP 0.9 and 0.6, FP 0.8, 3 GT: the best product at thresholds up to 0.6
    (P 2/3, R 2/3); AP = 1/3 x 1 (at 0.9) + 1/3 x 2/3 (at 0.6). At 1 cm the tilted axis is a
    false positive too: P 1, R 1/3 at 0.9."""
    z = [0.0, 0.0, 1.0]
    gt_directions = torch.tensor([z, z, [0.0, 0.0, 0.0], z])
    gt_points = torch.tensor([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5], [0.0, 0.0, 0.0], [0.0, 0.1, 0.5]])
    has_axis = torch.tensor([True, True, False, True])
    # Observed points 5 cm either side of each centre along z: the extent of each object.
    points = gt_points[:, None] + torch.tensor([[0.0, 0.0, -0.05], [0.0, 0.0, 0.05]])
    occlusion = torch.tensor([0.1, 0.2, 0.3, 0.85])
    tilt = math.radians(15.0)
    axes = hand_built_axes(
        (z, [0.0, 0.0, 0.7], 0.9),
        ([math.sin(tilt), 0.0, math.cos(tilt)], [0.1, 0.0, 0.5], 0.6),
        (z, [0.0, 0.0, 0.0], 0.8),
        None,
    )
    metric = AxisPR([0.01, 0.03], 20.0, [0.6, 0.8])
    metric.update(gt_directions, gt_points, has_axis, points, occlusion, axes)
    table = metric.compute()
    loose, strict = table["all"]["0.03"], table["all"]["0.01"]
    assert loose["num_gt"] == 3
    assert (loose["precision"], loose["recall"]) == (pytest.approx(2 / 3), pytest.approx(2 / 3))
    assert loose["ap"] == pytest.approx(1 / 3 + 1 / 3 * 2 / 3)
    assert (strict["precision"], strict["recall"]) == (1.0, pytest.approx(1 / 3))
    assert strict["ap"] == pytest.approx(1 / 3)
    assert table["occ_lt60"]["0.03"]["pxr"] == pytest.approx(2 / 3)  # 2 TP, 1 FP, 2 GT
    assert table["occ_ge80"]["0.03"]["num_gt"] == 1
    assert table["occ_ge80"]["0.03"]["recall"] == 0.0
    # Unannotated instances (NaN occlusion) count nowhere.
    metric.reset()
    metric.update(gt_directions, gt_points, has_axis, points, torch.full((4,), math.nan), axes)
    assert metric.compute()["all"]["0.01"]["num_gt"] == 0
    assert int(metric.fp_hist.sum()) == 0


def test_normal_lines_meet_a_solid_of_revolutions_axis_and_only_a_strip_of_a_boxs():
    """The share of the normal lines that meet an axis: every line of a cylinder's side
    meets its axis, few meet a line 1 cm off it; a box's sides meet the line through
    its middle along its long edges only where they cross it (a strip 2 x 2 mm of the
    8 and 6 cm sides: a twentieth), and its caps across the axis do not count."""
    surface, normals = solid_of_revolution("cylinder", 3000, seed=4)
    axis = torch.tensor([[[0.0, 0.0, 1.0]]])
    on_axis = AxisHypotheses(
        axis.expand(1, 2, 3), torch.tensor([[[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]])
    )
    share = normal_line_share(
        surface[None], normals[None], on_axis, torch.tensor([0.003]), 0.002, 0.5
    )
    assert float(share[0, 0]) == 1.0 and float(share[0, 1]) < 0.2
    box = box_surface(20_000, seed=4)
    face = (box.abs() / torch.tensor([0.04, 0.03, 0.06])).argmax(-1)
    box_normals = torch.nn.functional.one_hot(face, 3).float() * box.sign()
    middle = AxisHypotheses(axis, torch.zeros(1, 1, 3))
    share = normal_line_share(
        box[None], box_normals[None], middle, torch.tensor([0.003]), 0.002, 0.5
    )
    sides = face != 2
    strip = (box[sides, :2].abs().amin(-1) <= 0.002).float().mean()
    torch.testing.assert_close(share[0, 0], strip, atol=1e-6, rtol=0)
    assert float(share[0, 0]) < 0.1


def test_frame_axes_find_a_seen_cans_axis_and_not_a_boxs():
    """The verification's axis search, from the frame alone: a can seen from above its side
    gets its axis (within 2 degrees, and 5 mm over its length: half of Table 1's 1 cm) with
    a confidence above every axis it gives a box."""
    settings = verification_config()
    view = can_view(0.0)
    generator = torch.Generator().manual_seed(0)
    can = frame_axes(
        view.points[None], view.depth_window[None], view.intrinsics[None], settings, generator
    )
    length = torch.tensor([[-0.05, 0.05]])
    angle, distance = axis_match_errors(
        can.directions,
        can.points,
        torch.tensor([[1.0, 0.0, 0.0]]),
        torch.tensor([[0.0, 0.0, 0.6]]),
        length,
    )
    assert bool(can.mask[0, 0]) and float(angle) < 2.0 and float(distance) < 0.005
    boxes = [box_view(seed) for seed in range(3)]
    found = frame_axes(
        torch.stack([box[0] for box in boxes]),
        torch.stack([box[1] for box in boxes]),
        torch.stack([box[2] for box in boxes]),
        settings,
        generator,
    )
    assert float(found.confidence.max()) < float(can.confidence[0, 0])


def test_the_axis_search_leaves_the_planes_of_the_next_batch_as_they_are():
    """The search draws from a stream of its own: the planes of a second batch are those
    of a run without it, as they would not be if it drew from the planes' stream."""
    points, window, camera, _ = box_view(0, samples=150)
    outputs = uninformative_outputs(len(points), 0)
    config = inference_config("default")
    unsearched = replace(config, verification=replace(config.verification, axes=None))

    def second_batch(settings, own_stream: bool):
        generator = torch.Generator().manual_seed(0)
        axis_generator = torch.Generator().manual_seed(0) if own_stream else None
        for _ in range(2):
            planes, axes = detect_network(
                points[None], outputs, window[None], camera[None], settings, generator,
                axis_generator=axis_generator,
            )  # fmt: skip
        return planes, axes

    alone, no_axes = second_batch(unsearched, True)
    planes, axes = second_batch(config, True)
    assert no_axes is None and axes is not None
    torch.testing.assert_close(planes.normals, alone.normals)
    torch.testing.assert_close(planes.confidence, alone.confidence)
    shared, _ = second_batch(config, False)
    assert not torch.equal(shared.confidence, alone.confidence)


def test_the_class_prior_searches_no_axis_for_a_class_without_one():
    """``class_axis_prior``: a known class whose annotation has no axis may have none;
    class 0 (unknown) and an id past the table may. Under the class prior the search gives
    such an object no axis and leaves the others as they were."""
    table = torch.tensor([False, True, False])  # row 0 the unknown class
    prior = class_axis_prior(table, torch.tensor([0, 1, 2, 7]))
    assert prior.tolist() == [True, True, False, True]
    assert class_axis_prior(None, torch.tensor([1])) is None
    view = can_view(0.0)
    config = inference_config("default")
    outputs = uninformative_outputs(len(view.points), 0)

    def axes_of(allowed: bool, settings=config):
        return detect_network(
            view.points[None], outputs, view.depth_window[None], view.intrinsics[None],
            settings, torch.Generator().manual_seed(0),
            axis_generator=torch.Generator().manual_seed(0),
            axis_prior=torch.tensor([allowed]),
        )[1]  # fmt: skip

    allowed = axes_of(True)
    assert bool(allowed.mask[0, 0]) and float(allowed.confidence[0, 0]) > 0
    assert not bool(axes_of(False).mask.any())
    without_prior = replace(config, verification=replace(config.verification, class_prior=False))
    torch.testing.assert_close(axes_of(False, without_prior).points, allowed.points)


def test_an_axis_search_without_rotations_is_refused_naming_the_key():
    settings = {**verification_config().axes.__dict__, "rotation_steps": 1}
    with pytest.raises(ValueError, match="rotation_steps must be at least 2, got 1"):
        AxisSearchConfig(**settings)

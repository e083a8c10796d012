"""Registration of a class's model to a partial view, and the planes it poses."""

from __future__ import annotations

import math
from dataclasses import replace

import hydra
import pytest
import torch
from hydra import compose, initialize_config_dir
from scipy.spatial.transform import Rotation

from symlit.class_prior import template_candidates
from symlit.data.objects import ObjectLibrary
from symlit.detections import FusedPlanes
from symlit.geometry import (
    RegistrationConfig,
    Templates,
    axis_angle_rotations,
    distinct_plane_sets,
    fit_template,
    model_grid,
    normal_angle_deg,
    plane_consensus,
    plane_from_normal_point,
    plane_match_errors,
    point_line_distance,
    point_to_plane_step,
    score_poses,
    uniform_rotations,
    weighted_kabsch,
)
from symlit.geometry.alternatives import AlternativesConfig, turned_poses
from symlit.geometry.registration import _nearest_facing
from symlit.metrics import match_planes
from symlit.network_planes import detect_network, verify_network_planes
from symlit.paths import CONFIG_DIR
from symlit.predictors import best_pose_planes
from symlit.testing import can_view, mug_view
from symlit.verification import RANSAC, TEMPLATE, TEMPLATE_LATER
from tests.test_verification import CENTRE, SIZE, box_view, inference_config, tilted, verify


def box_template(count: int = 600, with_axis: bool = False) -> Templates:
    """The box of :func:`box_view` in its model frame: points on its faces with their
    outward normals, its three symmetry planes x = 0, y = 0, z = 0 and, ``with_axis``, its
    two-fold rotation axis along z through the centre (one row)."""
    generator = torch.Generator().manual_seed(0)
    face = torch.randint(0, 6, (count,), generator=generator)
    axis, side = face // 2, (face % 2).float() * 2 - 1
    points = (torch.rand(count, 3, generator=generator) - 0.5) * torch.tensor(SIZE).float()
    points[torch.arange(count), axis] = side * torch.tensor(SIZE).float()[axis] / 2
    normals = torch.zeros(count, 3)
    normals[torch.arange(count), axis] = side
    return Templates(
        points=points[None],
        normals=normals[None],
        plane_normals=torch.eye(3)[None],
        plane_points=torch.zeros(1, 3, 3),
        plane_mask=torch.ones(1, 3, dtype=torch.bool),
        axis_directions=torch.tensor([[0.0, 0.0, 1.0]]),
        axis_points=torch.zeros(1, 3),
        axis_mask=torch.tensor([with_axis]),
    )


def registration(**changes) -> RegistrationConfig:
    values = dict(inference_config("default").verification.templates.registration.__dict__)
    return RegistrationConfig(**{**values, **changes})


def uninformative_outputs(count: int, seed: int) -> dict[str, torch.Tensor]:
    """Network outputs that say nothing: on-plane probability 0.5 and random normals for
    ``count`` points of one object."""
    generator = torch.Generator().manual_seed(seed)
    normals = torch.randn(1, count, 3, generator=generator)
    return {
        "onplane_logits": torch.zeros(1, count),
        "normals": torch.nn.functional.normalize(normals, dim=-1),
    }


def facing_camera(points, normals):
    """Whether each oriented point (camera frame) faces a camera at the origin."""
    return (points * normals).sum(-1) < 0


def brute_force_facing_match(observed, template, rotations, translations):
    """(distance, index) of the nearest camera-facing posed model point, every pair."""
    posed = template.points[:, None] @ rotations.transpose(-1, -2) + translations[:, :, None]
    facing = facing_camera(posed, template.normals[:, None] @ rotations.transpose(-1, -2))
    pairs = torch.cdist(observed.double(), posed.double())  # (1, H, N, T)
    return pairs.masked_fill(~facing[:, :, None, :], float("inf")).min(-1)


def match_each_pose(observed, indexed, rotations, translations):
    """:func:`_nearest_facing` of each pose's own observed points (1, H, N, 3)."""
    poses = [slice(h, h + 1) for h in range(rotations.shape[1])]
    matches = [
        _nearest_facing(observed[:, h], indexed, rotations[:, pose], translations[:, pose])
        for h, pose in enumerate(poses)
    ]
    return tuple(torch.cat(parts, dim=1) for parts in zip(*matches, strict=True))


def facing_match_case():
    """A box model, five poses in front of the camera and one with the camera inside the
    box (no face looks at it), and observed points around each pose."""
    template = box_template(400)
    generator = torch.Generator().manual_seed(1)
    rotations = uniform_rotations(5, generator)[None]  # (1, 5, 3, 3)
    translations = torch.tensor([0.0, 0.0, 0.7]).expand(1, 5, 3).clone()
    translations[0, 4] = 0.0  # the camera inside the box
    observed = (torch.rand(1, 5, 64, 3, generator=generator) - 0.5) * 0.1
    return template, rotations, translations, observed + translations[:, :, None]


def test_with_every_model_point_in_each_cell_the_match_is_the_brute_force_one():
    """The grid's candidates are all the points: the matching of the ICP is exactly the
    nearest camera-facing model point (the back of the posed model left out); a pose that
    sees no facing point matches nothing within reach."""
    template, rotations, translations, observed = facing_match_case()
    indexed = template.with_grid(4, template.points.shape[1])
    distance, index = match_each_pose(observed, indexed, rotations, translations)
    best, best_index = brute_force_facing_match(observed, template, rotations, translations)
    torch.testing.assert_close(distance[0, :4].double(), best[0, :4], atol=2e-5, rtol=0)
    assert torch.equal(index[0, :4], best_index[0, :4])
    assert bool((distance[0, 4] > 100).all())


def test_the_grid_match_is_mostly_the_nearest_and_never_nearer_than_it():
    """Observed points on the camera-facing surface of the posed box (2 mm noise), with the
    default grid (8 candidates per cell): most get their true nearest facing point, the
    others a facing point less than a cell farther, never a nearer one, or (a few by the
    silhouette, where a cell's nearest points are on a face turned away) none within reach."""
    template, rotations, translations, _ = facing_match_case()
    view = box_template(2000)
    rotations, translations = rotations[:, :4], translations[:, :4]
    surface = view.points[:, None] @ rotations.transpose(-1, -2) + translations[:, :, None]
    facing = facing_camera(surface, view.normals[:, None] @ rotations.transpose(-1, -2))
    noise = 0.002 * torch.randn(1, 4, 100, 3, generator=torch.Generator().manual_seed(2))
    observed = (
        torch.stack([pose[seen][:100] for pose, seen in zip(surface[0], facing[0], strict=True)])[
            None
        ]
        + noise
    )
    config = registration()
    indexed = template.with_grid(config.grid_cells, config.grid_neighbours)
    distance, index = match_each_pose(observed, indexed, rotations, translations)
    best, best_index = brute_force_facing_match(observed, template, rotations, translations)
    distance = distance.double()
    assert bool((distance >= best - 2e-5).all())
    assert float((index == best_index).double().mean()) > 0.95
    unmatched = distance > 100
    assert float(unmatched.double().mean()) < 0.02
    assert float((distance - best)[~unmatched].max()) < float(indexed.grid.cell[0])


def test_the_model_grid_keeps_each_cells_nearest_model_points_nearest_first():
    generator = torch.Generator().manual_seed(3)
    points = torch.rand(2, 50, 3, generator=generator) * torch.tensor([0.1, 0.2, 0.05])
    grid = model_grid(points, 6, 5)
    assert grid.index.shape == (2, 6, 6, 6, 5) and (grid.cells, grid.neighbours) == (6, 5)
    # The cube holds every point, with a cell to spare on each side of the longest side.
    low, high = grid.origin, grid.origin + 6 * grid.cell[:, None]
    assert bool((points.amin(1) >= low).all() and (points.amax(1) <= high).all())
    torch.testing.assert_close(grid.cell, (points.amax(1) - points.amin(1)).amax(-1) / 4)
    steps = torch.arange(6) + 0.5
    lattice = torch.stack(torch.meshgrid(steps, steps, steps, indexing="ij"), -1).reshape(-1, 3)
    for row in range(2):
        centres = grid.origin[row] + lattice * grid.cell[row]
        distances = torch.cdist(centres.double(), points[row].double())
        expected = distances.topk(5, dim=-1, largest=False).indices
        assert torch.equal(grid.index[row].reshape(-1, 5).long(), expected)
        # Each cell's candidates by coordinate: x, y, z and the squared norm.
        kept = points[row][expected]  # (G^3, 5, 3)
        table = grid.candidates[row].reshape(-1, 4, 5)
        assert torch.equal(table[:, :3], kept.transpose(1, 2))
        torch.testing.assert_close(table[:, 3], kept.square().sum(-1))


def test_rows_picked_from_several_models_match_against_their_own_models_grid():
    """Objects of a batch pick rows of a two-model table in any order and repeated: each
    matches as its model alone does."""
    box = box_template(400)
    stretched = Templates(**{**box.state(), "points": box.points * torch.tensor([1.5, 0.5, 1.0])})
    both = Templates(
        **{
            name: torch.cat([a, b])
            for (name, a), b in zip(box.state().items(), stretched.state().values(), strict=True)
        }
    ).with_grid(12, 4)
    _, rotations, translations, observed = facing_match_case()
    observed = observed[:, 0]  # (1, 64, 3), every pose matches the same points
    picked = both.rows(torch.tensor([1, 0, 1]))
    distance, index = _nearest_facing(
        observed.expand(3, -1, -1),
        picked,
        rotations.expand(3, -1, -1, -1),
        translations.expand(3, -1, -1),
    )
    for row, model in enumerate((1, 0, 1)):
        alone = both.rows(torch.tensor([model]))
        expected = _nearest_facing(observed, alone, rotations, translations)
        assert torch.equal(distance[row], expected[0][0]) and torch.equal(
            index[row], expected[1][0]
        )
    assert not torch.equal(distance[0], distance[1])  # the two models differ


def test_templates_carry_their_grid_through_rows_and_devices_but_do_not_store_it():
    template = box_template(100)
    assert template.grid is None
    indexed = template.with_grid(8, 4)
    assert indexed.with_grid(8, 4) is indexed and indexed.with_grid(8, 5) is not indexed
    sparse = box_template(6).with_grid(8, 12)  # fewer points than asked for: all 6 kept
    assert sparse.grid.neighbours == 6 and sparse.with_grid(8, 12) is sparse
    picked = indexed.rows(torch.tensor([0, 0]))  # the rows share the tables, not copies
    assert picked.grid.index is indexed.grid.index
    assert picked.grid.candidates is indexed.grid.candidates
    assert picked.grid.table_rows.tolist() == [0, 0] and picked.grid.origin.shape == (2, 3)
    moved = indexed.to("cpu", torch.float64)
    assert moved.points.dtype == torch.float64 and moved.grid.cell.dtype == torch.float64
    assert moved.grid.candidates.dtype == torch.float64
    assert moved.plane_mask.dtype == torch.bool and moved.grid.index.dtype == torch.int32
    stored = {"points", "normals", "plane_normals", "plane_points", "plane_mask"}
    assert set(indexed.state()) == stored | {"axis_directions", "axis_points", "axis_mask"}


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_weighted_kabsch_recovers_a_rigid_motion_and_ignores_zero_weights(dtype):
    generator = torch.Generator().manual_seed(1)
    source = torch.randn(2, 50, 3, generator=generator, dtype=dtype)
    rotation = torch.from_numpy(Rotation.random(2, random_state=3).as_matrix()).to(dtype)
    translation = torch.tensor([[0.1, -0.2, 0.7], [0.0, 0.3, 1.2]], dtype=dtype)
    target = source @ rotation.transpose(-1, -2) + translation[:, None]
    weights = torch.ones(2, 50, dtype=dtype)
    target[:, :10] += 5.0  # outliers, weighted out
    weights[:, :10] = 0
    found_rotation, found_translation = weighted_kabsch(source, target, weights)
    tolerance = 1e-4 if dtype == torch.float32 else 1e-10
    assert torch.allclose(found_rotation, rotation, atol=tolerance)
    assert torch.allclose(found_translation, translation, atol=tolerance)
    assert torch.allclose(torch.det(found_rotation), torch.ones(2, dtype=dtype))


def curved_patch(count: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """Points on an ellipsoid of semi-axes 5, 4 and 3 cm with their unit normals: no rigid
    motion slides it along itself."""
    generator = torch.Generator().manual_seed(0)
    axes = torch.tensor([0.05, 0.04, 0.03], dtype=dtype)
    directions = torch.nn.functional.normalize(
        torch.randn(count, 3, generator=generator, dtype=dtype), dim=-1
    )
    return directions * axes, torch.nn.functional.normalize(directions / axes, dim=-1)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_point_to_plane_steps_recover_a_small_motion_and_ignore_zero_weights(dtype):
    """A surface moved by 3 degrees and 5 mm: one step leaves a tenth of the error or less,
    four recover the motion to a micrometre; outliers of zero weight change nothing."""
    source, normals = curved_patch(400, dtype)
    rotation = axis_angle_rotations(torch.tensor([0.03, -0.04, 0.02], dtype=dtype))
    translation = torch.tensor([0.004, -0.002, 0.003], dtype=dtype)
    target = source @ rotation.T + translation
    weights = torch.ones(400, dtype=dtype)
    target[:40] += 0.5  # outliers, weighted out
    weights[:40] = 0

    def error(points: torch.Tensor) -> float:
        return float((points - (source @ rotation.T + translation)).norm(dim=-1).max())

    moved, moved_normals = source, normals
    errors = [error(moved)]
    for _ in range(4):
        # Each step aligns the moved surface; its motions compose.
        step_rotation, step_translation = point_to_plane_step(moved, moved_normals, target, weights)
        moved = moved @ step_rotation.T + step_translation
        moved_normals = moved_normals @ step_rotation.T
        errors.append(error(moved))
    assert errors[1] < 0.1 * errors[0]
    assert errors[4] < 1e-6
    torch.testing.assert_close(torch.det(step_rotation), torch.ones((), dtype=dtype))


def test_the_point_to_plane_step_holds_still_what_the_surface_does_not_constrain():
    """A flat patch moved off its plane by 2 mm: the step brings it back along its normal
    and, damped, neither slides nor spins it within the plane (batched over two items, one
    with every weight zero, which stays put)."""
    generator = torch.Generator().manual_seed(0)
    source = torch.rand(2, 200, 3, generator=generator, dtype=torch.float64) * 0.1
    source[..., 2] = 0
    normals = torch.zeros_like(source)
    normals[..., 2] = 1
    target = source + torch.tensor([0.01, 0.0, 0.002], dtype=torch.float64)  # slid and lifted
    weights = torch.ones(2, 200, dtype=torch.float64)
    weights[1] = 0
    rotations, translations = point_to_plane_step(source, normals, target, weights)
    identity = torch.eye(3, dtype=torch.float64).expand(2, 3, 3)
    torch.testing.assert_close(rotations, identity, atol=1e-9, rtol=0)
    expected = torch.tensor([[0.0, 0.0, 0.002], [0.0, 0.0, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(translations, expected, atol=1e-8, rtol=0)  # damped: 1e-6 short


def test_uniform_rotations_are_proper_rotations_spread_over_so3():
    rotations = uniform_rotations(500, torch.Generator().manual_seed(0)).double()
    identity = torch.eye(3, dtype=torch.float64).expand(500, 3, 3)
    assert torch.allclose(rotations @ rotations.transpose(-1, -2), identity, atol=1e-5)
    assert torch.allclose(torch.det(rotations), torch.ones(500, dtype=torch.float64), atol=1e-5)
    # Uniform on SO(3): the rotated z axes cover the sphere evenly (mean near 0).
    assert float(rotations[:, :, 2].mean(0).norm()) < 0.1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_box_model_registered_to_its_partial_view_poses_its_true_planes(seed):
    points, window, camera, planes = box_view(seed, samples=150)  # a view without holes
    template = box_template(3000)  # dense: 2 mm spacing, well inside the inlier distance
    config = registration()
    starts = uniform_rotations(config.starts, torch.Generator().manual_seed(0))
    fit = fit_template(points[None], template, starts, window[None], camera[None], config)
    assert fit.rotations.shape == (1, config.poses, 3, 3)
    # The best pose explains most of the view, and the camera hardly sees through it.
    assert float(fit.inliers[0, 0]) > 0.9
    assert float(fit.violation[0, 0]) < 0.1
    posed_normals = (torch.eye(3) @ fit.rotations[0, 0].T)[None]
    posed_points = fit.translations[0, 0].expand(1, 3, 3)
    # Table 1's errors to the box's planes (through its centre): the planes come back, in
    # some order (the pose is known up to the box's own symmetries).
    angles, offsets = plane_match_errors(
        posed_normals,
        posed_points,
        planes[None, :, :3],
        torch.tensor(CENTRE).float().expand(1, 3, 3),
    )
    nearest = angles[0].argmin(dim=0)
    assert float(angles[0].min(dim=0).values.max()) < 2.0
    assert float(offsets[0, nearest, torch.arange(3)].max()) < 0.01  # Table 1 d_th


def half_box_view(seed: int, side: float):
    """Only one half of the 10 cm box of :func:`box_view` seen (the other hidden, as behind
    an occluder), its true rotation and centre, and the box's model."""
    points, window, camera, _ = box_view(seed, samples=150)
    rotation = torch.from_numpy(Rotation.random(random_state=seed).as_matrix()).float()
    centre = torch.tensor(CENTRE).float()
    observed = points[((points - centre) @ rotation)[:, 0] * side > 0][None]
    return observed, window, camera, rotation, centre, box_template(3000)


#: The retry's threshold (off by default): a pose the view contradicts more than it supports.
RETRY_BELOW = 0.0

#: The ICP's steps for point-to-point ICP (it converges slower than point-to-plane).
POINT_TO_POINT = {"icp": "point_to_point", "coarse_iterations": 5, "iterations": 25}


@pytest.mark.parametrize(("seed", "side", "steps"), [(1, 1.0, {}), (5, -1.0, POINT_TO_POINT)])
def test_a_box_half_hidden_along_its_length_is_found_by_the_shifted_retry(seed, side, steps):
    """The centroid match starts the model about 2.5 cm off along the half-seen box's
    length and ICP from the true rotation (the default's, or point-to-point) ends a
    centimetre or more off, ranked low; the retry's starts moved along the longest axis
    find the pose, and it keeps the better of the two fits."""
    observed, window, camera, rotation, centre, template = half_box_view(seed, side)
    fits = {}
    for retry_below in (None, RETRY_BELOW):
        config = registration(
            **steps,
            starts=1,
            refined_starts=1,
            poses=1,
            retry_below=retry_below,
        )
        fits[retry_below] = fit_template(
            observed, template, rotation[None], window[None], camera[None], config
        )
    first, retried = fits.values()
    weight = registration().violation_weight
    score_first = float(first.inliers[0, 0] - weight * first.violation[0, 0])
    score_retried = float(retried.inliers[0, 0] - weight * retried.violation[0, 0])
    assert score_first < RETRY_BELOW  # a poor fit: the retry runs
    assert float((first.translations[0, 0] - centre).norm()) > 0.005
    assert float((retried.translations[0, 0] - centre).norm()) < 0.002
    assert float(retried.inliers[0, 0]) > 0.9 and score_retried > score_first


def test_point_to_plane_icp_slides_a_half_hidden_box_back_where_point_to_point_sticks():
    """The second view of the test above, from the same 2.5 cm off start, with the default
    point-to-plane steps: the faces along the box's length let the model slide, its end
    face stops it at the true pose, no retry needed."""
    observed, window, camera, rotation, centre, template = half_box_view(5, -1.0)
    config = registration(starts=1, refined_starts=1, poses=1)
    assert config.icp == "point_to_plane"
    fit = fit_template(observed, template, rotation[None], window[None], camera[None], config)
    assert float((fit.translations[0, 0] - centre).norm()) < 0.002
    assert float(fit.inliers[0, 0]) > 0.9


def test_the_true_pose_outscores_the_same_box_moved_nearer_or_aside():
    """The box's true pose explains its view; moved 3 cm nearer the camera, the camera saw
    through most of it; moved 3 cm aside, it explains less of the view."""
    points, window, camera, _ = box_view(0, samples=150)
    template = box_template(3000)
    rotation = torch.from_numpy(Rotation.random(random_state=0).as_matrix()).float()
    true = torch.tensor(CENTRE).float()
    poses = torch.stack(
        [true, true * (1 - 0.03 / float(true.norm())), true + 0.03 * torch.eye(3)[0]]
    )
    inliers, violation, ranking = score_poses(
        points[None],
        template,
        rotation.expand(1, 3, 3, 3),
        poses[None],
        window[None],
        camera[None],
        registration(),
    )
    assert float(inliers[0, 0]) > 0.9 and float(violation[0, 0]) < 0.1
    assert float(violation[0, 1]) > 0.5
    assert float(inliers[0, 2]) < float(inliers[0, 0]) - 0.3
    assert int(ranking[0].argmax()) == 0
    expected = inliers - registration().violation_weight * violation
    torch.testing.assert_close(ranking, expected)


def test_a_sparsely_sampled_half_of_the_model_explains_its_view_by_its_footprint():
    """The box's model sampled ten times more sparsely on its x < 0 half: by the distance
    to the nearest model point, the sparse half explains less of its view than the dense
    half does; within each model point's footprint on its tangent plane, both explain it."""
    points, window, camera, _ = box_view(0, samples=150)
    dense = box_template(6000)
    keep = (dense.points[0, :, 0] > 0) | (torch.arange(6000) % 10 == 0)
    template = Templates(
        **{**dense.state(), "points": dense.points[:, keep], "normals": dense.normals[:, keep]}
    )
    rotation = torch.from_numpy(Rotation.random(random_state=0).as_matrix()).float()
    true = torch.tensor(CENTRE).float()
    local = (points - true) @ rotation
    shares = {}
    for footprint in (None, 8):
        for half, side in (("sparse", local[:, 0] < -0.005), ("dense", local[:, 0] > 0.005)):
            inliers, *_ = score_poses(
                points[side][None],
                template,
                rotation.expand(1, 1, 3, 3),
                true.expand(1, 1, 3),
                window[None],
                camera[None],
                registration(),
                footprint,
            )
            shares[footprint, half] = float(inliers[0, 0])
    assert shares[None, "dense"] > 0.95
    assert shares[None, "sparse"] < shares[None, "dense"] - 0.1
    assert shares[8, "dense"] > 0.95 and shares[8, "sparse"] > 0.95


@pytest.mark.parametrize("footprint", [0, 9])
def test_a_footprint_beyond_the_kept_neighbours_is_refused_naming_the_key(footprint):
    with pytest.raises(ValueError, match=rf"alternatives.footprint .* got {footprint}"):
        AlternativesConfig(turns=8, footprint=footprint)


def test_template_candidates_are_every_pose_times_every_annotated_plane():
    points, window, camera, planes = box_view(4, samples=150)
    template = box_template(3000)
    template.plane_mask[0, 2] = False  # a class with two annotated planes
    config = inference_config("default").verification.templates
    found = template_candidates(points[None], template, window[None], camera[None], config)
    poses = config.registration.poses
    assert found.planes.shape == (1, poses * 3, 4) and found.mask.shape == (1, poses * 3)
    assert found.mask[0].tolist() == [True, True, False] * poses
    assert bool((found.inliers[0, :3] == found.inliers[0, 0]).all())
    assert bool((found.violation >= 0).all())
    angles = normal_angle_deg(found.planes[0, :2, None, :3], planes[None, :, :3])
    assert float(angles.min(dim=1).values.max()) < 5.0  # the best pose's two planes are true
    assert TEMPLATE == 4
    assert not bool(found.axes.mask.any()) and float(found.axes.confidence.abs().sum()) == 0
    unknown = replace(template, axis_directions=None, axis_points=None, axis_mask=None)
    found = template_candidates(points[None], unknown, window[None], camera[None], config)
    assert found.axes is None


@pytest.mark.parametrize("seed", [0, 3])
def test_the_registered_template_poses_its_annotated_axis(seed):
    """The box's two-fold axis along its model z comes back along its camera-frame z axis
    (within 5 degrees, as its planes) through the box's centre (within Table 1's 1 cm,
    the registration's accuracy), confident by the pose's inlier and violation shares."""
    points, window, camera, planes = box_view(seed, samples=150)
    config = inference_config("default").verification.templates
    template = box_template(3000, with_axis=True)
    generator = torch.Generator().manual_seed(seed)
    found = template_candidates(
        points[None], template, window[None], camera[None], config, generator
    )
    assert found.axes.directions.shape == (1, 1, 3) and bool(found.axes.mask.all())
    direction, point = found.axes.directions[0, 0], found.axes.points[0, 0]
    assert float(normal_angle_deg(direction, planes[2, :3])) < 5.0  # the box's z axis
    centre = torch.tensor(CENTRE).float()
    assert float(point_line_distance(centre[None], point, direction)[0]) < 0.01  # d_th
    best = found.inliers[0, 0] * (1 - found.violation[0, 0])
    torch.testing.assert_close(found.axes.confidence[0, 0], best)
    assert float(best) > 0.8


def test_network_axes_come_from_the_class_template_where_the_class_is_known():
    """With templates, a known class's axis is its posed annotated axis (none for a class
    without one), whatever the votes; without templates, or with templates that do not know
    the axes, and no axis head, the axis searched in the frame (none without
    ``verification.axes``): for this box a line of little confidence."""
    points, window, camera, planes = box_view(0, samples=150)
    outputs = uninformative_outputs(len(points), 0)
    config = inference_config("default")

    def axes_of(template, settings=config):
        return detect_network(
            points[None], outputs, window[None], camera[None], settings,
            torch.Generator().manual_seed(0), templates=template,
        )[1]  # fmt: skip

    searched = axes_of(None)
    assert float(searched.confidence.max()) < 0.1
    unsearched = replace(config, verification=replace(config.verification, axes=None))
    assert axes_of(None, unsearched) is None
    with_axis = axes_of(box_template(1000, with_axis=True))
    assert bool(with_axis.mask.all())
    assert float(normal_angle_deg(with_axis.directions[0, 0], planes[2, :3])) < 5.0
    assert not bool(axes_of(box_template(1000)).mask.any())  # a class without an axis
    unknown = replace(box_template(1000), axis_directions=None, axis_points=None, axis_mask=None)
    assert float(axes_of(unknown).confidence.max()) < 0.1
    assert axes_of(unknown, unsearched) is None


def test_the_verified_defaults_registration_does_not_depend_on_the_network():
    """Given a stream of its own, the class model's registration poses the axis that
    template_candidates alone (method=registration) poses with that seed, whatever the
    network outputs: votes that say nothing, other random normals, or every point on a
    plane (the fusion then draws other numbers)."""
    points, window, camera, _ = box_view(0, samples=150)
    config = inference_config("default")
    template = box_template(1000, with_axis=True)
    alone = template_candidates(
        points[None], template, window[None], camera[None], config.verification.templates,
        torch.Generator().manual_seed(7),
    ).axes  # fmt: skip
    confident = {
        **uninformative_outputs(len(points), 2),
        "onplane_logits": torch.full((1, len(points)), 5.0),
    }
    for outputs in (
        uninformative_outputs(len(points), 0),
        uninformative_outputs(len(points), 1),
        confident,
    ):
        axes = detect_network(
            points[None], outputs, window[None], camera[None], config,
            torch.Generator().manual_seed(0), templates=template,
            registration_generator=torch.Generator().manual_seed(7),
        )[1]  # fmt: skip
        torch.testing.assert_close(axes.points, alone.points)
        torch.testing.assert_close(axes.directions, alone.directions)
        torch.testing.assert_close(axes.confidence, alone.confidence)


def test_the_class_library_builds_one_template_row_per_class(ycb_root):
    objects = ObjectLibrary(
        ycb_root / "classes.txt", ycb_root / "symmetries.txt", ycb_root / "models", 0.004
    )
    templates = objects.templates(200, 12)
    rows = objects.num_classes + 1
    assert templates.points.shape == (rows, 200, 3) and templates.plane_mask.shape[0] == rows
    assert not bool(templates.plane_mask[0].any())  # row 0: the unknown class
    assert templates.axis_mask[1:].tolist() == objects.axis_per_class()
    assert not bool(templates.axis_mask[0]) and sum(objects.axis_per_class()) == 5  # YCB's
    can = objects.axis_per_class().index(True) + 1  # 002_master_chef_can
    torch.testing.assert_close(templates.axis_directions[can].norm(), torch.tensor(1.0))
    assert templates.plane_mask.sum(1)[1:].tolist() == objects.planes_per_class()
    # Outward normals: they point away from the model's centroid on average.
    centred = templates.points - templates.points.mean(dim=1, keepdim=True)
    assert bool(((centred * templates.normals).sum(-1).mean(-1)[1:] > 0).all())
    assert torch.equal(objects.templates(200, 12).points, templates.points)  # drawn the same
    picked = templates.rows(torch.tensor([3, 0, 3]))
    assert torch.equal(picked.points[0], templates.points[3]) and picked.points.shape[0] == 3
    assert torch.equal(Templates(**templates.state()).plane_points, templates.plane_points)
    # The bounding-box diagonals of SHREC's offset rule, row 0 empty too.
    diagonals = objects.diagonals()
    assert diagonals.shape == (rows,) and float(diagonals[0]) == 0.0
    model = objects[2].points
    assert float(diagonals[2]) == pytest.approx(float((model.amax(0) - model.amin(0)).norm()))
    assert bool((diagonals[1:] > 0.05).all()) and bool((diagonals[1:] < 0.6).all())  # YCB sizes
    assert templates.colours is None  # no meshes given


def test_library_templates_carry_the_grey_levels_of_the_classes_meshes(ycb_root, tmp_path):
    """Where the library has a class's textured mesh, its template points carry the
    mesh's grey levels around them; the classes without one, and row 0, a plain 0.5."""
    (tmp_path / "005_tomato_soup_can").symlink_to(ycb_root / "meshes" / "005_tomato_soup_can")
    files = [ycb_root / name for name in ("classes.txt", "symmetries.txt", "models")]
    objects = ObjectLibrary(*files, 0.004, meshes_dir=tmp_path)
    templates = objects.templates(300, 12)
    can = objects.names.index("005_tomato_soup_can") + 1
    colours = templates.colours
    assert colours.shape == (objects.num_classes + 1, 300)
    assert bool((colours >= 0).all()) and bool((colours <= 1).all())
    assert float(colours[can].std()) > 0.1  # the printed label
    others = torch.cat([colours[:can], colours[can + 1 :]])
    assert bool((others == 0.5).all())
    picked = templates.rows(torch.tensor([can, 0]))
    assert torch.equal(picked.colours[0], colours[can])
    assert torch.equal(Templates(**templates.state()).colours, colours)  # stored with them


def matched_gt_planes(detected, planes) -> int:
    """How many of the box's GT planes some detected plane matches (1 cm, 20 degrees)."""
    angles, offsets = plane_match_errors(
        detected.normals[:, detected.mask[0]],
        detected.points[:, detected.mask[0]],
        planes[None, :, :3],
        torch.tensor(CENTRE).float().expand(1, 3, 3),
    )
    return int(((angles < 20) & (offsets < 0.01))[0].any(dim=0).sum())


@pytest.mark.parametrize("seed", [5])
def test_the_registered_template_gives_every_plane_where_the_votes_say_nothing(seed):
    """Uninformative votes (on-plane 0.5, random normals): with the class template the
    verified default finds all three planes of the box."""
    points, window, camera, planes = box_view(seed, samples=150)
    outputs = uninformative_outputs(len(points), seed)
    config = inference_config("default")
    found = {}
    for name, template in (("with", box_template(1000)), ("without", None)):
        detected, _ = detect_network(
            points[None], outputs, window[None], camera[None], config,
            torch.Generator().manual_seed(0), templates=template,
        )  # fmt: skip
        found[name] = matched_gt_planes(detected, planes)
    assert found["with"] == 3
    assert found["with"] >= found["without"]


def test_candidates_agree_with_the_posed_model_planes_within_the_thresholds():
    points, window, camera, planes = box_view(2, samples=150)
    outputs = uninformative_outputs(len(points), 2)
    config = inference_config("default")
    thresholds = config.verification.templates
    features = {}
    for name, template in (("with", box_template(1000)), ("without", None)):
        _, candidates, features[name] = verify_network_planes(
            points[None], outputs, window[None], camera[None], config,
            torch.Generator().manual_seed(0), templates=template,
        )  # fmt: skip
        if name == "with":
            scored = candidates
    assert not bool(features["without"].template_agreement.any())
    agreement, mask = features["with"].template_agreement[0], scored.mask[0]
    # The box's best pose is its true pose: every one of its planes agrees with a posed one.
    posed = mask & (features["with"].is_template[0] == 1) & (features["with"].is_refined[0] == 0)
    true_planes = plane_match_errors(
        scored.normals[:, posed], scored.points[:, posed], planes[None, :, :3],
        planes[None, :, :3] * -planes[None, :, 3:],
    )[0][0].min(1).values < 5.0  # fmt: skip
    assert bool(true_planes.any()) and bool((agreement[posed][true_planes] == 1).all())
    # Every other candidate: 1 exactly when some posed plane is within both thresholds
    # (offsets at the candidates' points, the planes' closest to the object's centroid).
    angles, offsets = plane_match_errors(
        scored.normals[:, mask], scored.points[:, mask],
        scored.normals[:, posed], scored.points[:, posed],
    )  # fmt: skip
    clear = (angles[0] < thresholds.agreement_angle - 0.5) & (
        offsets[0] < thresholds.agreement_distance - 5e-4
    )
    far = (angles[0] > thresholds.agreement_angle + 0.5) | (
        offsets[0] > thresholds.agreement_distance + 5e-4
    )
    agrees = agreement[mask] == 1
    assert bool(agrees[clear.any(1)].all()) and not bool(agrees[far.all(1)].any())
    assert bool((~agrees).any())  # some candidates disagree with the model


def test_a_module_adopts_the_class_priors_of_the_data_it_is_scored_on(ycb_root):
    """Priors from another class library (or none, in older checkpoints) are replaced by
    the data's; the data's own are kept."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config")
    module = hydra.utils.instantiate(cfg.model)
    verification = inference_config("default").verification
    objects = ObjectLibrary(
        ycb_root / "classes.txt", ycb_root / "symmetries.txt", ycb_root / "models", 0.004
    )
    assert module.adopt_classes(objects, verification)  # none held: a checkpoint before them
    assert module.class_names == objects.names
    assert module.planes_per_class == objects.planes_per_class()
    count = verification.templates.points
    assert module.class_templates.points.shape == (objects.num_classes + 1, count, 3)
    assert not module.adopt_classes(objects, verification)  # the data's own: kept
    sparser = replace(verification, templates=replace(verification.templates, points=200))
    assert module.adopt_classes(objects, sparser)  # another number of model points
    assert module.class_templates.points.shape == (objects.num_classes + 1, 200, 3)
    assert module.adopt_classes(objects, verification)
    module.class_names = ["another library's class"] * objects.num_classes
    module.planes_per_class = [3] * objects.num_classes
    assert module.adopt_classes(objects, verification)
    assert module.planes_per_class == objects.planes_per_class()
    state = {"state_dict": {}}
    module.on_save_checkpoint(state)
    restored = hydra.utils.instantiate(cfg.model)
    restored.on_load_checkpoint(state)
    assert restored.class_names == objects.names
    assert torch.equal(restored.class_templates.normals, module.class_templates.normals)
    assert restored.templates_of(torch.tensor([5]), None) is None  # no templates wanted
    mustard = restored.templates_of(torch.tensor([5]), verification)
    assert mustard.plane_mask.sum() == 2  # mustard: 2 planes
    assert mustard.grid.cells == verification.templates.registration.grid_cells
    assert not bool(restored.templates_of(torch.tensor([0, 99]), verification).plane_mask.any())
    # Reloading the templates it holds (the best checkpoint at a run's end) keeps their
    # grid; other templates replace them, grid and all.
    indexed = restored.class_templates
    restored.on_load_checkpoint(state)
    assert restored.class_templates is indexed and indexed.grid is not None
    other = {**state, "class_templates": {**state["class_templates"]}}
    other["class_templates"]["points"] = other["class_templates"]["points"] + 0.001
    restored.on_load_checkpoint(other)
    assert restored.class_templates.grid is None
    assert torch.equal(restored.class_templates.points, other["class_templates"]["points"])
    # A checkpoint written before the templates held axes: loads without axes, and the
    # data's library (which has them) replaces its templates, the same points drawn.
    for name in ("axis_directions", "axis_points", "axis_mask"):
        del state["class_templates"][name]
    older = hydra.utils.instantiate(cfg.model)
    older.on_load_checkpoint(state)
    assert older.class_templates.axis_mask is None  # unknown, not "no axes"
    assert older.adopt_classes(objects, verification)
    assert older.class_templates.axis_mask[1:].tolist() == objects.axis_per_class()
    assert torch.equal(older.class_templates.points, module.class_templates.points)


def test_only_the_best_poses_planes_lend_agreement():
    """Two poses' planes among the candidates: a candidate beside a plane of the best pose
    (TEMPLATE) agrees, one beside a plane of a later pose (TEMPLATE_LATER) does not."""
    points, window, camera, planes = box_view(1, samples=150)
    config = inference_config("default").verification
    best, later = planes[0], planes[1]
    candidates = torch.stack([best, later, tilted(best, 3.0, 0.002), tilted(later, 3.0, 0.002)])
    sources = torch.tensor([TEMPLATE, TEMPLATE_LATER, RANSAC, RANSAC])
    inliers = torch.tensor([0.9, 0.9, 0.0, 0.0])
    _, _, features = verify(
        points, window, camera, candidates, config, sources, {"template_inliers": inliers}
    )
    # The candidates as given (before the mirror-pair modes and the refined copies).
    assert features.template_agreement[0, :4].tolist() == [1.0, 0.0, 1.0, 0.0]
    assert features.is_template[0, :4].tolist() == [1.0, 1.0, 0.0, 0.0]


def test_plane_consensus_is_the_weighted_share_of_alternatives_holding_the_plane():
    plane = torch.tensor([[[1.0, 0.0, 0.0, 0.0]]])  # x = 0
    turn = math.radians(5)
    near = plane_from_normal_point(
        torch.tensor([math.cos(turn), math.sin(turn), 0.0]), torch.tensor([0.004, 0.0, 0.0])
    )  # 5 degrees and 4 mm off: the same plane within 10 degrees and 1 cm
    far = torch.tensor([0.0, 1.0, 0.0, 0.0])  # y = 0
    # Three alternatives of two planes each: (near, far), (far, far), (far, near but unreal).
    alternatives = torch.stack(
        [torch.stack([near, far]), torch.stack([far, far]), torch.stack([far, near])]
    )[None]
    real = torch.tensor([[[True, True], [True, True], [True, False]]])
    share = plane_consensus(plane, alternatives, real, torch.tensor([[1.0, 1.0, 1.0]]), 10, 0.01)
    torch.testing.assert_close(share, torch.tensor([[1 / 3]]))
    share = plane_consensus(plane, alternatives, real, torch.tensor([[3.0, 1.0, 0.0]]), 10, 0.01)
    torch.testing.assert_close(share, torch.tensor([[0.75]]))
    assert float(plane_consensus(plane, alternatives, real, torch.zeros(1, 3), 10, 0.01)) == 0
    # A sign flip of the normal and offset is the same plane.
    assert (
        float(plane_consensus(-plane, alternatives[:, :1], real[:, :1], torch.ones(1, 1), 10, 0.01))
        == 1
    )


def test_distinct_plane_sets_keep_one_alternative_per_set_of_planes_greedily():
    x0 = torch.tensor([1.0, 0.0, 0.0, 0.0])  # x = 0
    x6 = torch.tensor([1.0, 0.0, 0.0, -0.006])  # x = 6 mm: the same as x = 0 within 1 cm
    x12 = torch.tensor([1.0, 0.0, 0.0, -0.012])  # x = 12 mm: the same as x = 6 mm only
    y0 = torch.tensor([0.0, 1.0, 0.0, 0.0])
    # Sets: {x0, y0}, {y0, x0} (the same, other order), {x0} (a subset: not the same),
    # {-x0, y0} (the same up to sign), {x12, y0}.
    alternatives = torch.stack(
        [
            torch.stack([x0, y0]),
            torch.stack([y0, x0]),
            torch.stack([x0, y0]),
            torch.stack([-x0, y0]),
            torch.stack([x12, y0]),
        ]
    )[None]
    real = torch.tensor([[[True, True], [True, True], [True, False], [True, True], [True, True]]])
    priority = torch.tensor([[5.0, 4.0, 3.0, 2.0, 1.0]])
    kept = distinct_plane_sets(alternatives, real, priority, 10, 0.01)
    assert kept.tolist() == [[True, False, True, False, True]]
    # The first by priority represents its set, whatever its index.
    kept = distinct_plane_sets(alternatives, real, priority.flip(1), 10, 0.01)
    assert kept.tolist() == [[False, False, True, True, True]]
    # Greedy: x6 is the same as x0 and as x12, which are not the same; once x0 keeps its
    # place, x6 is dropped and x12 is kept.
    chain = torch.stack([x0, x6, x12])[None, :, None]
    kept = distinct_plane_sets(
        chain, torch.ones(1, 3, 1, dtype=torch.bool), priority[:, :3], 10, 0.01
    )
    assert kept.tolist() == [[True, False, True]]


def test_turned_poses_turn_about_the_models_principal_axes_through_its_posed_centroid():
    # Box points mirrored about its three planes: its principal axes are exactly x, y, z.
    half = box_template(400).points
    signs = torch.tensor([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    model = (half[:, None] * signs[:, None].float()).reshape(1, -1, 3)
    rotation = uniform_rotations(1, torch.Generator().manual_seed(3))
    translation = torch.tensor([[0.05, -0.02, 0.7]])
    turns = 4
    rotations, translations = turned_poses(rotation, translation, model, turns)
    assert rotations.shape == (1, 3 * (turns - 1), 3, 3)
    identity = torch.eye(3).expand(9, 3, 3)
    torch.testing.assert_close(
        rotations[0] @ rotations[0].transpose(-1, -2), identity, atol=1e-5, rtol=0
    )
    centroid = model[0].mean(0)
    pivot = rotation[0] @ centroid + translation[0]
    posed = model[0] @ rotations[0].transpose(-1, -2) + translations[0, :, None]
    torch.testing.assert_close(posed.mean(1), pivot.expand(9, 3), atol=1e-5, rtol=0)
    # The box's principal axes are its model axes (longest first): in the model frame
    # each turn keeps its axis and turns by 90, 180 and 270 degrees (trace 1 + 2 cos).
    in_model = rotation[0].T @ rotations[0]  # (9, 3, 3)
    for index in range(9):
        axis, step = divmod(index, turns - 1)
        kept = in_model[index] @ torch.eye(3)[axis]
        torch.testing.assert_close(kept, torch.eye(3)[axis], atol=1e-4, rtol=0)
        trace = 1 + 2 * math.cos(math.pi / 2 * (step + 1))
        assert abs(float(in_model[index].trace()) - trace) < 1e-3


@pytest.mark.parametrize("elevation", [0.0, 10.0, 20.0])
def test_a_mug_whose_handle_is_hidden_gives_no_confident_wrong_plane(elevation):
    """Seen from the front with its handle straight behind its body, a mug's visible part
    is a surface of revolution: the poses that turn the handle within the hidden space
    explain the view as well, so the detector finds the true plane first or says it is
    unsure (every plane's confidence below 0.5), for the verified default (votes that say
    nothing) and ``method=registration`` alike."""
    for planes in mug_planes(mug_view(0.0, elevation)):
        right = mug_plane_right(planes, mug_view(0.0, elevation))
        assert right[0] or float(planes.confidence[planes.mask].max()) < 0.5


@pytest.mark.parametrize("elevation", [0.0, 10.0, 20.0])
def test_a_mug_whose_handle_is_in_view_gives_its_true_plane_confidently(elevation):
    view = mug_view(90.0, elevation)  # the handle seen from the side
    for planes in mug_planes(view):
        assert mug_plane_right(planes, view)[0]
        assert float(planes.confidence[0, 0]) > 0.5


@pytest.mark.parametrize("elevation", [20.0, 30.0, 45.0])
def test_a_can_turned_end_over_end_leaves_an_off_middle_mid_plane_undecided(elevation):
    """A can's annotated mid-plane 12 mm beside its middle: the can turned end over end
    fits the view as well and poses the plane 24 mm away, so the view cannot decide it
    (consensus at most 0.5, however many poses of either end the registration found); on
    the middle, both ends pose the same plane (consensus 1)."""
    config = inference_config("default").verification.templates
    for offset, lowest, highest in [(0.012, 0.0, 0.5), (0.0, 0.99, 1.0)]:
        view = can_view(offset, elevation)
        chosen = torch.randperm(len(view.points), generator=torch.Generator().manual_seed(0))
        found = template_candidates(
            view.points[chosen[:1000]][None], view.template, view.depth_window[None],
            view.intrinsics[None], config, torch.Generator().manual_seed(0),
        )  # fmt: skip
        assert lowest <= float(found.consensus[0, 0]) <= highest + 1e-6, (offset, elevation)


def mug_planes(view) -> list:
    """The verified default's planes (uninformative votes, the mug's model known, one
    plane) and ``method=registration``'s, best first, of 1000 points of the view."""
    chosen = torch.randperm(len(view.points), generator=torch.Generator().manual_seed(0))
    points = view.points[chosen[:1000]][None]
    scene = (view.depth_window[None], view.intrinsics[None])
    config = inference_config("default")
    verified, _ = detect_network(
        points, uninformative_outputs(1000, 0), *scene, config, torch.Generator().manual_seed(0),
        plane_limits=torch.tensor([1]), templates=view.template,
    )  # fmt: skip
    found = template_candidates(
        points, view.template, *scene, config.verification.templates,
        torch.Generator().manual_seed(0),
    )  # fmt: skip
    registered = best_pose_planes(points, found)  # the mug's one annotated plane
    assert registered.mask.shape[1] == 1
    return [verified, registered]


def mug_plane_right(planes: FusedPlanes, view) -> torch.Tensor:
    """(P,) whether each plane matches the mug's by Table 1's rule (20 degrees, 1 cm)."""
    normal, offset = view.plane[:3], view.plane[3]
    centre = view.points.mean(0)
    gt_point = centre - (normal @ centre + offset) * normal
    _, matched = match_planes(
        planes.normals, planes.points, planes.mask, normal[None, None], gt_point[None, None],
        torch.ones(1, 1, dtype=torch.bool), 20.0, torch.tensor([0.01]),
    )  # fmt: skip
    return matched[0, :, 0]

"""Geometry against closed-form cases."""

from __future__ import annotations

import math

import pytest
import torch
from scipy.spatial.transform import Rotation

from symlit.geometry import (
    axis_angle_rotations,
    backproject,
    convex_hull_perimeter,
    knn_indices,
    nearest_neighbours,
    normal_angle_deg,
    occlusion_degree,
    plane_circumference,
    plane_from_normal_point,
    plane_match_errors,
    plane_normal_point,
    pose_planes,
    project,
    reflect_normals,
    reflect_points,
    rotate_by_each,
    select_planes,
    signed_distance,
    smallest_eigenvectors,
    snapped_planes,
    surface_directions,
    transform_points,
    visible_circumference,
    visible_points,
    with_perpendicular,
)


def random_rotation(generator: torch.Generator) -> torch.Tensor:
    q, r = torch.linalg.qr(torch.randn(3, 3, generator=generator, dtype=torch.float64))
    q = q * torch.sign(torch.diagonal(r))
    return q if torch.det(q) > 0 else -q


def box_surface(size: tuple[float, float, float], step: float) -> torch.Tensor:
    """Points on the surface of an axis-aligned box centred at the origin."""
    half = torch.tensor(size, dtype=torch.float64) / 2
    faces = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        u = torch.arange(-half[others[0]], half[others[0]] + 1e-9, step, dtype=torch.float64)
        v = torch.arange(-half[others[1]], half[others[1]] + 1e-9, step, dtype=torch.float64)
        grid_u, grid_v = torch.meshgrid(u, v, indexing="ij")
        for sign in (-1.0, 1.0):
            face = torch.zeros(grid_u.numel(), 3, dtype=torch.float64)
            face[:, others[0]] = grid_u.reshape(-1)
            face[:, others[1]] = grid_v.reshape(-1)
            face[:, axis] = sign * half[axis]
            faces.append(face)
    return torch.cat(faces)


def test_plane_from_normal_point_normalises_and_offsets():
    plane = plane_from_normal_point(torch.tensor([0.0, 0.0, 2.0]), torch.tensor([1.0, 2.0, 3.0]))
    torch.testing.assert_close(plane, torch.tensor([0.0, 0.0, 1.0, -3.0]))
    normal, point = plane_normal_point(plane)
    torch.testing.assert_close(point, torch.tensor([0.0, 0.0, 3.0]))
    torch.testing.assert_close(normal, torch.tensor([0.0, 0.0, 1.0]))


def test_plane_from_normal_point_broadcasts_batches():
    normals = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    planes = plane_from_normal_point(normals, torch.tensor([0.5, 0.25, 0.0]))
    torch.testing.assert_close(planes[:, 3], torch.tensor([-0.5, -0.25]))


def test_signed_distance_closed_form():
    plane = plane_from_normal_point(torch.tensor([1.0, 1.0, 0.0]), torch.tensor([1.0, 0.0, 0.0]))
    points = torch.tensor([[1.0, 0.0, 5.0], [2.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    expected = torch.tensor([0.0, 2.0 / math.sqrt(2.0), -1.0 / math.sqrt(2.0)])
    torch.testing.assert_close(signed_distance(points, plane), expected)


def test_reflect_points_mirrors_and_is_an_involution():
    plane = plane_from_normal_point(torch.tensor([1.0, 0.0, 0.0]), torch.tensor([0.5, 0.0, 0.0]))
    points = torch.tensor([[0.0, 1.0, 2.0], [0.5, -1.0, 3.0]])
    mirrored = reflect_points(points, plane)
    torch.testing.assert_close(mirrored, torch.tensor([[1.0, 1.0, 2.0], [0.5, -1.0, 3.0]]))
    generator = torch.Generator().manual_seed(0)
    cloud = torch.randn(4, 50, 3, generator=generator)
    planes = plane_from_normal_point(
        torch.randn(4, 3, generator=generator), torch.randn(4, 3, generator=generator)
    )
    torch.testing.assert_close(reflect_points(reflect_points(cloud, planes), planes), cloud)
    # Reflection keeps distances to the plane's points and flips the signed distance.
    torch.testing.assert_close(
        signed_distance(reflect_points(cloud, planes), planes), -signed_distance(cloud, planes)
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_all_pairs_of_points_and_planes_equal_one_plane_at_a_time(dtype):
    generator = torch.Generator().manual_seed(3)
    points = torch.randn(2, 1, 40, 3, generator=generator, dtype=dtype)  # shared by 5 planes
    planes = plane_from_normal_point(
        torch.randn(2, 5, 3, generator=generator, dtype=dtype),
        torch.randn(2, 5, 3, generator=generator, dtype=dtype),
    )
    distance, mirrored = signed_distance(points, planes), reflect_points(points, planes)
    turned = reflect_normals(points, planes)
    assert distance.shape == (2, 5, 40) and mirrored.shape == turned.shape == (2, 5, 40, 3)
    for b in range(2):
        for h in range(5):
            plane = planes[b, h]
            expected = points[b, 0] @ plane[:3] + plane[3]
            torch.testing.assert_close(distance[b, h], expected)
            expected_mirror = points[b, 0] - 2 * expected[:, None] * plane[:3]
            torch.testing.assert_close(mirrored[b, h], expected_mirror)
            along = points[b, 0] @ plane[:3]
            torch.testing.assert_close(turned[b, h], points[b, 0] - 2 * along[:, None] * plane[:3])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_axis_angle_rotations_match_scipy_and_give_the_identity_for_zero(dtype):
    vectors = torch.tensor([[0.0, 0.0, 0.0], [0.3, -1.2, 0.5], [0.0, 0.0, 3.0]], dtype=dtype)
    expected = torch.from_numpy(Rotation.from_rotvec(vectors.double().numpy()).as_matrix())
    tolerance = 1e-6 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(
        axis_angle_rotations(vectors), expected.to(dtype), atol=tolerance, rtol=0
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_smallest_eigenvectors_in_closed_form(dtype):
    generator = torch.Generator().manual_seed(4)
    rotations = torch.stack([random_rotation(generator) for _ in range(20)]).to(dtype)
    spectra = torch.tensor([3.0, 2.0, 1e-3], dtype=dtype).expand(20, 3).clone()
    spectra[10:] = torch.tensor([1.0, 1e-2, 1e-5], dtype=dtype)  # thin and flat
    matrices = rotations @ torch.diag_embed(spectra) @ rotations.transpose(-1, -2)
    vectors = smallest_eigenvectors(matrices)
    cosine = (vectors * rotations[..., 2]).sum(-1).abs()
    torch.testing.assert_close(cosine, torch.ones_like(cosine))
    # Scatter matrices of noisy patches, against LAPACK in float64.
    patches = torch.randn(500, 13, 3, generator=generator, dtype=torch.float64)
    patches = patches * torch.tensor([1.0, 0.5, 0.02], dtype=torch.float64)
    centred = patches - patches.mean(1, keepdim=True)
    scatter = centred.transpose(1, 2) @ centred
    expected = torch.linalg.eigh(scatter).eigenvectors[..., 0]
    found = smallest_eigenvectors(scatter.to(dtype)).double()
    angles = torch.rad2deg(torch.arccos((found * expected).sum(-1).abs().clamp(max=1)))
    assert float(angles.max()) < 0.1  # degrees
    # A double smallest eigenvalue (points on a line; identical points): any unit vector
    # of that eigenspace.
    line = torch.tensor([1.0, 2.0, 2.0], dtype=dtype) / 3
    degenerate = torch.stack([line[:, None] * line[None], torch.zeros(3, 3, dtype=dtype)])
    vectors = smallest_eigenvectors(degenerate)
    torch.testing.assert_close(vectors.norm(dim=-1), torch.ones(2, dtype=dtype))
    assert float((vectors[0] @ line).abs()) < 1e-5


def test_normal_angle_is_sign_invariant():
    a = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    b = torch.tensor([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, -1.0, 0.0], [0.0, 0.0, -0.5]])
    torch.testing.assert_close(normal_angle_deg(a, b), torch.tensor([0.0, 90.0, 45.0, 0.0]))


def test_small_normal_angles_keep_float32_precision():
    """0.01 to 0.5 degrees in float32, exact to 1e-5 degrees (an arc cosine of the cosine
    resolves them only to about 1e-3), and a normal's length does not matter."""
    degrees = torch.tensor([0.01, 0.05, 0.137, 0.5])
    radians = torch.deg2rad(degrees)
    turned = torch.stack([torch.cos(radians), torch.sin(radians), torch.zeros(4)], -1)
    measured = normal_angle_deg(torch.tensor([[2.0, 0.0, 0.0]]), -0.3 * turned)
    torch.testing.assert_close(measured, degrees, atol=1e-5, rtol=0)


def test_pose_planes_maps_plane_points_with_the_pose():
    generator = torch.Generator().manual_seed(1)
    rotation = random_rotation(generator)
    translation = torch.tensor([0.1, -0.2, 0.9], dtype=torch.float64)
    normal = torch.tensor([[0.0, 0.6, 0.8]], dtype=torch.float64)
    center = torch.tensor([[0.01, 0.02, 0.03]], dtype=torch.float64)
    # Points on the model-frame plane stay on the posed plane, points off it keep distance.
    on_plane = center + torch.tensor([[0.0, 0.8, -0.6], [1.0, 0.0, 0.0]], dtype=torch.float64)
    off_plane = center + 0.05 * normal
    posed_normal, posed_point = pose_planes(normal, center, rotation, translation)
    posed_plane = plane_from_normal_point(posed_normal[0], posed_point[0])
    moved = transform_points(torch.cat([on_plane, off_plane]), rotation, translation)
    torch.testing.assert_close(
        signed_distance(moved, posed_plane), torch.tensor([0.0, 0.0, 0.05], dtype=torch.float64)
    )
    torch.testing.assert_close(posed_point[0], rotation @ center[0] + translation)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rotate_by_each_applies_every_rotation_of_an_item_to_its_points(dtype):
    # A quarter turn about z maps x to y; the identity leaves the points alone.
    quarter = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=dtype)
    rotations = torch.stack([torch.eye(3, dtype=dtype), quarter])[None]  # (1, 2, 3, 3)
    points = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 2.0, 3.0]]], dtype=dtype)  # (1, 2, 3)
    expected = torch.tensor(
        [[[[1.0, 0.0, 0.0], [0.0, 2.0, 3.0]], [[0.0, 1.0, 0.0], [-2.0, 0.0, 3.0]]]], dtype=dtype
    )
    torch.testing.assert_close(rotate_by_each(points, rotations), expected)
    # Random items and rotations: the batched 3 x 3 products.
    generator = torch.Generator().manual_seed(5)
    rotations = torch.stack([random_rotation(generator) for _ in range(12)]).to(dtype)
    rotations = rotations.reshape(3, 4, 3, 3)
    points = torch.randn(3, 7, 3, generator=generator, dtype=torch.float64).to(dtype)
    torch.testing.assert_close(
        rotate_by_each(points, rotations), points[:, None] @ rotations.transpose(-1, -2)
    )


def test_backproject_inverts_project():
    intrinsics = torch.tensor([[1066.8, 0.0, 313.0], [0.0, 1067.5, 241.3], [0.0, 0.0, 1.0]])
    points = torch.tensor([[0.1, -0.05, 0.8], [-0.2, 0.1, 1.2]])
    pixels = project(points, intrinsics)
    restored = backproject(pixels[:, 0], pixels[:, 1], points[:, 2], intrinsics)
    torch.testing.assert_close(restored, points)
    # The principal point lies on the optical axis.
    centre = backproject(
        torch.tensor([313.0]), torch.tensor([241.3]), torch.tensor([2.0]), intrinsics
    )
    torch.testing.assert_close(centre, torch.tensor([[0.0, 0.0, 2.0]]))


def test_convex_hull_perimeter_of_square_and_circle():
    normal = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    square = torch.tensor(
        [[0, 0, 0], [0.2, 0, 0], [0.2, 0.2, 0], [0, 0.2, 0], [0.1, 0.1, 0]], dtype=torch.float64
    )
    mask = torch.ones(5, dtype=torch.bool)
    torch.testing.assert_close(
        convex_hull_perimeter(square, normal, mask),
        torch.tensor(0.8, dtype=torch.float64),
        rtol=2e-6,
        atol=0,
    )
    angles = torch.linspace(0, 2 * math.pi, 4001, dtype=torch.float64)[:-1]
    circle = torch.stack([0.05 * angles.cos(), 0.05 * angles.sin(), torch.zeros_like(angles)], 1)
    perimeter = convex_hull_perimeter(circle, normal, torch.ones(4000, dtype=torch.bool))
    assert abs(float(perimeter) - 2 * math.pi * 0.05) < 1e-5
    # Masked-out points do not count; fewer than two points give zero.
    far = torch.cat([square, torch.tensor([[5.0, 5.0, 0.0]], dtype=torch.float64)])
    keep = torch.tensor([True] * 5 + [False])
    torch.testing.assert_close(
        convex_hull_perimeter(far, normal, keep),
        torch.tensor(0.8, dtype=torch.float64),
        rtol=2e-6,
        atol=0,
    )
    assert float(convex_hull_perimeter(far, normal, torch.zeros(6, dtype=torch.bool))) == 0.0


def test_plane_circumference_of_a_box_is_its_cross_section_perimeter():
    size = (0.2, 0.1, 0.06)
    surface = box_surface(size, step=0.002)
    normals = torch.eye(3, dtype=torch.float64)
    planes = plane_from_normal_point(normals, torch.zeros(3, 3, dtype=torch.float64))
    circumference = plane_circumference(surface.expand(3, -1, -1), planes, band=0.004)
    expected = torch.tensor(
        [2 * (size[1] + size[2]), 2 * (size[0] + size[2]), 2 * (size[0] + size[1])],
        dtype=torch.float64,
    )
    torch.testing.assert_close(circumference, expected, atol=1e-4, rtol=0)


def test_occlusion_degree_of_a_constructed_frame():
    """A 10 x 10 grid of model points facing the camera at 1 m, one per pixel.

    The label covers the left 6 columns of the grid (60 points); the measured depth there
    agrees for the top 5 rows only (30 points) and is 5 cm in front for the rest (an
    occluder of the same class would be labelled, but its depth would not match).
    Hand value: 1 - 30 / 100 = 0.7.
    """
    focal, size = 100.0, 10
    intrinsics = torch.tensor([[focal, 0.0, 0.0], [0.0, focal, 0.0], [0.0, 0.0, 1.0]])
    rows, cols = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    points = backproject(
        cols.reshape(-1).float(), rows.reshape(-1).float(), torch.ones(size * size), intrinsics
    )
    label = torch.zeros(size, size, dtype=torch.uint8)
    label[:, :6] = 7
    depth = torch.full((size, size), 1.0)
    depth[5:, :] = 0.95
    visible = visible_points(points[None], label, depth, torch.tensor([7]), intrinsics, 0.01)
    assert int(visible.sum()) == 30
    torch.testing.assert_close(occlusion_degree(visible), torch.tensor([0.7]))
    # Points outside the image or behind the camera are never visible.
    outside = torch.tensor([[[-0.5, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    assert not visible_points(outside, label, depth, torch.tensor([7]), intrinsics, 0.01).any()


def test_visible_circumference_scales_by_visible_share():
    near = torch.tensor([[True, True, True, True, False]])
    seen = torch.tensor([[True, False, True, False, True]])
    torch.testing.assert_close(
        visible_circumference(torch.tensor([0.4]), near, seen), torch.tensor([0.2])
    )
    no_cut = visible_circumference(torch.tensor([0.0]), torch.zeros(1, 5, dtype=torch.bool), seen)
    torch.testing.assert_close(no_cut, torch.tensor([0.0]))


def test_shape_guards_name_the_argument():
    with pytest.raises(ValueError, match="normals"):
        plane_from_normal_point(torch.zeros(2), torch.zeros(3))
    with pytest.raises(ValueError, match="intrinsics"):
        project(torch.zeros(4, 3), torch.eye(4))


def test_knn_indices_match_the_dense_distances():
    generator = torch.Generator().manual_seed(0)
    points = torch.randn(3, 300, 3, generator=generator) * torch.tensor([0.05, 0.02, 0.01])
    index = knn_indices(points, 8)
    assert index.shape == (3, 300, 8) and index.dtype == torch.int64
    distances = torch.cdist(points, points)
    expected = distances.topk(9, largest=False).values[..., 1:]  # without the point itself
    found = distances.gather(2, index)
    assert torch.allclose(found, expected, atol=1e-7)
    assert not (index == torch.arange(300)[None, :, None]).any()
    with pytest.raises(ValueError, match="k must lie"):
        knn_indices(points[:, :8], 8)


def test_select_planes_keeps_perpendicular_distinct_planes_best_first():
    angle = math.radians(2.0)
    planes = torch.tensor(
        [
            [1.0, 0.0, 0.0, 0.0],  # x, the most confident
            [math.cos(angle), math.sin(angle), 0.0, 0.001],  # a near-duplicate of x
            [math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0],  # oblique to x
            [0.0, 1.0, 0.0, 0.0],  # y
            [0.0, 0.0, 1.0, 0.0],  # z, not a candidate in the second object
        ],
        dtype=torch.float64,
    )[None].repeat(2, 1, 1)
    confidence = torch.tensor([0.9, 0.8, 0.7, 0.6, 0.5], dtype=torch.float64).repeat(2, 1)
    candidates = torch.ones(2, 5, dtype=torch.bool)
    candidates[1, 4] = False
    picks, kept = select_planes(planes, confidence, candidates, 4, 10.0, 0.01, 10.0)
    assert picks[0, :3].tolist() == [0, 3, 4] and kept[0].tolist() == [True, True, True, False]
    assert picks[1, :2].tolist() == [0, 3] and kept[1].tolist() == [True, True, False, False]
    limits = torch.tensor([1, 3])
    limited = select_planes(planes, confidence, candidates, 4, 10.0, 0.01, 10.0, limits)
    assert limited[1].tolist() == [[True, False, False, False], [True, True, False, False]]
    # 90 degrees of tolerance keeps the oblique plane; the near-duplicate stays out.
    picks, kept = select_planes(planes, confidence, candidates, 4, 10.0, 0.01, 90.0)
    assert picks[0].tolist() == [0, 2, 3, 4] and bool(kept[0].all())


def test_nearest_neighbours_match_the_dense_distances_batched():
    generator = torch.Generator().manual_seed(3)
    points = torch.rand(3, 200, 3, generator=generator, dtype=torch.float64) * 0.1
    queries = torch.rand(3, 500, 3, generator=generator, dtype=torch.float64) * 0.12 - 0.01
    valid = torch.rand(3, 500, generator=generator) < 0.7
    distance, index = nearest_neighbours(queries, points, 0.01, valid)
    dense, dense_index = torch.cdist(queries, points).min(dim=-1)
    expected = valid & (dense <= 0.01)
    assert torch.equal(torch.isfinite(distance), expected)
    assert torch.allclose(distance[expected], dense[expected])
    assert torch.equal(index[expected], dense_index[expected])
    assert int(expected.sum()) > 100


def test_plane_match_errors_of_a_tilted_and_shifted_plane():
    """GT plane x = 0 through the origin; a prediction tilted 30 deg about z (normal given
    negated: the angle is sign-free) through (0.02, 0.5, 0): 30 deg and 2 cm off."""
    tilt = math.radians(30)
    pred_normals = torch.tensor([[[-math.cos(tilt), -math.sin(tilt), 0.0]]], dtype=torch.float64)
    pred_points = torch.tensor([[[0.02, 0.5, 0.0]]], dtype=torch.float64)
    gt_normals = torch.tensor([[[1.0, 0, 0], [0, 0, 1.0]]], dtype=torch.float64)
    gt_points = torch.zeros(1, 2, 3, dtype=torch.float64)
    angles, offsets = plane_match_errors(pred_normals, pred_points, gt_normals, gt_points)
    assert angles.shape == offsets.shape == (1, 1, 2)
    torch.testing.assert_close(angles[0, 0], torch.tensor([30.0, 90.0], dtype=torch.float64))
    torch.testing.assert_close(offsets[0, 0], torch.tensor([0.02, 0.0], dtype=torch.float64))


def test_surface_directions_are_a_seen_boxs_face_normals_most_common_first():
    """Three faces of a rotated box seen by 300, 200 and 100 points, their normals tilted
    by about 3 degrees and signed at random: the modes are the face normals, in that order."""
    generator = torch.Generator().manual_seed(0)
    rotation = random_rotation(generator).float()
    faces = rotation.T  # row k: face k's normal
    counts = (300, 200, 100)
    normals = torch.cat([faces[k].expand(count, 3) for k, count in enumerate(counts)])
    normals = torch.nn.functional.normalize(
        normals + 0.05 * torch.randn(normals.shape, generator=generator), dim=-1
    )
    signs = torch.randint(0, 2, (len(normals), 1), generator=generator) * 2 - 1
    directions, found = surface_directions((normals * signs)[None], 3, 10.0)
    assert found.all()
    for k in range(3):
        assert float(normal_angle_deg(directions[0, k], faces[k])) < 1.0


def test_snapped_planes_turn_onto_the_nearest_direction_about_their_nearest_point():
    """A plane 15 degrees off the x axis is turned onto it through the point of the plane
    nearest the origin; one 40 degrees from every direction stays as it was."""
    turn = math.radians(15.0)
    near = plane_from_normal_point(
        torch.tensor([math.cos(turn), math.sin(turn), 0.0]), torch.tensor([0.02, 0.0, 0.0])
    )
    far = plane_from_normal_point(
        torch.nn.functional.normalize(torch.tensor([1.0, 1.0, 1.0]), dim=0), torch.zeros(3)
    )
    planes = torch.stack([near, far])[None]
    directions = torch.eye(3)[None, :2]  # x and y
    every = torch.ones(1, 2, dtype=torch.bool)
    turned, kept = snapped_planes(planes, every, directions, every, 25.0)
    assert kept.tolist() == [[True, False]]
    _, point = plane_normal_point(near[None])
    assert float(normal_angle_deg(turned[0, 0, :3], torch.tensor([1.0, 0.0, 0.0]))) < 1e-4
    assert float(signed_distance(point, turned[0, :1]).abs()) < 1e-6  # through its point
    torch.testing.assert_close(turned[0, 1], far)


def test_with_perpendicular_adds_the_direction_across_the_first_two():
    """Two of a rotated box's face normals give its third; parallel or missing ones none."""
    rotation = random_rotation(torch.Generator().manual_seed(3)).float()
    faces = rotation.T
    directions = torch.stack([faces[:2], torch.stack([faces[0], faces[0]])])  # (2, 2, 3)
    found = torch.tensor([[True, True], [True, True]])
    out, out_found = with_perpendicular(directions, found)
    assert out.shape == (2, 3, 3) and out_found[:, :2].all()
    assert float(normal_angle_deg(out[0, 2], faces[2])) < 1e-3
    assert out_found[:, 2].tolist() == [True, False]
    _, missing = with_perpendicular(directions[:1], torch.tensor([[True, False]]))
    assert not missing[0, 2]

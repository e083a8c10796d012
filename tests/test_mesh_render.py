"""The textured-mesh renderer on closed-form scenes, and the twins of real frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from symlit.data import read_frame
from symlit.data.meshes import TexturedMesh, read_textured_mesh
from symlit.errors import DatasetError, instantiate
from symlit.geometry import axis_angle_rotations
from symlit.paths import CONFIG_DIR
from symlit.synth import generate_dataset
from symlit.synth.mesh_frame import RenderMesh, TexturedPlane, posed_scene, render_meshes
from symlit.synth.raycast import TriangleScene, pixel_rays
from symlit.synth.shading import Light
from symlit.synth.shapes import stable_rest_axes
from symlit.synth.twin import fit_support_plane, render_twins

INTRINSICS = np.array([[520.0, 0.0, 161.3], [0.0, 515.0, 118.7], [0.0, 0.0, 1.0]])


def composed(config_name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


def test_ray_cast_depth_is_the_analytic_ray_triangle_depth():
    """Two slanted triangles, one partly in front of the other: every pixel's depth is
    where its ray meets the nearer triangle's plane (to 0.1 mm), and the mesh index says
    which."""
    far = np.array([[-0.6, -0.5, 1.3], [0.7, -0.4, 1.0], [0.0, 0.6, 1.6]])
    near = np.array([[-0.2, -0.2, 0.7], [0.25, -0.1, 0.8], [0.0, 0.3, 0.75]])
    face = np.array([[0, 1, 2]])
    scene = TriangleScene([(far, face), (near, face)])
    hits = scene.cast_pixels(INTRINSICS, 240, 320)
    rays = pixel_rays(INTRINSICS, 240, 320)

    def plane_depth(corners: np.ndarray) -> np.ndarray:
        normal = np.cross(corners[1] - corners[0], corners[2] - corners[0])
        return (corners[0] @ normal) / (rays @ normal)  # ray (x, y, 1) times t: z = t

    def inside(corners: np.ndarray) -> np.ndarray:
        t = plane_depth(corners)[..., None]
        point = rays * t
        signs = [
            np.cross(corners[(k + 1) % 3] - corners[k], point - corners[k])
            @ np.cross(corners[1] - corners[0], corners[2] - corners[0])
            for k in range(3)
        ]
        return (signs[0] > 0) & (signs[1] > 0) & (signs[2] > 0)

    in_near, in_far = inside(near), inside(far)
    expected = np.where(in_near, plane_depth(near), np.where(in_far, plane_depth(far), np.inf))
    # Pixels within round-off of an edge may go either way: compare the others.
    settled = in_near | in_far | (hits.mesh < 0)
    assert (in_near & (hits.mesh == 1)).sum() > 2000 and (in_far & (hits.mesh == 0)).sum() > 5000
    assert np.array_equal(np.isfinite(hits.depth[settled]), np.isfinite(expected[settled]))
    both = np.isfinite(expected) & np.isfinite(hits.depth)
    assert np.abs(hits.depth[both] - expected[both]).max() < 1e-4
    assert np.array_equal(hits.mesh[in_near], np.ones(in_near.sum()))


def test_posed_instances_cast_as_the_stacked_posed_triangles():
    """Meshes cast in their own frames and placed by poses (no rebuild per pose) give the
    depth, mesh and face of one scene of the posed triangles, and the same shadows."""
    rng = np.random.default_rng(3)
    meshes, poses = [], []
    for number in range(3):
        vertices = rng.normal(0.0, 0.05, (60, 3))
        faces = rng.integers(0, 60, (80, 3))
        meshes.append(RenderMesh.prepare(TexturedMesh(vertices, faces, None, None)))
        turn = axis_angle_rotations(torch.from_numpy(rng.normal(size=(1, 3)))).numpy()[0]
        poses.append(np.concatenate([turn, [[0.04 * number - 0.04], [0.0], [0.5]]], 1))
    poses = np.array(poses)
    posed = [
        (m.mesh.vertices @ p[:, :3].T + p[:, 3], m.mesh.faces)
        for m, p in zip(meshes, poses, strict=True)
    ]
    stacked = TriangleScene(posed)
    expected = stacked.cast_pixels(INTRINSICS, 240, 320)
    hits = posed_scene(meshes, poses).cast_pixels(INTRINSICS, 240, 320)
    assert (expected.mesh >= 0).sum() > 2000
    assert np.array_equal(hits.mesh, expected.mesh) and np.array_equal(hits.face, expected.face)
    seen = expected.mesh >= 0
    assert np.abs(hits.depth[seen] - expected.depth[seen]).max() < 1e-5
    # Shadows towards a light: from points on a wall behind the objects.
    light = np.array([0.3, -0.4, -0.85]) / np.linalg.norm([0.3, -0.4, -0.85])
    wall = np.stack(np.meshgrid(np.linspace(-0.3, 0.3, 60), np.linspace(-0.3, 0.3, 60)), -1)
    wall = np.concatenate([wall.reshape(-1, 2), np.full((3600, 1), 0.7)], 1)
    shadowed = stacked.occluded(wall, np.broadcast_to(light, wall.shape))
    assert 50 < shadowed.sum() < 3000
    scene = posed_scene(meshes, poses)
    assert np.array_equal(scene.occluded_towards(wall, light), shadowed)
    to_point = np.array([0.1, 0.0, 0.0]) - wall
    length = np.linalg.norm(to_point, axis=1)
    assert np.array_equal(
        scene.occluded_within(wall, to_point / length[:, None], length),
        stacked.occluded_within(wall, to_point / length[:, None], length),
    )


def test_a_textured_plane_meets_rays_where_its_triangles_do():
    """The rectangle's closed-form ray intersection equals the cast of its two triangles."""
    u_axis = np.array([1.0, 0.2, 0.1]) / np.linalg.norm([1.0, 0.2, 0.1])
    v_axis = np.cross([0.1, -0.5, -1.0], u_axis)
    v_axis /= np.linalg.norm(v_axis)
    plane = TexturedPlane(np.array([0.05, 0.1, 1.2]), u_axis, v_axis, 0.3, None, 1.0)
    h = plane.half_size
    corners = np.array(
        [
            plane.origin + a * h * u_axis + b * h * v_axis
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
    )
    expected = TriangleScene([(corners, np.array([[0, 1, 2], [0, 2, 3]]))])
    expected = expected.cast_pixels(INTRINSICS, 240, 320).depth
    depth = plane.intersect(np.zeros(3), pixel_rays(INTRINSICS, 240, 320).reshape(-1, 3))
    depth = depth.reshape(240, 320)
    seen = np.isfinite(expected)
    assert 5000 < seen.sum() < 240 * 320
    # Rays within round-off of the rectangle's edge may go either way.
    assert (np.isfinite(depth) != seen).sum() < 40
    both = seen & np.isfinite(depth)
    assert np.abs(depth[both] - expected[both]).max() < 1e-5
    # Beyond a ray's distance, or behind its origin, it is not met.
    assert not np.isfinite(plane.intersect(np.zeros(3), np.array([[0.04, 0.08, 1.0]]), 0.5)).any()
    assert not np.isfinite(plane.intersect(np.zeros(3), np.array([[-0.04, -0.08, -1.0]]))).any()


def test_flat_light_colour_is_the_texture_at_the_interpolated_uv():
    """Under flat light (ambient 1) a pixel's colour is the texture, bilinearly sampled,
    at the UV interpolated from the triangle's corners where its ray meets it."""
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.integers(0, 256, (64, 64, 3)).astype(np.uint8), (0, 0), 1.0)
    corners = np.array([[-0.5, -0.4, 1.0], [0.6, -0.3, 1.2], [0.0, 0.5, 0.9]])
    uv = np.array([[[0.1, 0.2], [0.9, 0.15], [0.45, 0.85]]], dtype=np.float32)
    mesh = TexturedMesh(corners, np.array([[0, 1, 2]]), uv, texture)
    pose = np.concatenate([np.eye(3), np.zeros((3, 1))], 1)[None]
    layers = render_meshes([RenderMesh.prepare(mesh)], pose, [], INTRINSICS, 240, 320, Light.flat())
    # The oracle: barycentric coordinates of each ray's hit on the plane, then cv2.remap.
    rays = pixel_rays(INTRINSICS, 240, 320)
    normal = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    points = rays * ((corners[0] @ normal) / (rays @ normal))[..., None]
    edges = np.stack([corners[1] - corners[0], corners[2] - corners[0]], 1)  # (3, 2)
    weights = np.linalg.lstsq(edges, (points - corners[0]).reshape(-1, 3).T, rcond=None)[0].T
    uv_at = (
        (1 - weights.sum(1))[:, None] * uv[0, 0]
        + weights[:, :1] * uv[0, 1]
        + weights[:, 1:] * uv[0, 2]
    )
    map_x = (uv_at[:, 0] * 64 - 0.5).astype(np.float32).reshape(240, 320)
    map_y = ((1 - uv_at[:, 1]) * 64 - 0.5).astype(np.float32).reshape(240, 320)
    expected = cv2.remap(
        texture.astype(np.float32) / 255, map_x, map_y, cv2.INTER_LINEAR, cv2.BORDER_WRAP
    )
    seen = layers.owner == 0
    # Well inside the triangle (the oracle's remap and the renderer agree away from edges).
    interior = cv2.erode(seen.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert interior.sum() > 5000
    error = np.abs(layers.color[interior] - expected[interior])
    assert error.max() < 2e-3  # under an 8-bit level


def test_a_box_mesh_rests_on_its_faces_largest_first():
    """A closed box rests on each of its six faces; the broad faces are the likeliest."""
    half = np.array([0.1, 0.05, 0.025])
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    vertices = signs * half
    faces = []
    for axis in range(3):
        for side in (-1, 1):
            quad = [k for k in range(8) if signs[k, axis] == side]
            a, b, c, d = quad
            faces += [[a, b, d], [a, d, c]]
    mesh = TexturedMesh(vertices, np.array(faces), None, None)
    up, weights = stable_rest_axes(mesh)
    assert len(up) == 6 and np.isclose(weights.sum(), 1.0)
    assert np.allclose(np.abs(up[0]), [0, 0, 1], atol=1e-6)  # lying on its largest face
    assert np.allclose(np.abs(up[-1]), [1, 0, 0], atol=1e-6)  # standing on its smallest
    assert weights[0] > weights[2] > weights[-1]


def test_mesh_reader_reads_triangles_and_names_bad_files(tmp_path: Path):
    obj = tmp_path / "textured.obj"
    (tmp_path / "textured.mtl").write_text("newmtl m\nmap_Kd tex.png\n")
    cv2.imwrite(str(tmp_path / "tex.png"), np.full((4, 4, 3), (10, 20, 30), np.uint8))
    obj.write_text(
        "mtllib textured.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\n"
        "f 1/1/1 2/2/1 3/3/1\n"
    )
    mesh = read_textured_mesh(tmp_path)
    assert mesh.faces.tolist() == [[0, 1, 2]] and mesh.uv.shape == (1, 3, 2)
    assert mesh.texture[0, 0].tolist() == [30, 20, 10]  # RGB
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3 4\n")
    with pytest.raises(DatasetError, match="face 1 has 4 corners"):
        read_textured_mesh(obj)
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n")
    with pytest.raises(DatasetError, match=r"span 1\.\.7, expected 1\.\.3"):
        read_textured_mesh(obj)
    with pytest.raises(DatasetError, match="file not found"):
        read_textured_mesh(tmp_path / "missing.obj")


def test_twin_of_the_sample_frame_matches_its_labels_and_depth(ycb_root: Path, tmp_path):
    """Poses, meshes, camera and renderer together: every instance of the sample frame's
    twin covers its real label mask (IoU >= 0.95), and the twin's depth lies a median
    3 mm or less from the real depth on the labelled pixels."""
    cfg = composed("twin", f"root={ycb_root}", "frames=image_sets/sample.txt", f"out={tmp_path}")
    render_twins(
        cfg.root,
        cfg.frames,
        cfg.out,
        instantiate(cfg.scene),
        models_root=cfg.models_root,
        symmetries=cfg.symmetries,
        classes_file=cfg.classes,
        meshes_root=cfg.meshes_root,
        progress=False,
    )
    real = read_frame(ycb_root, "data/sample/000002")
    twin = read_frame(tmp_path, "data/sample/000002")
    assert (tmp_path / "image_sets" / "sample.txt").read_text() == "data/sample/000002\n"
    for class_id in real.meta.class_ids:
        mine, theirs = twin.label == class_id, real.label == class_id
        assert (mine & theirs).sum() / (mine | theirs).sum() >= 0.95, class_id
        both = theirs & (real.depth > 0) & (twin.depth > 0)
        assert both.sum() > 0.8 * theirs.sum()
        assert np.median(np.abs(real.depth[both] - twin.depth[both])) <= 0.003, class_id
    # The twin's support plane is the real table's: the background depth agrees too.
    normal, point, inliers = fit_support_plane(
        real.depth, real.label, real.meta.intrinsics, np.random.default_rng(0)
    )
    assert inliers > 0.5 and normal @ point < 0


def test_textured_renders_read_back_through_the_reader(ycb_root: Path, tmp_path: Path):
    """generate_dataset with meshes_root: the same seed gives the same files, and every
    instance the reader finds has labelled pixels with depth."""
    scene = instantiate(composed("synth", "out=unused", "scene=textured").scene)
    arguments = dict(
        scenes=1,
        frames_per_scene=2,
        seed=4,
        config=scene,
        models_root=ycb_root / "models",
        symmetries=ycb_root / "symmetries.txt",
        meshes_root=ycb_root / "meshes",
        progress=False,
    )
    stats = generate_dataset(tmp_path / "a", **arguments)
    generate_dataset(tmp_path / "b", **arguments)
    for suffix in ("color.png", "depth.png", "label.png", "meta.mat"):
        first = (tmp_path / "a" / "data" / "0000" / f"000002-{suffix}").read_bytes()
        assert first == (tmp_path / "b" / "data" / "0000" / f"000002-{suffix}").read_bytes()
    assert len(stats) >= 3
    frame = read_frame(tmp_path / "a", "data/0000/000001")
    seen = [c for c in frame.meta.class_ids if (frame.label == c).sum() >= 50]
    assert seen
    for class_id in seen:
        pixels = frame.label == class_id
        assert (frame.depth[pixels] > 0).mean() > 0.5
    # Textured colour: more than a few flat shades on an object.
    pixels = frame.label == seen[0]
    assert frame.color[pixels].std(0).mean() > 5


def test_the_projector_shadow_lies_beside_the_object_away_from_the_projector():
    """A square in front of a wall, the projector 7.5 cm to the camera's right: the wall
    pixels the square hides from the projector form a band on the square's left, and
    nothing else loses the projector."""
    wall = np.array([[-2.0, -2.0, 1.2], [2.0, -2.0, 1.2], [2.0, 2.0, 1.2], [-2.0, 2.0, 1.2]])
    square = np.array([[-0.1, -0.1, 0.8], [0.1, -0.1, 0.8], [0.1, 0.1, 0.8], [-0.1, 0.1, 0.8]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    meshes = [RenderMesh.prepare(TexturedMesh(v, faces, None, None)) for v in (square, wall)]
    poses = np.repeat(np.concatenate([np.eye(3), np.zeros((3, 1))], 1)[None], 2, 0)
    layers = render_meshes(
        meshes, poses, [], INTRINSICS, 240, 320, Light.flat(), projector=np.array([0.075, 0, 0])
    )
    assert not layers.unlit[layers.owner == 0].any()
    cols = np.nonzero(layers.unlit)[1]
    square_cols = np.nonzero(layers.owner == 0)[1]
    # The wall point x_w whose line to the projector grazes the square's left edge
    # (x = -0.1 at z = 0.8) has x_w + (0.075 - x_w) / 3 = -0.1, x_w = -0.1875: its column
    # is fx x_w / 1.2 = -81.25 px from cx, the edge's fx (-0.1) / 0.8 = -65 px.
    assert cols.max() < square_cols.min() + 1
    assert abs((square_cols.min() - cols.min()) - 16.25) <= 2

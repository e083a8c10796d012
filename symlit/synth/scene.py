"""Scenes of objects resting on a table, seen by an RGB-D camera, rendered in YCB style.

World frame: the table is the plane z = 0, z up, metres. A scene is a layout of 3 to 6
objects in resting poses; each of its frames is a camera pose looking down at it from
0.5 to 1.2 m at a varied elevation, with YCB-Video's intrinsics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from symlit.data.ycb import SymmetryAnnotation
from symlit.geometry import occlusion_degree, transform_points, visible_points
from symlit.synth.render import splat
from symlit.synth.shapes import PointModel, ProceduralShape, Surfels

#: YCB-Video's two cameras (videos 0000-0059 and 0060-0091), as in their meta files.
YCB_INTRINSICS = (
    ((1066.778, 0.0, 312.9869), (0.0, 1067.487, 241.3109), (0.0, 0.0, 1.0)),
    ((1077.836, 0.0, 323.7872), (0.0, 1078.189, 279.6921), (0.0, 0.0, 1.0)),
)


@dataclass(frozen=True)
class SceneConfig:
    """How scenes are laid out, seen and degraded (the values live in
    ``conf/scene/default.yaml``; the reader's visibility tolerance comes from ``conf/data``).

    Attributes:
        width, height: image size, pixels.
        objects_per_scene: inclusive range of the number of objects.
        spread: objects are placed within this radius of the table centre, metres.
        distance: camera distance range from the look-at point, metres.
        elevation_deg: camera elevation range above the table, degrees.
        target_jitter: standard deviation of the look-at point around the objects, metres.
        table_size: side of the square table, metres.
        render_spacing: surfel spacing of procedural shapes, metres.
        noise: whether to degrade depth and colour like a real sensor.
        depth_noise: depth standard deviation at 1 m, metres; grows with depth squared
            (structured light).
        edge_threshold: a depth jump to a neighbour larger than this marks an edge, metres.
        edge_dropout: probability that an edge pixel loses its depth.
        color_noise: standard deviation of colour noise, 8-bit levels.
        visibility_tolerance: depth tolerance of the renderer's own visibility, metres.
        depth_factor: depth PNG units per metre.
        cameras: camera matrices to draw from, one per scene (both of YCB-Video's).
    """

    width: int
    height: int
    objects_per_scene: tuple[int, int]
    spread: float
    distance: tuple[float, float]
    elevation_deg: tuple[float, float]
    target_jitter: float
    table_size: float
    render_spacing: float
    noise: bool
    depth_noise: float
    edge_threshold: float
    edge_dropout: float
    color_noise: float
    visibility_tolerance: float
    depth_factor: int
    cameras: tuple = YCB_INTRINSICS


@dataclass
class ObjectClass:
    """A renderable class: its shape, surfels, written model points and planes."""

    class_id: int
    name: str
    shape: ProceduralShape | PointModel
    surfels: Surfels
    model_points: np.ndarray
    symmetry: SymmetryAnnotation
    color: np.ndarray
    rest_axes: list[np.ndarray] = field(default_factory=list)


@dataclass
class SceneLayout:
    """Objects on the table: class indices and object-to-world poses."""

    classes: list[int]
    rotations: np.ndarray  # (N, 3, 3)
    translations: np.ndarray  # (N, 3)


@dataclass
class RenderedFrame:
    """One frame in YCB-Video's conventions.

    Attributes:
        color: (H, W, 3) uint8 BGR (as OpenCV writes it).
        depth: (H, W) uint16, metres times ``depth_factor``; 0 = missing.
        label: (H, W) uint8 class ids, 0 = background.
        class_ids: (N,) class ids of the objects.
        poses: (N, 3, 4) object-to-camera ``[R|t]``, metres.
        intrinsics: (3, 3) camera matrix.
        occlusion: (N,) the renderer's own occlusion degree of each object (noise-free
            z-buffer), for checking readers.
    """

    color: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    class_ids: np.ndarray
    poses: np.ndarray
    intrinsics: np.ndarray
    occlusion: np.ndarray


def rotation_between(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``source`` to unit vector ``target``."""
    axis = np.cross(source, target)
    sine, cosine = np.linalg.norm(axis), float(np.dot(source, target))
    if sine < 1e-9:
        if cosine > 0:
            return np.eye(3)
        # Half turn about any axis orthogonal to source.
        helper = np.eye(3)[np.argmin(np.abs(source))]
        axis = np.cross(source, helper)
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    axis /= sine
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    angle = math.atan2(sine, cosine)
    return np.eye(3) + math.sin(angle) * skew + (1 - math.cos(angle)) * skew @ skew


def rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _footprint(points_xy: np.ndarray, cell: float, size: int) -> np.ndarray:
    """(size, size) bool mask of the convex hull of xy points on a table grid."""
    mask = np.zeros((size, size), dtype=np.uint8)
    pixels = np.rint(points_xy / cell + size / 2).astype(np.int32)
    cv2.fillConvexPoly(mask, cv2.convexHull(pixels), 1)
    return mask.astype(bool)


def sample_layout(
    classes: list[ObjectClass], config: SceneConfig, rng: np.random.Generator
) -> SceneLayout:
    """Distinct classes in random resting poses, close together but never interpenetrating.

    Each object is dropped at random within ``config.spread`` of the table centre until its
    footprint (convex hull of its resting model points, on a 2 mm grid) overlaps no other;
    an object that finds no free place in 100 tries is left out.
    """
    low, high = config.objects_per_scene
    count = min(int(rng.integers(low, high + 1)), len(classes))
    chosen = [int(c) for c in rng.choice(len(classes), size=count, replace=False)]
    cell = 0.002
    grid = round(2 * (config.spread + 0.3) / cell)
    occupied = np.zeros((grid, grid), dtype=bool)
    placed, rotations, translations = [], [], []
    for class_index in chosen:
        item = classes[class_index]
        up = item.rest_axes[int(rng.integers(len(item.rest_axes)))]
        rotation = rotation_z(rng.uniform(0, 2 * math.pi)) @ rotation_between(
            up, np.array([0.0, 0.0, 1.0])
        )
        rested = item.model_points @ rotation.T
        rested_xy = rested[:, :2] - (rested[:, :2].max(0) + rested[:, :2].min(0)) / 2
        for _ in range(100):
            angle, distance = rng.uniform(0, 2 * math.pi), config.spread * math.sqrt(rng.uniform())
            position = np.array([math.cos(angle), math.sin(angle)]) * distance
            footprint = _footprint(rested_xy + position, cell, grid)
            if not (footprint & occupied).any():
                occupied |= footprint
                placed.append(class_index)
                rotations.append(rotation)
                offset = position - (rested[:, :2].max(0) + rested[:, :2].min(0)) / 2
                translations.append(np.array([*offset, -rested[:, 2].min()]))
                break
    return SceneLayout(placed, np.array(rotations), np.array(translations))


def sample_camera(
    layout: SceneLayout, config: SceneConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A world-to-camera rotation and translation looking down at the layout."""
    target = layout.translations.mean(axis=0) * np.array([1.0, 1.0, 0.0])
    target = target + np.array([0.0, 0.0, 0.04]) + rng.normal(0, config.target_jitter, 3)
    distance = rng.uniform(*config.distance)
    elevation = math.radians(rng.uniform(*config.elevation_deg))
    azimuth = rng.uniform(0, 2 * math.pi)
    position = target + distance * np.array(
        [
            math.cos(elevation) * math.cos(azimuth),
            math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
    )
    forward = (target - position) / np.linalg.norm(target - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    world_to_camera = np.stack([right, down, forward])
    return world_to_camera, -world_to_camera @ position


def _table(
    world_to_camera: np.ndarray,
    camera_position: np.ndarray,
    intrinsics: np.ndarray,
    config: SceneConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (inf off the table) and RGB in [0, 1] of the table plane z = 0."""
    cols, rows = np.meshgrid(np.arange(config.width), np.arange(config.height))
    rays = np.stack(
        [
            (cols - intrinsics[0, 2]) / intrinsics[0, 0],
            (rows - intrinsics[1, 2]) / intrinsics[1, 1],
            np.ones_like(cols, dtype=np.float64),
        ],
        -1,
    )
    rays_world = rays @ world_to_camera  # camera-to-world rotation is the transpose
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = -camera_position[2] / rays_world[..., 2]
    hit = camera_position + rays_world * depth[..., None]
    on_table = (depth > 0) & np.all(np.abs(hit[..., :2]) <= config.table_size / 2, axis=-1)
    depth = np.where(on_table, depth, np.inf)
    grain = 0.5 + 0.5 * np.sin(hit[..., 0] * 90 + 3 * np.sin(hit[..., 1] * 17))
    wood = np.array([0.55, 0.42, 0.3]) * (0.85 + 0.15 * grain[..., None])
    return depth, np.where(on_table[..., None], wood, 0.15)


def render_frame(
    classes: list[ObjectClass],
    layout: SceneLayout,
    world_to_camera: np.ndarray,
    camera_translation: np.ndarray,
    intrinsics: np.ndarray,
    config: SceneConfig,
    rng: np.random.Generator,
) -> RenderedFrame:
    """Render the layout from one camera pose, with sensor noise when ``config.noise``."""
    height, width = config.height, config.width
    poses, surfel_parts, normal_parts, radius_parts, owners, oriented = [], [], [], [], [], []
    for number, (class_index, rotation, translation) in enumerate(
        zip(layout.classes, layout.rotations, layout.translations, strict=True)
    ):
        item = classes[class_index]
        rotation_cam = world_to_camera @ rotation
        translation_cam = world_to_camera @ translation + camera_translation
        poses.append(np.concatenate([rotation_cam, translation_cam[:, None]], 1))
        surfel_parts.append(item.surfels.points @ rotation_cam.T + translation_cam)
        normal_parts.append(item.surfels.normals @ rotation_cam.T)
        radius_parts.append(item.surfels.radii)
        owners.append(np.full(len(item.surfels.points), number))
        oriented.append(np.full(len(item.surfels.points), item.surfels.oriented))
    points, normals = np.concatenate(surfel_parts), np.concatenate(normal_parts)
    owner = np.concatenate(owners)
    layer = splat(
        points,
        normals,
        np.concatenate(radius_parts),
        intrinsics,
        height,
        width,
        cull_back_faces=np.concatenate(oriented),
    )
    camera_position = -world_to_camera.T @ camera_translation
    table_depth, table_color = _table(world_to_camera, camera_position, intrinsics, config)
    object_wins = (layer.surfel >= 0) & (layer.depth < table_depth)
    winner = np.where(object_wins, owner[np.maximum(layer.surfel, 0)], -1)
    depth = np.where(object_wins, layer.depth, table_depth)

    class_ids = np.array([classes[c].class_id for c in layout.classes])
    label = np.where(winner >= 0, class_ids[np.maximum(winner, 0)], 0).astype(np.uint8)
    surfel_normals = normals[np.maximum(layer.surfel, 0)]
    light = np.array([-0.3, -0.5, -1.0]) / np.linalg.norm([-0.3, -0.5, -1.0])
    lambert = np.abs(surfel_normals @ light)
    base = np.stack([classes[c].color for c in layout.classes])[np.maximum(winner, 0)]
    color = np.where(object_wins[..., None], base * (0.35 + 0.65 * lambert[..., None]), table_color)
    occlusion = _own_occlusion(classes, layout, poses, label, depth, intrinsics, config)

    if config.noise:
        depth = _sensor_depth(depth, config, rng)
        color = color * 255 + rng.normal(0, config.color_noise, color.shape)
    else:
        depth = np.where(np.isfinite(depth), depth, 0.0)
        color = color * 255
    depth_png = np.clip(np.rint(depth * config.depth_factor), 0, 65535).astype(np.uint16)
    color_bgr = np.clip(np.rint(color), 0, 255).astype(np.uint8)[..., ::-1]
    return RenderedFrame(
        color=np.ascontiguousarray(color_bgr),
        depth=depth_png,
        label=label,
        class_ids=class_ids,
        poses=np.array(poses),
        intrinsics=intrinsics,
        occlusion=occlusion,
    )


def _own_occlusion(classes, layout, poses, label, depth, intrinsics, config) -> np.ndarray:
    """Occlusion from the renderer's noise-free buffers (the protocol's definition, before
    quantisation, noise and the round trip through the files)."""
    clean_depth = torch.from_numpy(np.where(np.isfinite(depth), depth, 0.0))
    occlusion = []
    for number, class_index in enumerate(layout.classes):
        item = classes[class_index]
        pose = torch.from_numpy(poses[number])
        points = transform_points(torch.from_numpy(item.model_points), pose[:, :3], pose[:, 3])
        visible = visible_points(
            points[None],
            torch.from_numpy(label),
            clean_depth,
            torch.tensor([item.class_id]),
            torch.from_numpy(intrinsics),
            config.visibility_tolerance,
        )
        occlusion.append(float(occlusion_degree(visible)[0]))
    return np.array(occlusion)


def _sensor_depth(depth: np.ndarray, config: SceneConfig, rng: np.random.Generator):
    """Structured-light-like depth: noise growing with depth squared, holes at edges."""
    finite = np.isfinite(depth)
    clean = np.where(finite, depth, 0.0)
    noisy = clean + rng.normal(0.0, 1.0, depth.shape) * config.depth_noise * clean**2
    padded = np.pad(np.where(finite, depth, 1e3), 1, mode="edge")
    centre = padded[1:-1, 1:-1]
    jump = np.zeros(depth.shape, dtype=bool)
    for shifted in (padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]):
        jump |= np.abs(shifted - centre) > config.edge_threshold
    dropped = jump & (rng.uniform(size=depth.shape) < config.edge_dropout)
    return np.where(finite & ~dropped, noisy, 0.0)

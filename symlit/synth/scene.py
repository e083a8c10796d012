"""Scenes of objects resting on a table, seen by an RGB-D camera, rendered in YCB style.

World frame: the table is the plane z = 0, z up, metres. A scene is a layout of 3 to 6
objects in resting poses; each of its frames is a camera pose looking down at it from
0.5 to 1.2 m at a varied elevation, with YCB-Video's intrinsics.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field, fields

import cv2
import numpy as np
import torch

from symlit.data.meshes import TexturedMesh
from symlit.data.ycb import SymmetryAnnotation
from symlit.geometry import occlusion_degree, transform_points, visible_points
from symlit.synth.raycast import pixel_rays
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
        depth_smoothing: spatial standard deviation of a bilateral filter of the depth
            before the noise, pixels (0: none); depth differences over a quarter of
            ``edge_threshold`` are kept. Real sensors smooth a surface's fine relief.
        depth_quantum: depth readings are rounded to multiples of this, metres (0: only
            the PNG's own unit; YCB-Video's sensor reports whole millimetres).
        random_colors: draw each object's base colour at random per scene instead of its
            class colour (the colour then says nothing about the class).
        texture_amplitude: standard deviation of a smooth random texture on each object's
            surface (fixed in the object frame, drawn per scene), 8-bit levels (0: flat).
        texture_wavelength: range of the texture's wavelengths, metres.
        light_intensity, ambient, specular, exposure: ranges of the directional light's
            and the ambient light's strengths, the highlight's strength and the camera's
            gain (textured meshes only; the surfels have one fixed light).
        light_color_jitter, white_balance_jitter: standard deviations of the light's
            colour and of the camera's channel gains about 1.
        floor_drop: the floor beyond the table lies this far below it, metres.
        label_translation, label_rotation_deg: labels are drawn from poses off the true
            ones by normal errors of these standard deviations (metres per axis; degrees
            about a random axis), as real labels are drawn from annotated poses (textured
            meshes only; 0 and 0: the exact masks).
        color_blur: standard deviation of the optics' blur of the colour, pixels.
        saturation: range of the camera's colour saturation gain (1: none).
        grazing_cosine, dark_albedo: with ``noise``, 80 % of the pixels whose surface is
            seen at a cosine below ``grazing_cosine`` or whose grey albedo is below
            ``dark_albedo`` lose their depth (structured light misses such surfaces).
        projector_baseline: with ``noise``, the depth sensor's projector sits this far
            along the camera's x axis, metres: what it cannot reach has no depth (the
            bands beside objects' edges of real frames; 0: none).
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
    depth_smoothing: float
    depth_quantum: float
    random_colors: bool
    texture_amplitude: float
    texture_wavelength: tuple[float, float]
    light_intensity: tuple[float, float]
    ambient: tuple[float, float]
    specular: tuple[float, float]
    exposure: tuple[float, float]
    light_color_jitter: float
    white_balance_jitter: float
    floor_drop: float
    label_translation: float
    label_rotation_deg: float
    color_blur: float
    saturation: tuple[float, float]
    grazing_cosine: float
    dark_albedo: float
    projector_baseline: float
    visibility_tolerance: float
    depth_factor: int
    cameras: tuple = YCB_INTRINSICS

    def __post_init__(self) -> None:
        # Ranges as tuples however they are given (YAML gives lists): the rendered
        # dataset's cache key is this config's repr.
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, list):
                object.__setattr__(self, item.name, tuple(value))


@dataclass
class ObjectClass:
    """A renderable class: its shape, surfels, written model points and planes; its
    resting directions (object-frame "up" vectors, drawn by ``rest_weights`` or
    uniformly), and the textured mesh that replaces the surfels where there is one."""

    class_id: int
    name: str
    shape: ProceduralShape | PointModel
    surfels: Surfels
    model_points: np.ndarray
    symmetry: SymmetryAnnotation
    color: np.ndarray
    rest_axes: list[np.ndarray] = field(default_factory=list)
    rest_weights: np.ndarray | None = None
    mesh: TexturedMesh | None = None


@dataclass
class SceneLayout:
    """Objects on the table: class indices and object-to-world poses."""

    classes: list[int]
    rotations: np.ndarray  # (N, 3, 3)
    translations: np.ndarray  # (N, 3)


@dataclass
class Appearance:
    """How the objects of a layout look: base RGB in [0, 1] and a surface texture each.

    The texture of object ``i`` at model-frame point ``x`` (metres) adds
    ``sum_k weights[i, k] * sin(2 pi waves[i, k] . x + phases[i, k])`` (RGB, [0, 1] units).
    """

    colors: np.ndarray  # (N, 3)
    waves: np.ndarray  # (N, K, 3) cycles per metre
    phases: np.ndarray  # (N, K)
    weights: np.ndarray  # (N, K, 3)

    def texture(self, number: int, points: np.ndarray) -> np.ndarray:
        """(M, 3) RGB offsets of object ``number`` at (M, 3) model-frame points."""
        angle = 2 * math.pi * points @ self.waves[number].T + self.phases[number]  # (M, K)
        return np.sin(angle) @ self.weights[number]


#: Sinusoids summed into each object's texture.
TEXTURE_WAVES = 6


def sample_appearance(
    classes: list[ObjectClass], layout: SceneLayout, config: SceneConfig, rng: np.random.Generator
) -> Appearance | None:
    """Per-scene colours and textures of the layout's objects, or None for flat class
    colours (``random_colors`` off and no texture)."""
    count = len(layout.classes)
    if not config.random_colors and config.texture_amplitude <= 0:
        return None
    if config.random_colors:
        hsv = np.stack(
            [rng.uniform(0, 1, count), rng.uniform(0.05, 0.6, count), rng.uniform(0.35, 1, count)],
            1,
        )
        colors = np.array([colorsys.hsv_to_rgb(*row) for row in hsv])
    else:
        colors = np.stack([classes[c].color for c in layout.classes])
    directions = rng.normal(size=(count, TEXTURE_WAVES, 3))
    directions /= np.linalg.norm(directions, axis=-1, keepdims=True)
    low, high = config.texture_wavelength
    wavelengths = np.exp(rng.uniform(math.log(low), math.log(high), (count, TEXTURE_WAVES)))
    # sin has variance 1/2 and 0.8^2 + 0.6^2 = 1: the texture's std per channel is
    # texture_amplitude.
    scale = config.texture_amplitude / 255 * math.sqrt(2 / TEXTURE_WAVES)
    return Appearance(
        colors=colors,
        waves=directions / wavelengths[..., None],
        phases=rng.uniform(0, 2 * math.pi, (count, TEXTURE_WAVES)),
        # Mostly brightness, some hue: printed labels rather than noise in every channel.
        weights=rng.normal(0, scale * 0.8, (count, TEXTURE_WAVES, 1))
        + rng.normal(0, scale * 0.6, (count, TEXTURE_WAVES, 3)),
    )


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

    @classmethod
    def encode(
        cls,
        color: np.ndarray,
        depth: np.ndarray,
        depth_factor: float,
        label: np.ndarray,
        class_ids: np.ndarray,
        poses: np.ndarray | list[np.ndarray],
        intrinsics: np.ndarray,
        occlusion: np.ndarray,
    ) -> RenderedFrame:
        """A frame from an (H, W, 3) RGB image in 8-bit levels (float, unclipped) and an
        (H, W) depth in metres (0: none), rounded to the files' types."""
        depth_png = np.clip(np.rint(depth * depth_factor), 0, 65535).astype(np.uint16)
        color_bgr = np.clip(np.rint(color), 0, 255).astype(np.uint8)[..., ::-1]
        return cls(
            color=np.ascontiguousarray(color_bgr),
            depth=depth_png,
            label=label,
            class_ids=class_ids,
            poses=np.array(poses),
            intrinsics=intrinsics,
            occlusion=occlusion,
        )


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
        if item.rest_weights is None:
            up = item.rest_axes[int(rng.integers(len(item.rest_axes)))]
        else:
            up = item.rest_axes[int(rng.choice(len(item.rest_axes), p=item.rest_weights))]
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
    rays = pixel_rays(intrinsics, config.height, config.width)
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
    appearance: Appearance | None = None,
) -> RenderedFrame:
    """Render the layout from one camera pose, with sensor noise when ``config.noise``;
    objects in their class colours, or as ``appearance`` says."""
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
    if appearance is None:
        base = np.stack([classes[c].color for c in layout.classes])[np.maximum(winner, 0)]
    else:
        base = appearance.colors[np.maximum(winner, 0)]
        model_points = np.concatenate([classes[c].surfels.points for c in layout.classes])
        for number in range(len(layout.classes)):
            pixels = object_wins & (winner == number)
            base[pixels] += appearance.texture(number, model_points[layer.surfel[pixels]])
        base = np.clip(base, 0.0, 1.0)
    color = np.where(object_wins[..., None], base * (0.35 + 0.65 * lambert[..., None]), table_color)
    occlusion = own_occlusion(classes, layout.classes, poses, label, depth, intrinsics, config)

    if config.noise:
        depth = sensor_depth(depth, config, rng)
        color = color * 255 + rng.normal(0, config.color_noise, color.shape)
    else:
        depth = np.where(np.isfinite(depth), depth, 0.0)
        color = color * 255
    return RenderedFrame.encode(
        color, depth, config.depth_factor, label, class_ids, poses, intrinsics, occlusion
    )


def own_occlusion(
    classes: list[ObjectClass],
    class_indices: list[int],
    poses: np.ndarray | list[np.ndarray],
    label: np.ndarray,
    depth: np.ndarray,
    intrinsics: np.ndarray,
    config: SceneConfig,
) -> np.ndarray:
    """Occlusion from the renderer's noise-free buffers (the protocol's definition, before
    quantisation, noise and the round trip through the files)."""
    clean_depth = torch.from_numpy(np.where(np.isfinite(depth), depth, 0.0))
    occlusion = []
    for number, class_index in enumerate(class_indices):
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


def sensor_depth(depth: np.ndarray, config: SceneConfig, rng: np.random.Generator) -> np.ndarray:
    """Structured-light-like depth: surfaces smoothed, noise growing with depth squared,
    holes at edges, readings rounded to ``depth_quantum``."""
    finite = np.isfinite(depth)
    clean = np.where(finite, depth, 0.0)
    if config.depth_smoothing > 0:
        # Bilateral: depth differences well under an edge jump are averaged, edges kept.
        smoothed = cv2.bilateralFilter(
            clean.astype(np.float32),
            d=-1,
            sigmaColor=config.edge_threshold / 4,
            sigmaSpace=config.depth_smoothing,
        ).astype(np.float64)
        clean = np.where(finite, smoothed, 0.0)
    noisy = clean + rng.normal(0.0, 1.0, depth.shape) * config.depth_noise * clean**2
    padded = np.pad(np.where(finite, depth, 1e3), 1, mode="edge")
    centre = padded[1:-1, 1:-1]
    jump = np.zeros(depth.shape, dtype=bool)
    for shifted in (padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]):
        jump |= np.abs(shifted - centre) > config.edge_threshold
    dropped = jump & (rng.uniform(size=depth.shape) < config.edge_dropout)
    if config.depth_quantum > 0:
        noisy = np.rint(noisy / config.depth_quantum) * config.depth_quantum
    return np.where(finite & ~dropped, noisy, 0.0)

"""Frames of textured meshes: ray-cast depth and labels, texture-mapped colour under a
random light with shadows, on a textured table above a textured floor.

The depth, labels and colour come from the same triangles (exact occlusion); the sensor
model of :func:`symlit.synth.scene.sensor_depth` then degrades the depth. Camera frame
follows OpenCV: x right, y down, z forward; metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from symlit.data.meshes import TexturedMesh
from symlit.geometry import axis_angle_rotations
from symlit.synth.raycast import Instance, InstancedScene, TriangleScene, pixel_rays
from symlit.synth.scene import (
    ObjectClass,
    RenderedFrame,
    SceneConfig,
    SceneLayout,
    own_occlusion,
    sensor_depth,
)
from symlit.synth.shading import (
    Light,
    procedural_texture,
    sample_bilinear,
    sample_light,
    sample_mipmapped,
    shade,
    texture_pyramid,
)

#: Shadow rays start this far off the surface, metres (no self-shadowing by round-off).
_SHADOW_OFFSET = 0.002


@dataclass(frozen=True)
class TexturedPlane:
    """A textured rectangle ``origin + a u_axis + b v_axis``, ``|a|, |b| <= half_size``.

    Attributes:
        origin, u_axis, v_axis: (3,) its centre and unit in-plane axes, camera frame.
        half_size: half its side along either axis, metres.
        texture: (S, S, 3) float32 RGB in [0, 1], one tile.
        tile: the side of one texture tile, metres.
    """

    origin: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    half_size: float
    texture: np.ndarray
    tile: float

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.u_axis, self.v_axis)

    def intersect(
        self, origins: np.ndarray, directions: np.ndarray, distances: np.ndarray | float = np.inf
    ) -> np.ndarray:
        """(R,) where (R, 3) rays (or one (3,) origin) meet the rectangle, in units of
        their direction; ``inf`` where they miss it, run parallel to it or meet it beyond
        ``distances``."""
        axes = np.stack([self.normal, self.u_axis, self.v_axis], 1)  # (3, 3) columns
        # In the plane's axes: the ray's rates along (n, u, v) and its origin's offsets.
        rate = directions @ axes
        start = (np.asarray(origins) - self.origin) @ axes
        with np.errstate(divide="ignore", invalid="ignore"):
            along = -start[..., 0] / rate[:, 0]
        u = start[..., 1] + along * rate[:, 1]
        v = start[..., 2] + along * rate[:, 2]
        half = self.half_size
        met = (along > 0) & (along <= distances) & (np.abs(u) <= half) & (np.abs(v) <= half)
        return np.where(met, along, np.inf)


@dataclass(frozen=True)
class Backdrop:
    """What a scene stands on: a table top's and a floor's textures and their tile sizes
    (metres), drawn once per scene."""

    table_texture: np.ndarray
    table_tile: float
    floor_texture: np.ndarray
    floor_tile: float


def sample_backdrop(rng: np.random.Generator) -> Backdrop:
    return Backdrop(
        table_texture=procedural_texture(rng),
        table_tile=float(rng.uniform(0.2, 1.0)),
        floor_texture=procedural_texture(rng),
        floor_tile=float(rng.uniform(0.3, 1.5)),
    )


@dataclass
class ShadedLayers:
    """A noise-free render.

    Attributes:
        depth: (H, W) float64 metres, ``inf`` where nothing was hit.
        owner: (H, W) int64 object index, -1 for the background (planes) and nothing.
        color: (H, W, 3) float32 RGB, unclipped.
        slant: (H, W) float32 |cosine| between each pixel's ray and surface normal (0
            where nothing was hit).
        albedo: (H, W) float32 the surface's grey albedo (mean of its RGB), 0 where none.
        unlit: (H, W) bool, the points the depth sensor's projector cannot reach (hidden
            from it by the scene); all False without a projector.
    """

    depth: np.ndarray
    owner: np.ndarray
    color: np.ndarray
    slant: np.ndarray
    albedo: np.ndarray
    unlit: np.ndarray


def _face_texel_density(mesh: TexturedMesh, texture_size: int) -> np.ndarray:
    """(F,) texels per metre of each triangle (the square root of its texture area in
    texels over its surface area), for choosing mip levels."""
    corners = mesh.vertices[mesh.faces]
    area = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    uv = mesh.uv.astype(np.float64) * texture_size
    uv_area = 0.5 * np.abs(
        (uv[:, 1, 0] - uv[:, 0, 0]) * (uv[:, 2, 1] - uv[:, 0, 1])
        - (uv[:, 2, 0] - uv[:, 0, 0]) * (uv[:, 1, 1] - uv[:, 0, 1])
    )
    return np.sqrt(uv_area / np.maximum(area, 1e-12))


@dataclass(frozen=True)
class RenderMesh:
    """A textured mesh prepared for rendering: its mip levels, vertex normals, the texel
    density of each face and its ray-casting scene in the model frame."""

    mesh: TexturedMesh
    normals: np.ndarray
    pyramid: list[np.ndarray] | None
    texel_density: np.ndarray | None
    scene: TriangleScene

    @classmethod
    def prepare(cls, mesh: TexturedMesh) -> RenderMesh:
        scene = TriangleScene([(mesh.vertices, mesh.faces)])
        if mesh.texture is None or mesh.uv is None:
            return cls(mesh, mesh.vertex_normals, None, None, scene)
        density = _face_texel_density(mesh, max(mesh.texture.shape[:2]))
        return cls(mesh, mesh.vertex_normals, texture_pyramid(mesh.texture), density, scene)


def posed_scene(meshes: list[RenderMesh], poses: np.ndarray) -> InstancedScene:
    """The meshes placed by their (N, 3, 4) object-to-camera poses, as one scene."""
    return InstancedScene(
        [Instance(item.scene, pose) for item, pose in zip(meshes, poses, strict=True)]
    )


def render_meshes(
    meshes: list[RenderMesh],
    poses: np.ndarray,
    planes: list[TexturedPlane],
    intrinsics: np.ndarray,
    height: int,
    width: int,
    light: Light,
    projector: np.ndarray | None = None,
) -> ShadedLayers:
    """Ray-cast posed meshes and background planes and shade what each pixel sees.

    Args:
        meshes: the N objects.
        poses: (N, 3, 4) object-to-camera ``[R|t]``, metres.
        planes: background rectangles, camera frame (their pixels get owner -1).
        intrinsics: (3, 3) camera matrix.
        height, width: image size, pixels.
        light: the light, camera frame.
        projector: (3,) where a structured-light depth sensor's projector sits, camera
            frame, metres (None: no projector shadows).
    """
    scene = posed_scene(meshes, poses)
    rays = pixel_rays(intrinsics, height, width).reshape(-1, 3)
    hits = scene.cast_pixels(intrinsics, height, width).reshape(-1)
    count = len(meshes)
    for number, plane in enumerate(planes):  # rectangles in closed form, not as triangles
        along = plane.intersect(np.zeros(3), rays)
        closer = np.flatnonzero(along < hits.depth)
        hits.depth[closer] = along[closer]
        hits.mesh[closer] = count + number
    # Only the pixels that see something, grouped by what they see.
    pixel = np.flatnonzero(hits.mesh >= 0)
    pixel = pixel[np.argsort(hits.mesh[pixel].astype(np.int16), kind="stable")]  # radix sort
    seen = hits.mesh[pixel]
    bounds = np.searchsorted(seen, np.arange(len(meshes) + len(planes) + 1))
    ray = rays[pixel].astype(np.float32)
    depth = hits.depth[pixel].astype(np.float32)
    view = ray / np.sqrt(np.einsum("pc,pc->p", ray, ray))[:, None]  # camera to surface
    albedo = np.zeros((len(pixel), 3), dtype=np.float32)
    normal = np.zeros((len(pixel), 3), dtype=np.float32)
    focal = float(intrinsics[0, 0])
    for number in range(count + len(planes)):
        span = slice(bounds[number], bounds[number + 1])
        if span.start == span.stop:
            continue
        if number < count:
            item, rotation = meshes[number], poses[number][:, :3]
            face = hits.face[pixel[span]]
            weights = hits.barycentric[pixel[span]]
            corner_weights = np.stack([1 - weights[:, 0] - weights[:, 1], *weights.T], 1)
            corners = item.normals[item.mesh.faces[face]]  # (P, 3 corners, 3)
            n = np.einsum("pk,pkc->pc", corner_weights, corners) @ rotation.T
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            if item.pyramid is None:
                albedo[span] = item.mesh.color
            else:
                uv = np.einsum("pk,pkc->pc", corner_weights, item.mesh.uv[face])
                slant = np.maximum(np.abs((n * view[span]).sum(1)), 0.2)
                footprint = item.texel_density[face] * depth[span] / (focal * slant)
                albedo[span] = sample_mipmapped(item.pyramid, uv, footprint)
        else:
            plane = planes[number - count]
            n = np.broadcast_to(plane.normal, (span.stop - span.start, 3))
            points = ray[span] * depth[span][:, None] - plane.origin
            uv = np.stack([points @ plane.u_axis, points @ plane.v_axis], 1) / plane.tile
            albedo[span] = sample_bilinear(plane.texture, uv)
        # Normals face the camera (the inside of a mug, a plane seen from below).
        flip = (n * view[span]).sum(1) > 0
        normal[span] = np.where(flip[:, None], -n, n)
    shadowed = np.zeros(len(pixel), dtype=bool)
    if light.intensity > 0 and light.shadow > 0:
        lit = np.flatnonzero(normal @ light.direction > 0)  # the others get no direct light
        starts = ray[lit] * depth[lit, None] + _SHADOW_OFFSET * normal[lit]
        towards = np.asarray(light.direction, dtype=np.float64)
        shadowed[lit] = scene.occluded_towards(starts, towards) | _behind_planes(
            planes, starts, np.broadcast_to(towards, starts.shape)
        )
    color = np.zeros((height * width, 3), dtype=np.float32)
    color[pixel] = shade(albedo, normal, -view, light, shadowed)
    slant = np.zeros(height * width, dtype=np.float32)
    slant[pixel] = -(normal * view).sum(1)
    grey = np.zeros(height * width, dtype=np.float32)
    grey[pixel] = albedo.mean(1)
    unlit = np.zeros(height * width, dtype=bool)
    if projector is not None:
        surface = ray * depth[:, None] + _SHADOW_OFFSET * normal
        towards = projector - surface
        length = np.sqrt(np.einsum("pc,pc->p", towards, towards))
        towards /= length[:, None]
        unlit[pixel] = scene.occluded_within(surface, towards, length) | _behind_planes(
            planes, surface, towards, length
        )
    owner = np.where(hits.mesh < count, hits.mesh, -1)
    return ShadedLayers(
        depth=hits.depth.reshape(height, width),
        owner=owner.reshape(height, width),
        color=color.reshape(height, width, 3),
        slant=slant.reshape(height, width),
        albedo=grey.reshape(height, width),
        unlit=unlit.reshape(height, width),
    )


def _behind_planes(
    planes: list[TexturedPlane],
    origins: np.ndarray,
    directions: np.ndarray,
    distances: np.ndarray | float = np.inf,
) -> np.ndarray:
    """(R,) bool: whether a plane lies along each ray within its distance."""
    blocked = np.zeros(len(origins), dtype=bool)
    for plane in planes:
        blocked |= np.isfinite(plane.intersect(origins, directions, distances))
    return blocked


def annotated_poses(
    poses: np.ndarray, translation: float, rotation_deg: float, rng: np.random.Generator
) -> np.ndarray:
    """(N, 3, 4) poses as an annotator would give them: each rotated about its own origin
    by a normal angle of ``rotation_deg`` standard deviation about a random axis and moved
    by normal offsets of ``translation`` metres per axis (camera frame)."""
    count = len(poses)
    axes = rng.normal(size=(count, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.radians(rng.normal(0.0, rotation_deg, count))
    turns = axis_angle_rotations(torch.from_numpy(axes * angles[:, None])).numpy()
    rotated = turns @ poses[:, :, :3]
    moved = poses[:, :, 3] + rng.normal(0.0, translation, (count, 3))
    return np.concatenate([rotated, moved[:, :, None]], 2)


def label_owners(
    meshes: list[RenderMesh], poses: np.ndarray, intrinsics: np.ndarray, height: int, width: int
) -> np.ndarray:
    """(H, W) int64 index of the object each pixel shows when only the objects are drawn
    at ``poses`` (YCB-Video's labels: its models rendered at the annotated poses), -1
    where none."""
    return posed_scene(meshes, poses).cast_pixels(intrinsics, height, width).mesh


def finish_frame(
    classes: list[ObjectClass],
    class_indices: list[int],
    poses: np.ndarray,
    layers: ShadedLayers,
    intrinsics: np.ndarray,
    config: SceneConfig,
    rng: np.random.Generator,
    labelled: np.ndarray | None = None,
) -> RenderedFrame:
    """The sensor's depth and colour, the labels and each object's occlusion of a render.

    ``labelled`` (H, W) is the object index each pixel's label names (-1: background;
    :func:`label_owners`); None labels what the render shows."""
    class_ids = np.array([classes[c].class_id for c in class_indices])
    exact = np.where(layers.owner >= 0, class_ids[np.maximum(layers.owner, 0)], 0)
    occlusion = own_occlusion(
        classes,
        class_indices,
        list(poses),
        exact.astype(np.uint8),
        layers.depth,
        intrinsics,
        config,
    )
    labelled = layers.owner if labelled is None else labelled
    label = np.where(labelled >= 0, class_ids[np.maximum(labelled, 0)], 0).astype(np.uint8)
    color = layers.color
    if config.saturation != (1.0, 1.0):
        gain = rng.uniform(*config.saturation)
        grey = color.mean(-1, keepdims=True)
        color = grey + gain * (color - grey)
    color = (color * 255).astype(np.float32)
    if config.color_blur > 0:
        color = cv2.GaussianBlur(color, (0, 0), config.color_blur)
    if config.noise:
        depth = sensor_depth(layers.depth, config, rng)
        # Structured light returns nothing where its projector's pattern does not reach,
        # and little from surfaces seen at grazing angles or too dark to reflect it.
        faint = (layers.slant < config.grazing_cosine) | (layers.albedo < config.dark_albedo)
        faint &= np.isfinite(layers.depth) & (rng.uniform(size=depth.shape) < 0.8)
        depth = np.where(faint | layers.unlit, 0.0, depth)
        color = color + rng.normal(0, config.color_noise, color.shape)
    else:
        depth = np.where(np.isfinite(layers.depth), layers.depth, 0.0)
    return RenderedFrame.encode(
        color, depth, config.depth_factor, label, class_ids, poses, intrinsics, occlusion
    )


def projector_position(config: SceneConfig) -> np.ndarray | None:
    """The depth sensor's projector, camera frame: ``config.projector_baseline`` along x
    (None without sensor noise or a baseline)."""
    if not config.noise or config.projector_baseline == 0:
        return None
    return np.array([config.projector_baseline, 0.0, 0.0])


def scene_light(world_to_camera: np.ndarray, config: SceneConfig, rng) -> Light:
    """A light of the config's ranges for a camera looking at the world's table."""
    return sample_light(
        world_to_camera,
        config.light_intensity,
        config.ambient,
        config.specular,
        config.exposure,
        config.light_color_jitter,
        config.white_balance_jitter,
        rng,
    )


def render_mesh_frame(
    classes: list[ObjectClass],
    meshes: list[RenderMesh],
    layout: SceneLayout,
    world_to_camera: np.ndarray,
    camera_translation: np.ndarray,
    intrinsics: np.ndarray,
    config: SceneConfig,
    rng: np.random.Generator,
    backdrop: Backdrop,
) -> RenderedFrame:
    """Render a table-top layout of textured meshes (``meshes[k]`` is ``classes[k]``'s)
    from one camera pose: the table (``config.table_size``, world z = 0) over a floor
    ``config.floor_drop`` below it."""
    rotations = world_to_camera @ layout.rotations
    translations = layout.translations @ world_to_camera.T + camera_translation
    poses = np.concatenate([rotations, translations[:, :, None]], 2)

    def world_plane(height: float, half: float, texture: np.ndarray, tile: float):
        origin = world_to_camera @ np.array([0.0, 0.0, height]) + camera_translation
        return TexturedPlane(
            origin, world_to_camera[:, 0], world_to_camera[:, 1], half, texture, tile
        )

    planes = [
        world_plane(0.0, config.table_size / 2, backdrop.table_texture, backdrop.table_tile),
        world_plane(-config.floor_drop, 20.0, backdrop.floor_texture, backdrop.floor_tile),
    ]
    light = scene_light(world_to_camera, config, rng)
    layers = render_meshes(
        [meshes[c] for c in layout.classes],
        poses,
        planes,
        intrinsics,
        config.height,
        config.width,
        light,
        projector_position(config),
    )
    objects = [meshes[c] for c in layout.classes]
    labelled = None
    if config.label_translation > 0 or config.label_rotation_deg > 0:
        annotated = annotated_poses(poses, config.label_translation, config.label_rotation_deg, rng)
        labelled = label_owners(objects, annotated, intrinsics, config.height, config.width)
    return finish_frame(classes, layout.classes, poses, layers, intrinsics, config, rng, labelled)

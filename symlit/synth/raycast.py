"""Ray casting of triangle meshes (Intel Embree through ``embreex``): exact depth, the
triangle seen at every pixel and where on it.

Camera frame follows OpenCV: x right, y down, z forward. Rays go through pixel centres
with direction ``(x, y, 1)``, so the hit distance Embree reports is the depth ``z``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh


@dataclass
class RayHits:
    """What each ray of a cast met.

    Attributes:
        depth: (...,) float64 distance along the ray in units of its direction (for the
            camera's rays: depth z, metres); ``inf`` where nothing was hit.
        mesh: (...,) int64 index of the mesh hit, -1 where none.
        face: (...,) int64 index of the triangle within that mesh, -1 where none.
        barycentric: (..., 2) float64 ``(b1, b2)``: the hit is
            ``(1 - b1 - b2) a + b1 b + b2 c`` of the triangle's corners ``a, b, c``.
    """

    depth: np.ndarray
    mesh: np.ndarray
    face: np.ndarray
    barycentric: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.mesh >= 0

    def reshape(self, *shape: int) -> RayHits:
        """The same hits arranged as ``shape`` (views where numpy can)."""
        return RayHits(
            depth=self.depth.reshape(shape),
            mesh=self.mesh.reshape(shape),
            face=self.face.reshape(shape),
            barycentric=self.barycentric.reshape(*shape, 2),
        )


def pixel_rays(intrinsics: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W, 3) camera-frame directions ``(x, y, 1)`` through the pixel centres (a
    read-only array, shared by calls with the same camera)."""
    key = (tuple(np.asarray(intrinsics, dtype=np.float64).ravel().tolist()), height, width)
    return _pixel_rays(*key)


@functools.lru_cache(maxsize=8)
def _pixel_rays(intrinsics: tuple[float, ...], height: int, width: int) -> np.ndarray:
    intrinsics = np.array(intrinsics).reshape(3, 3)
    cols, rows = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height))
    rays = np.stack(
        [
            (cols - intrinsics[0, 2]) / intrinsics[0, 0],
            (rows - intrinsics[1, 2]) / intrinsics[1, 1],
            np.ones_like(cols),
        ],
        -1,
    )
    rays.flags.writeable = False
    return rays


class TriangleScene:
    """Triangle meshes in one frame (e.g. the camera's), built once and cast many times.

    Args:
        meshes: per mesh, (V, 3) vertices and (F, 3) int vertex indices, in the scene's
            frame (metres).
    """

    def __init__(self, meshes: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """Attributes ``lower`` and ``upper`` are the (3,) corners of the vertices' box."""
        if not meshes:
            raise ValueError("a TriangleScene needs at least one mesh")
        sizes = np.array([len(faces) for _, faces in meshes], dtype=np.int64)
        offsets = np.cumsum(sizes) - sizes
        vertex_offsets = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
        vertices = np.concatenate([v for v, _ in meshes]).astype(np.float32)
        faces = np.concatenate(
            [f + o for (_, f), o in zip(meshes, vertex_offsets, strict=True)]
        ).astype(np.int32)
        self._face_offsets = offsets
        self.lower = vertices.min(0).astype(np.float64)
        self.upper = vertices.max(0).astype(np.float64)
        self._scene = rtcore_scene.EmbreeScene()
        # One Embree geometry for all meshes: its primitive ids index the stacked faces.
        TriangleMesh(self._scene, vertices, faces)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> RayHits:
        """The first triangle along each ray; (..., 3) origins and directions."""
        shape = directions.shape[:-1]
        origins = np.broadcast_to(origins, directions.shape).reshape(-1, 3)
        result = self._scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(directions.reshape(-1, 3), dtype=np.float32),
            output=1,
        )
        primitive = result["primID"].astype(np.int64)
        hit = primitive >= 0
        mesh = np.where(hit, np.searchsorted(self._face_offsets, primitive, side="right") - 1, -1)
        face = np.where(hit, primitive - self._face_offsets[np.maximum(mesh, 0)], -1)
        depth = np.where(hit, result["tfar"].astype(np.float64), np.inf)
        barycentric = np.stack([result["u"], result["v"]], -1).astype(np.float64)
        return RayHits(
            depth=depth.reshape(shape),
            mesh=mesh.reshape(shape),
            face=face.reshape(shape),
            barycentric=barycentric.reshape(*shape, 2),
        )

    @property
    def mesh_count(self) -> int:
        return len(self._face_offsets)

    def cast_pixels(self, intrinsics: np.ndarray, height: int, width: int) -> RayHits:
        """One ray through each pixel centre from the origin (the camera): (H, W) hits."""
        return self.cast(np.zeros(3), pixel_rays(intrinsics, height, width))

    def occluded(
        self, origins: np.ndarray, directions: np.ndarray, distance: float = 1e3
    ) -> np.ndarray:
        """(...,) bool: whether anything lies along each ray within ``distance`` (shadows)."""
        shape = directions.shape[:-1]
        return self.occluded_within(origins, directions, np.full(shape, distance))

    def occluded_within(
        self, origins: np.ndarray, directions: np.ndarray, distances: np.ndarray
    ) -> np.ndarray:
        """(...,) bool: whether anything lies along each ray within its own distance (in
        units of its direction), e.g. between a surface point and a light source."""
        shape = directions.shape[:-1]
        origins = np.broadcast_to(origins, directions.shape).reshape(-1, 3)
        blocked = self._scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(directions.reshape(-1, 3), dtype=np.float32),
            dists=np.ascontiguousarray(np.reshape(distances, -1), dtype=np.float32),
            query="OCCLUDED",
        )
        return (np.asarray(blocked) >= 0).reshape(shape)


@dataclass(frozen=True)
class Instance:
    """A :class:`TriangleScene` built in its own frame (e.g. an object's model frame) and
    placed by ``pose``, (3, 4) ``[R|t]`` from its frame to the scene's, metres."""

    scene: TriangleScene
    pose: np.ndarray


class InstancedScene:
    """Instances of prebuilt scenes, cast as one scene: each ray goes into the frame of
    every instance whose bounding sphere it passes (Embree instancing, without a rebuild
    per pose). Mesh indices run over the instances' meshes in order.

    Rigid poses keep the ray parameter, so depths are those of one stacked scene.
    """

    def __init__(self, instances: list[Instance]) -> None:
        self.instances = instances
        counts = [item.scene.mesh_count for item in instances]
        self._mesh_offsets = np.cumsum([0, *counts[:-1]])
        self._corners = []
        for item in instances:
            box = np.stack([item.scene.lower, item.scene.upper])
            corners = np.stack(np.meshgrid(box[:, 0], box[:, 1], box[:, 2]), -1).reshape(8, 3)
            self._corners.append(corners @ item.pose[:, :3].T + item.pose[:, 3])
        self._centres = np.array([c.mean(0) for c in self._corners]).reshape(-1, 3)
        self._radii = np.array([np.linalg.norm(c - c.mean(0), axis=1).max() for c in self._corners])

    def _passing(
        self, origins: np.ndarray, directions: np.ndarray, distances: np.ndarray
    ) -> np.ndarray:
        """(R, K) bool: which of the (R,) rays pass which instance's bounding sphere
        within their distance (in units of their direction)."""
        square = np.einsum("rc,rc->r", directions, directions)[:, None]
        # |c - o|^2 and (c - o) . d for every ray and centre by two matrix products.
        along = directions @ self._centres.T - np.einsum("rc,rc->r", origins, directions)[:, None]
        along /= square
        span = np.einsum("rc,rc->r", origins, origins)[:, None] - 2 * origins @ self._centres.T
        span += np.einsum("kc,kc->k", self._centres, self._centres)
        miss = span - along**2 * square
        reach = self._radii / np.sqrt(square)
        near = (miss <= self._radii**2) & (along + reach >= 0)
        return near & (along - reach <= distances[:, None])

    def _local(
        self, number: int, origins: np.ndarray, directions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rays moved into instance ``number``'s own frame."""
        pose = self.instances[number].pose
        return (origins - pose[:, 3]) @ pose[:, :3], directions @ pose[:, :3]

    def _merge(self, hits: RayHits, number: int, rays: np.ndarray | slice, local: RayHits):
        closer = local.depth < hits.depth[rays]
        for name in ("depth", "face", "barycentric"):
            field = getattr(hits, name)
            value = getattr(local, name)
            mask = closer if value.ndim == closer.ndim else closer[..., None]
            field[rays] = np.where(mask, value, field[rays])
        offset = self._mesh_offsets[number]
        hits.mesh[rays] = np.where(closer, local.mesh + offset, hits.mesh[rays])

    def cast_pixels(self, intrinsics: np.ndarray, height: int, width: int) -> RayHits:
        """One ray through each pixel centre from the origin (the camera): (H, W) hits.
        Each instance gets only the pixels of its projected box."""
        rays = pixel_rays(intrinsics, height, width)
        hits = _no_hits(height * width).reshape(height, width)
        for number, item in enumerate(self.instances):
            rows, cols = _projected_box(self._corners[number], intrinsics, height, width)
            if rows.start >= rows.stop or cols.start >= cols.stop:
                continue
            window = rays[rows, cols]
            origins, directions = self._local(number, np.zeros(3), window.reshape(-1, 3))
            local = item.scene.cast(origins, directions).reshape(*window.shape[:2])
            self._merge(hits, number, (rows, cols), local)
        return hits

    def occluded_within(
        self, origins: np.ndarray, directions: np.ndarray, distances: np.ndarray
    ) -> np.ndarray:
        """(...,) bool: whether anything lies along each ray within its own distance (in
        units of its direction)."""
        shape = directions.shape[:-1]
        directions = directions.reshape(-1, 3).astype(np.float64)
        origins = np.broadcast_to(origins, (len(directions), 3)).astype(np.float64)
        distances = np.broadcast_to(distances, shape).reshape(-1)
        blocked = np.zeros(len(directions), dtype=bool)
        passing = self._passing(origins, directions, distances)
        for number, item in enumerate(self.instances):
            rays = np.flatnonzero(passing[:, number] & ~blocked)
            if len(rays):
                local = self._local(number, origins[rays], directions[rays])
                blocked[rays] = item.scene.occluded_within(*local, distances[rays])
        return blocked.reshape(shape)

    def occluded_towards(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """(R,) bool: whether anything lies from each of (R, 3) origins along one (3,) unit
        ``direction`` (a directional light's shadows)."""
        # Looking along the direction, a sphere is a disc: rays within it may hit it.
        side = np.cross(direction, [1.0, 0.0, 0.0] if abs(direction[0]) < 0.9 else [0, 1.0, 0])
        side /= np.linalg.norm(side)
        frame = np.stack([direction, side, np.cross(direction, side)], 1).astype(np.float32)
        points = origins.astype(np.float32) @ frame
        centres = (self._centres @ frame).astype(np.float32)
        radii = self._radii.astype(np.float32)
        blocked = np.zeros(len(origins), dtype=bool)
        for number, item in enumerate(self.instances):
            offset = points[:, 1:] - centres[number, 1:]
            near = np.einsum("rc,rc->r", offset, offset) <= radii[number] ** 2
            near &= points[:, 0] <= centres[number, 0] + radii[number]
            rays = np.flatnonzero(near & ~blocked)
            if len(rays):
                along = np.broadcast_to(direction, (len(rays), 3))
                blocked[rays] = item.scene.occluded(*self._local(number, origins[rays], along))
        return blocked


def _no_hits(count: int) -> RayHits:
    return RayHits(
        depth=np.full(count, np.inf),
        mesh=np.full(count, -1, dtype=np.int64),
        face=np.full(count, -1, dtype=np.int64),
        barycentric=np.zeros((count, 2)),
    )


def _projected_box(
    corners: np.ndarray, intrinsics: np.ndarray, height: int, width: int
) -> tuple[slice, slice]:
    """Rows and columns of the pixels whose centres may see inside a box of (8, 3) camera
    frame corners (the whole image where a corner is not in front of the camera)."""
    if (corners[:, 2] <= 1e-6).any():
        return slice(0, height), slice(0, width)
    projected = corners @ np.asarray(intrinsics, dtype=np.float64).T
    u = projected[:, 0] / projected[:, 2]
    v = projected[:, 1] / projected[:, 2]
    # Pixel centres sit at integer coordinates; a box edge between two gets both.
    cols = slice(max(0, int(np.floor(u.min()))), min(width, int(np.ceil(u.max())) + 1))
    rows = slice(max(0, int(np.floor(v.min()))), min(height, int(np.ceil(v.max())) + 1))
    return rows, cols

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

"""A z-buffer surfel splatter: solid, hole-free depth, labels and colour from surface samples.

Each surfel (a small oriented disk) is drawn into every pixel whose viewing ray meets the
disk; the depth written is where the ray meets the disk's plane, so slanted surfaces get
exact depth, not steps. Pixels keep the nearest surfel (one ``scatter_reduce`` over packed
``depth | surfel index`` keys). Camera frame follows OpenCV: x right, y down, z forward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

#: Largest splat radius in pixels (disks are clipped to it).
MAX_SPLAT_RADIUS = 24
#: Depth quantum of the z-buffer keys, metres.
_DEPTH_QUANTUM = 1e-5
_INDEX_BITS = 24


def _disk_offsets(radius: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixel offsets of a disk, sorted by distance: (K, 2) int32 and (K,) float32."""
    grid = np.arange(-radius, radius + 1)
    du, dv = np.meshgrid(grid, grid, indexing="xy")
    offsets = np.stack([du.ravel(), dv.ravel()], 1)
    distance = np.hypot(offsets[:, 0], offsets[:, 1])
    order = np.argsort(distance, kind="stable")
    keep = distance[order] <= radius + 0.5
    offsets, distance = offsets[order][keep], distance[order][keep]
    return torch.from_numpy(offsets).int(), torch.from_numpy(distance).float()


_OFFSETS, _OFFSET_DISTANCE = _disk_offsets(MAX_SPLAT_RADIUS)


@dataclass
class RenderedLayer:
    """What the camera sees of a set of surfels.

    Attributes:
        depth: (H, W) float64 metres, ``inf`` where no surfel was drawn.
        surfel: (H, W) int64 index of the visible surfel, -1 where none.
    """

    depth: np.ndarray
    surfel: np.ndarray


def splat(
    points: np.ndarray,
    normals: np.ndarray,
    radii: np.ndarray,
    intrinsics: np.ndarray,
    height: int,
    width: int,
    cull_back_faces: np.ndarray | None = None,
) -> RenderedLayer:
    """Render camera-frame surfels into a depth and surfel-index buffer.

    Args:
        points: (M, 3) surfel centres, camera frame, metres.
        normals: (M, 3) unit surfel normals (any orientation).
        radii: (M,) disk radii, metres.
        intrinsics: (3, 3) camera matrix.
        height, width: image size, pixels.
        cull_back_faces: optional (M,) bool, surfels whose normals are outward: those facing
            away from the camera are skipped.
    """
    if len(points) >= 2**_INDEX_BITS:
        raise ValueError(f"too many surfels to splat ({len(points)} >= 2^{_INDEX_BITS})")
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    z = points[:, 2]
    keep = z > 1e-3
    if cull_back_faces is not None:
        keep &= ~(cull_back_faces & ((normals * points).sum(1) > 0))
    index = torch.from_numpy(np.flatnonzero(keep))
    p = torch.from_numpy(points).float()[index]
    n = torch.from_numpy(normals).float()[index]
    r = torch.from_numpy(radii).float()[index]
    u = fx * p[:, 0] / p[:, 2] + cx
    v = fy * p[:, 1] / p[:, 2] + cy
    radius_px = (r * fx / p[:, 2]).clamp(max=MAX_SPLAT_RADIUS)
    # Every surfel covers at least its own pixel; larger ones the offsets within radius.
    counts = torch.searchsorted(_OFFSET_DISTANCE, radius_px, right=True).clamp(min=1)
    owner = torch.repeat_interleave(torch.arange(len(index)), counts)
    starts = torch.cumsum(counts, 0) - counts
    offset_index = torch.arange(len(owner)) - torch.repeat_interleave(starts, counts)
    cols = torch.round(u).int()[owner] + _OFFSETS[offset_index, 0]
    rows = torch.round(v).int()[owner] + _OFFSETS[offset_index, 1]
    inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    owner, cols, rows, offset_index = (
        owner[inside],
        cols[inside],
        rows[inside],
        offset_index[inside],
    )
    # The ray through a pixel centre, scaled to z = 1, is (x, y, 1) with x and y linear in
    # the pixel; it meets the surfel's plane n . (X - p) = 0 at depth t = n.p / n.ray.
    ray_x = (cols.float() - cx) / fx
    ray_y = (rows.float() - cy) / fy
    n_o, p_o = n[owner], p[owner]
    facing = n_o[:, 0] * ray_x + n_o[:, 1] * ray_y + n_o[:, 2]
    t = (n_o * p_o).sum(1) / facing
    offset_squared = (t * ray_x - p_o[:, 0]) ** 2 + (t * ray_y - p_o[:, 1]) ** 2
    offset_squared = offset_squared + (t - p_o[:, 2]) ** 2
    on_disk = (facing.abs() > 1e-6) & (t > 0) & (offset_squared <= r[owner] ** 2)
    # The surfel's own pixel is always drawn (at its centre depth if the ray misses it).
    drawn = on_disk | (offset_index == 0)
    t = torch.where(on_disk, t, p_o[:, 2])[drawn]
    owner, cols, rows = owner[drawn], cols[drawn], rows[drawn]

    pixel = rows.long() * width + cols.long()
    key = (torch.round(t.double() / _DEPTH_QUANTUM).long() << _INDEX_BITS) | index[owner]
    buffer = torch.full((height * width,), torch.iinfo(torch.int64).max, dtype=torch.int64)
    buffer.scatter_reduce_(0, pixel, key, reduce="amin", include_self=True)
    buffer = buffer.numpy().reshape(height, width)
    empty = buffer == torch.iinfo(torch.int64).max
    surfel = np.where(empty, -1, buffer & ((1 << _INDEX_BITS) - 1))
    depth = np.where(empty, np.inf, (buffer >> _INDEX_BITS) * _DEPTH_QUANTUM)
    return RenderedLayer(depth=depth, surfel=surfel)

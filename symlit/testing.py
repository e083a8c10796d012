"""Synthetic inputs with known answers, and damaged files, shared by tests and benchmarks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

if TYPE_CHECKING:
    from symlit.geometry import Templates


def box_predictions(
    batch: int, num_points: int, noise_deg: float, seed: int, random_normals: bool = False
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Points on boxes (10 x 8 x 6 cm) in random poses, with point-wise predictions.

    On-plane points (within 2 mm of one of the 3 mid-planes) get confidence 0.9 and that
    plane's normal tilted by a random angle of about ``noise_deg``; others 0.1.

    Returns:
        points, confidence, normals, gt_normals (B, 3, 3), centre (B, 3).
    """
    generator = torch.Generator().manual_seed(seed)
    size = torch.tensor([0.10, 0.08, 0.06])
    face = torch.randint(0, 6, (batch, num_points), generator=generator)
    local = (torch.rand(batch, num_points, 3, generator=generator) - 0.5) * size
    axis, sign = face // 2, (face % 2) * 2 - 1
    local.scatter_(2, axis[..., None], (sign * 0.5)[..., None] * size[axis][..., None])
    rotation, _ = torch.linalg.qr(torch.randn(batch, 3, 3, generator=generator))
    centre = torch.tensor([0.05, -0.02, 0.8]).expand(batch, 3)
    points = local @ rotation.transpose(1, 2) + centre[:, None]
    gt_normals = rotation.transpose(1, 2)  # row k: the camera-frame normal of plane k
    distance = local.abs()
    on_plane = distance < 0.002
    nearest = torch.where(on_plane, distance, torch.ones_like(distance)).argmin(-1)
    normals = gt_normals[torch.arange(batch)[:, None], nearest]
    tangent = torch.randn(batch, num_points, 3, generator=generator)
    tangent = F.normalize(tangent - (tangent * normals).sum(-1, keepdim=True) * normals, dim=-1)
    angle = math.radians(noise_deg) * torch.randn(batch, num_points, 1, generator=generator)
    normals = normals * torch.cos(angle) + tangent * torch.sin(angle)
    if random_normals:
        normals = F.normalize(torch.randn(batch, num_points, 3, generator=generator), dim=-1)
    confidence = torch.where(on_plane.any(-1), 0.9, 0.1)
    return points, confidence, normals, gt_normals, centre


#: The ways :func:`corrupt` damages a file.
FAULTS = ("truncate", "zero-fill", "garbage", "delete", "wrong-dtype", "wrong-shape")


def corrupt(path: Path, how: str, seed: int = 0) -> None:
    """Damage ``path`` as a full disk, an interrupted copy or another tool would.

    Args:
        path: the file.
        how: ``truncate`` (cut to half), ``zero-fill`` (its second half zeroed, size
            kept), ``garbage`` (a block of random bytes in its middle, size kept),
            ``delete``, or for a ``.npy`` array ``wrong-dtype`` / ``wrong-shape`` (a valid
            array of another dtype or shape in its place).
        seed: seeds the garbage.
    """
    if how not in FAULTS:
        raise ValueError(f"how={how!r}: expected one of {FAULTS}")
    if how == "delete":
        path.unlink()
        return
    data = bytearray(path.read_bytes())
    if how == "truncate":
        path.write_bytes(bytes(data[: len(data) // 2]))
    elif how == "zero-fill":
        half = len(data) // 2
        path.write_bytes(bytes(data[:half]) + bytes(len(data) - half))
    elif how == "garbage":
        rng = np.random.default_rng(seed)
        size = max(1, min(4096, len(data) // 4))
        start = (len(data) - size) // 2
        data[start : start + size] = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        path.write_bytes(bytes(data))
    else:
        array = np.load(path)
        if how == "wrong-dtype":
            np.save(path, array.astype(np.float16 if array.dtype != np.float16 else np.float32))
        else:
            np.save(path, array.reshape(-1)[: max(1, array.size // 2)])


@dataclass(frozen=True)
class ShapeView:
    """One object z-buffered by a pinhole camera (:func:`shape_view`).

    Attributes:
        points: (N, 3) the object's back-projected pixels, camera frame, metres.
        depth_window: (S, S) its depth window (:func:`symlit.data.samples.depth_window`).
        intrinsics: (3, 3) the window's camera matrix.
        plane: (4,) the object's true symmetry plane, camera frame.
        template: its class model (:class:`symlit.geometry.Templates`, one row).
    """

    points: Tensor
    depth_window: Tensor
    intrinsics: Tensor
    plane: Tensor
    template: Templates


#: The camera of :func:`shape_view`: 640 x 480 pixels, 500 px focal length.
VIEW_INTRINSICS = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


def zbuffer(points: np.ndarray, intrinsics: np.ndarray, shape: tuple[int, int], background: float):
    """Depth (H, W) of points splatted as 3 x 3 pixel squares, nearest wins, over a wall at
    ``background`` metres, and the (H, W) mask of the pixels they cover."""
    pixels = points @ intrinsics.T
    cols = np.round(pixels[:, 0] / pixels[:, 2]).astype(int)
    rows = np.round(pixels[:, 1] / pixels[:, 2]).astype(int)
    depth = np.full(shape, np.inf)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            r, c = rows + dr, cols + dc
            inside = (r >= 0) & (r < shape[0]) & (c >= 0) & (c < shape[1])
            np.minimum.at(depth, (r[inside], c[inside]), points[inside, 2])
    mask = np.isfinite(depth)
    return np.where(mask, depth, background), mask


def mug_view(
    handle_deg: float, elevation_deg: float, distance: float = 0.6, template_points: int = 1000
) -> ShapeView:
    """The procedural mug (``synth.shapes``, 4 cm radius, 3 cm handle) standing upright
    ``distance`` metres in front of the camera and a wall at 1 m, seen from
    ``elevation_deg`` above; ``handle_deg`` turns its handle about its axis from straight
    behind the body (0: hidden) towards the camera's right (90: seen from the side, 180:
    in front). Its symmetry plane is the one through the handle."""
    turn = math.radians(handle_deg)
    handle = np.array([math.sin(turn), 0.0, math.cos(turn)])  # model x, camera frame
    up = np.array([0.0, -1.0, 0.0])  # model z
    rotation = np.stack([handle, np.cross(up, handle), up], axis=1)
    return shape_view("mug", rotation, elevation_deg, distance, template_points, 0.0)


def can_view(plane_offset: float, elevation_deg: float = 30.0, distance: float = 0.6) -> ShapeView:
    """The procedural soup can (``synth.shapes``) lying across the view, its axis along the
    camera's x, seen from ``elevation_deg`` above, with its annotated mid-plane
    ``plane_offset`` metres along its axis from the can's middle (as an annotation through
    a point model's centroid may put it: YCB-Video's tomato soup can's lies 8.4 mm off).
    Turned end over end, the can explains the view as well and poses that plane
    ``2 * plane_offset`` away."""
    axis = np.array([1.0, 0.0, 0.0])  # model z, camera frame
    up = np.array([0.0, -1.0, 0.0])  # model x
    rotation = np.stack([up, np.cross(axis, up), axis], axis=1)
    return shape_view("can_soup", rotation, elevation_deg, distance, 1000, plane_offset)


def shape_view(
    name: str,
    rotation: np.ndarray,
    elevation_deg: float,
    distance: float,
    template_points: int,
    plane_offset: float,
) -> ShapeView:
    """A procedural shape (``synth.shapes``) posed by ``rotation`` (model to camera), tilted
    ``elevation_deg`` towards the camera, ``distance`` metres in front of it and a wall at
    1 m; its template (``template_points`` of its surfels) and first symmetry plane, moved
    ``plane_offset`` metres along its normal."""
    from symlit.data.samples import depth_window
    from symlit.geometry import Templates, backproject
    from symlit.synth.shapes import procedural_library

    shape = next(shape for shape in procedural_library() if shape.name == name)
    surfels = shape.sample(0.0015)
    tilt = math.radians(elevation_deg)
    cos, sin = math.cos(tilt), math.sin(tilt)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, cos, -sin], [0.0, sin, cos]]) @ rotation
    centre = np.array([0.0, 0.0, distance])
    depth, mask = zbuffer(surfels.points @ rotation.T + centre, VIEW_INTRINSICS, (480, 640), 1.0)
    rows, cols = np.nonzero(mask)
    as_tensor = lambda array: torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32))  # noqa: E731
    points = backproject(
        as_tensor(cols), as_tensor(rows), as_tensor(depth[rows, cols]), as_tensor(VIEW_INTRINSICS)
    )
    window, camera = depth_window(depth, mask, VIEW_INTRINSICS, 64, 2.5)
    normal = shape.symmetry.normals[0]
    kept = np.random.default_rng(0).permutation(len(surfels.points))[:template_points]
    template = Templates(
        points=as_tensor(surfels.points[kept])[None],
        normals=as_tensor(surfels.normals[kept])[None],
        plane_normals=as_tensor(normal)[None, None],
        plane_points=as_tensor(plane_offset * normal)[None, None],
        plane_mask=torch.ones(1, 1, dtype=torch.bool),
    )
    camera_normal = as_tensor(rotation @ normal)
    plane_point = as_tensor(rotation @ (plane_offset * normal) + centre)
    plane = torch.cat([camera_normal, -(camera_normal @ plane_point)[None]])
    return ShapeView(points, as_tensor(window), as_tensor(camera), plane, template)

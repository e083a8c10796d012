"""Pinhole camera: back-projection of depth pixels and projection of points.

Pixel ``(u, v)`` is (column, row) with integer coordinates at pixel centres, as in the
YCB-Video toolbox and DenseFusion: ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``.
"""

from __future__ import annotations

import torch
from torch import Tensor


def _check_intrinsics(intrinsics: Tensor) -> None:
    if intrinsics.shape[-2:] != (3, 3):
        raise ValueError(f"intrinsics must have shape (*, 3, 3), got {tuple(intrinsics.shape)}")


def backproject(columns: Tensor, rows: Tensor, depth: Tensor, intrinsics: Tensor) -> Tensor:
    """Lift pixels with metric depth to camera-frame points.

    Args:
        columns: (*, N) pixel columns ``u``.
        rows: (*, N) pixel rows ``v``.
        depth: (*, N) depth along the optical axis, metres.
        intrinsics: (*, 3, 3) camera matrices ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.

    Returns:
        (*, N, 3) camera-frame points, metres.
    """
    _check_intrinsics(intrinsics)
    fx = intrinsics[..., 0, 0, None]
    fy = intrinsics[..., 1, 1, None]
    cx = intrinsics[..., 0, 2, None]
    cy = intrinsics[..., 1, 2, None]
    x = (columns - cx) * depth / fx
    y = (rows - cy) * depth / fy
    return torch.stack(torch.broadcast_tensors(x, y, depth), dim=-1)


def project(points: Tensor, intrinsics: Tensor) -> Tensor:
    """Project camera-frame points to continuous pixel coordinates ``(u, v)``.

    Args:
        points: (*, N, 3) camera-frame points, metres, ``z > 0``.
        intrinsics: (*, 3, 3) camera matrices.

    Returns:
        (*, N, 2) pixel coordinates ``(column, row)``; points with ``z <= 0`` give non-finite
        values.
    """
    _check_intrinsics(intrinsics)
    homogeneous = points @ intrinsics.transpose(-1, -2)
    return homogeneous[..., :2] / homogeneous[..., 2:]

"""Synthetic inputs with known answers, and damaged files, shared by tests and benchmarks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor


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

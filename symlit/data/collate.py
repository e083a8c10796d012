"""Batching samples of different crop sizes and plane counts.

- Planes are already padded to K_max per sample, with ``plane_mask`` marking real ones.
- Colour crops of different sizes are zero-padded at the bottom and right to the largest
  crop of the batch (zero is the mean colour after normalisation), and ``choose`` is
  re-indexed into the padded width, so ``rgb.flatten(2)[b, :, choose[b]]`` still gathers
  each point's pixel. ``crop_size`` holds each sample's unpadded (h, w). With
  ``data.crop_size`` set, all crops already share one size and nothing is padded.
- Samples that are None (frames skipped as unreadable) are dropped; a batch with none
  left is None.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import torch
from torch import Tensor

from symlit.data.meshes import LUMA
from symlit.data.samples import IMAGENET_MEAN, IMAGENET_STD, Sample

log = logging.getLogger(__name__)

_STACKED = (
    "points",
    "class_id",
    "plane_normals",
    "plane_points",
    "plane_mask",
    "circumference",
    "visible_circumference",
    "depth_window",
    "window_intrinsics",
    "axis",
    "axis_point",
    "has_axis",
    "model_pose",
    "occlusion",
    "valid_points",
)


def collate_samples(samples: Sequence[Sample | None]) -> dict[str, Tensor | list] | None:
    """Stack samples into a batch (see the module docstring for the layout).

    Returns:
        A dict with the :class:`Sample` keys stacked along a new batch dimension B, ``rgb``
        (B, 3, H_max, W_max), ``choose`` (B, N) into the padded crop, ``crop_size`` (B, 2),
        and ``frame`` / ``instance`` as lists; or None when every sample is None.
    """
    kept = [sample for sample in samples if sample is not None]
    if len(kept) < len(samples):
        log.warning("dropped %d unreadable sample(s) from a batch", len(samples) - len(kept))
    if not kept:
        return None
    batch: dict[str, Tensor | list] = {key: torch.stack([s[key] for s in kept]) for key in _STACKED}
    sizes = torch.tensor([s["rgb"].shape[1:] for s in kept], dtype=torch.int64)
    height, width = (int(v) for v in sizes.max(dim=0).values)
    rgb = kept[0]["rgb"].new_zeros((len(kept), 3, height, width))
    choose = []
    for b, sample in enumerate(kept):
        crop_height, crop_width = sample["rgb"].shape[1:]
        rgb[b, :, :crop_height, :crop_width] = sample["rgb"]
        rows, cols = sample["choose"] // crop_width, sample["choose"] % crop_width
        choose.append(rows * width + cols)
    batch["rgb"] = rgb
    batch["choose"] = torch.stack(choose)
    batch["crop_size"] = sizes
    batch["frame"] = [s["frame"] for s in kept]
    batch["instance"] = [s["instance"] for s in kept]
    return batch


def unnormalised(rgb: Tensor) -> Tensor:
    """Colours in [0, 1] of crops normalised by the ImageNet statistics, channels on
    dimension 1: (B, 3, ...) in, the same shape out."""
    shape = (1, 3) + (1,) * (rgb.dim() - 2)
    mean = torch.as_tensor(IMAGENET_MEAN, dtype=rgb.dtype, device=rgb.device).view(shape)
    std = torch.as_tensor(IMAGENET_STD, dtype=rgb.dtype, device=rgb.device).view(shape)
    return (rgb * std + mean).clamp(0, 1)


def point_grey(rgb: Tensor, choose: Tensor) -> Tensor:
    """Each point's grey level (in [0, 1], ITU-R BT.601 luma) at its pixel of a batch's
    normalised colour crops.

    Args:
        rgb: (B, 3, H, W) crops normalised by the ImageNet statistics (``batch["rgb"]``).
        choose: (B, N) each point's pixel in the flattened crop.

    Returns:
        (B, N) grey levels.
    """
    pixels = rgb.flatten(2).gather(2, choose[:, None].expand(-1, 3, -1))  # (B, 3, N)
    colour = unnormalised(pixels)
    luma = torch.as_tensor(LUMA, dtype=rgb.dtype, device=rgb.device)
    return (colour * luma[:, None]).sum(1)

"""The colour branch: a PSPNet-style CNN giving a per-pixel embedding (DenseFusion's).

A ResNet-like body (BasicBlocks; ResNet-18's layout at the paper's size) downsamples by 8,
a pyramid pooling module adds context, and upsampling stages bring the features back to
the crop's resolution. Written here: torchvision is not used and nothing is pretrained.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (ResNet's basic block)."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.shortcut = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride, bias=False),
                nn.BatchNorm2d(out_channels),
            )

    def forward(self, x: Tensor) -> Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + self.shortcut(x))


class PyramidPooling(nn.Module):
    """PSPNet's pyramid pooling: features pooled to several grid sizes, upsampled, joined."""

    def __init__(self, channels: int, out_channels: int, sizes: Sequence[int]) -> None:
        super().__init__()
        branch = max(channels // len(sizes), 8)
        self.stages = nn.ModuleList(
            nn.Sequential(nn.AdaptiveAvgPool2d(size), nn.Conv2d(channels, branch, 1, bias=False))
            for size in sizes
        )
        self.bottleneck = nn.Sequential(
            nn.Conv2d(channels + branch * len(sizes), out_channels, 1), nn.ReLU(inplace=True)
        )

    def forward(self, x: Tensor) -> Tensor:
        height, width = x.shape[-2:]
        pooled = [
            F.interpolate(stage(x), size=(height, width), mode="bilinear", align_corners=False)
            for stage in self.stages
        ]
        return self.bottleneck(torch.cat([x, *pooled], dim=1))


class PSPEmbedding(nn.Module):
    """Per-pixel colour embedding of an image crop.

    Args:
        stem_channels: channels of the first (stride 2) convolution.
        stage_channels: channels of the residual stages (the first keeps resolution, the
            next two halve it: total stride 8).
        blocks_per_stage: BasicBlocks per stage (2 for ResNet-18).
        psp_channels: channels after pyramid pooling.
        pool_sizes: pyramid grid sizes.
        embedding_dim: output channels per pixel (DenseFusion: 32).
    """

    def __init__(
        self,
        stem_channels: int = 64,
        stage_channels: Sequence[int] = (64, 128, 256),
        blocks_per_stage: int = 2,
        psp_channels: int = 256,
        pool_sizes: Sequence[int] = (1, 2, 3, 6),
        embedding_dim: int = 32,
    ) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, stem_channels, 7, 2, 3, bias=False),
            nn.BatchNorm2d(stem_channels),
            nn.ReLU(inplace=True),
        )
        stages, channels = [], stem_channels
        for index, out_channels in enumerate(stage_channels):
            stride = 1 if index == 0 else 2
            blocks = [BasicBlock(channels, out_channels, stride)]
            blocks += [BasicBlock(out_channels, out_channels) for _ in range(blocks_per_stage - 1)]
            stages.append(nn.Sequential(*blocks))
            channels = out_channels
        self.stages = nn.Sequential(*stages)
        self.psp = PyramidPooling(channels, psp_channels, pool_sizes)
        self.head = nn.Sequential(
            nn.Conv2d(psp_channels, psp_channels // 2, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(psp_channels // 2, embedding_dim, 1),
        )
        self.embedding_dim = embedding_dim

    def forward(self, rgb: Tensor, choose: Tensor) -> Tensor:
        """Embeddings of the chosen pixels.

        The head runs at 1/8 resolution; each chosen pixel's embedding is read by bilinear
        interpolation, which equals upsampling the map to full size and gathering, without
        computing the pixels that no point uses.

        Args:
            rgb: (B, 3, H, W) normalised crops.
            choose: (B, N) indices into the flattened H x W crop.

        Returns:
            (B, embedding_dim, N) per-point colour features.
        """
        # Channels-last images: oneDNN's convolutions (forward and backward) are faster on
        # them; the result is the same up to float rounding.
        image = rgb.contiguous(memory_format=torch.channels_last)
        features = self.head(self.psp(self.stages(self.stem(image))))
        return sample_pixels(features, choose, rgb.shape[-2:])


def sample_pixels(features: Tensor, choose: Tensor, image_size: Sequence[int]) -> Tensor:
    """Bilinearly read a low-resolution feature map at full-resolution pixel indices.

    Args:
        features: (B, C, h, w) features covering an (H, W) image.
        choose: (B, N) indices into the flattened (H, W) image.
        image_size: (H, W).

    Returns:
        (B, C, N) features at the pixel centres.
    """
    height, width = image_size
    rows = torch.div(choose, width, rounding_mode="floor").to(features.dtype)
    cols = (choose % width).to(features.dtype)
    # Normalised coordinates of pixel centres (align_corners=False convention).
    grid = torch.stack([(2 * cols + 1) / width - 1, (2 * rows + 1) / height - 1], dim=-1)
    sampled = F.grid_sample(
        features, grid[:, None], mode="bilinear", padding_mode="border", align_corners=False
    )
    return sampled[:, :, 0]

"""Training-time augmentation of samples: colour jitter, depth noise, point translation."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Augmentation:
    """Random perturbations applied to training samples only.

    Attributes:
        brightness: colour values scaled by a factor drawn from ``[1 - b, 1 + b]``.
        contrast: deviation from the crop's mean scaled by ``[1 - c, 1 + c]``.
        saturation: deviation from grey scaled by ``[1 - s, 1 + s]``.
        hue: hue shifted by up to ``+-hue`` of a full turn (0 to 0.5).
        depth_noise: standard deviation of Gaussian noise added to each chosen pixel's depth
            before back-projection, metres.
        translation_noise: the whole point cloud (and its ground-truth planes) is shifted by
            a vector drawn uniformly from ``[-t, t]^3``, metres (DenseFusion uses 0.03).
    """

    brightness: float
    contrast: float
    saturation: float
    hue: float
    depth_noise: float
    translation_noise: float

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "saturation", "depth_noise", "translation_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"augmentation {name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.hue <= 0.5:
            raise ValueError(f"augmentation hue must lie in [0, 0.5], got {self.hue}")

    def jitter_color(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Perturb an (H, W, 3) uint8 RGB image; returns a new uint8 image."""
        image = rgb.astype(np.float32)
        if self.brightness:
            image *= rng.uniform(1 - self.brightness, 1 + self.brightness)
        if self.contrast:
            mean = image.mean()
            image = (image - mean) * rng.uniform(1 - self.contrast, 1 + self.contrast) + mean
        if self.saturation:
            grey = image.mean(axis=-1, keepdims=True)
            factor = rng.uniform(1 - self.saturation, 1 + self.saturation)
            image = (image - grey) * factor + grey
        image = np.clip(image, 0, 255).astype(np.uint8)
        if self.hue:
            hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)  # OpenCV hue runs over 0..179
            shift = round(rng.uniform(-self.hue, self.hue) * 180)
            hsv[..., 0] = ((hsv[..., 0].astype(np.int32) + shift) % 180).astype(np.uint8)
            image = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
        return image

    def perturb_depth(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Add Gaussian noise to (N,) depths in metres."""
        if not self.depth_noise:
            return depth
        noise = rng.normal(0.0, self.depth_noise, size=depth.shape)
        return (depth + noise).astype(depth.dtype)

    def draw_translation(self, rng: np.random.Generator) -> np.ndarray:
        """A (3,) shift of the whole cloud, metres."""
        if not self.translation_noise:
            return np.zeros(3, dtype=np.float32)
        bound = self.translation_noise
        return rng.uniform(-bound, bound, size=3).astype(np.float32)

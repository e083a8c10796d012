"""Colour of textured surfaces under a light: texture lookup, lights, shading, backgrounds.

Colours are RGB floats in [0, 1] (linear in the 8-bit levels written). A texture is an
(H, W, 3) image; texture coordinate ``(u, v)`` is column ``u x W`` and row ``(1 - v) x H``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

#: Width of the sample maps handed to ``cv2.remap``.
_REMAP_COLUMNS = 1024


def texture_pyramid(texture: np.ndarray, levels: int = 6) -> list[np.ndarray]:
    """Float32 [0, 1] mip levels of an (H, W, 3) uint8 texture, full size first."""
    pyramid = [texture.astype(np.float32) / 255.0]
    while len(pyramid) < levels and min(pyramid[-1].shape[:2]) >= 8:
        pyramid.append(cv2.pyrDown(pyramid[-1]))
    return pyramid


def sample_bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N, C) bilinear samples of an (H, W, C) float32 image at (N, 2) texture
    coordinates, wrapping around its edges (a tiling texture)."""
    if len(uv) == 0:
        return np.zeros((0, image.shape[2]))
    height, width = image.shape[:2]
    count = len(uv)
    rows = -(-count // _REMAP_COLUMNS)  # remap's maps are images of under 2^15 rows
    maps = np.zeros((2, rows * _REMAP_COLUMNS), dtype=np.float32)
    # Wrapped into one tile first: remap's wrap border reaches only a tile beyond.
    maps[0, :count] = np.mod(uv[:, 0] * width - 0.5, width)
    maps[1, :count] = np.mod((1.0 - uv[:, 1]) * height - 0.5, height)
    map_x, map_y = (m.reshape(rows, _REMAP_COLUMNS) for m in maps)
    sampled = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return sampled.reshape(rows * _REMAP_COLUMNS, -1)[:count].astype(np.float64)


def sample_mipmapped(pyramid: list[np.ndarray], uv: np.ndarray, footprint: np.ndarray):
    """(N, 3) trilinear texture samples at (N, 2) coordinates; ``footprint`` (N,) is a
    pixel's extent in full-size texels (level ``log2`` of it; below 1, the full size)."""
    level = np.clip(np.log2(np.maximum(footprint, 1.0)), 0, len(pyramid) - 1)
    low = np.floor(level).astype(np.int64)
    weight = (level - low)[:, None]
    colour = np.zeros((len(uv), 3), dtype=np.float64)
    for k in np.unique(low):
        pick = low == k
        below = sample_bilinear(pyramid[k], uv[pick])
        above = sample_bilinear(pyramid[min(k + 1, len(pyramid) - 1)], uv[pick])
        colour[pick] = below * (1 - weight[pick]) + above * weight[pick]
    return colour


@dataclass(frozen=True)
class Light:
    """A directional light with ambient light, and the camera's exposure.

    Attributes:
        direction: (3,) unit vector towards the light, camera frame.
        color: (3,) RGB of the light (about 1).
        intensity: the directional light's strength.
        ambient: the ambient light's strength (same colour).
        specular: strength of the Blinn-Phong highlight.
        shininess: its exponent.
        exposure: gain on the whole image.
        white_balance: (3,) per-channel gains of the camera.
        shadow: share of the directional light a shadowed point loses (0 to 1).
    """

    direction: np.ndarray
    color: np.ndarray
    intensity: float
    ambient: float
    specular: float
    shininess: float
    exposure: float
    white_balance: np.ndarray
    shadow: float

    @classmethod
    def flat(cls) -> Light:
        """Ambient light only, gain 1: the colour is the albedo."""
        return cls(
            direction=np.array([0.0, 0.0, -1.0]),
            color=np.ones(3),
            intensity=0.0,
            ambient=1.0,
            specular=0.0,
            shininess=1.0,
            exposure=1.0,
            white_balance=np.ones(3),
            shadow=0.0,
        )


def sample_light(
    world_to_camera: np.ndarray,
    intensity: tuple[float, float],
    ambient: tuple[float, float],
    specular: tuple[float, float],
    exposure: tuple[float, float],
    color_jitter: float,
    white_balance_jitter: float,
    rng: np.random.Generator,
) -> Light:
    """A light from above the table (elevation 35 to 85 degrees, any azimuth), its
    strengths drawn from the ranges, colours about white within the jitters."""
    elevation = math.radians(rng.uniform(35, 85))
    azimuth = rng.uniform(0, 2 * math.pi)
    world = np.array(
        [
            math.cos(elevation) * math.cos(azimuth),
            math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
    )
    color = np.clip(1 + rng.normal(0, color_jitter, 3), 0.5, 1.5)
    balance = np.clip(1 + rng.normal(0, white_balance_jitter, 3), 0.5, 1.5)
    return Light(
        direction=world_to_camera @ world,
        color=color / color.mean(),
        intensity=rng.uniform(*intensity),
        ambient=rng.uniform(*ambient),
        specular=rng.uniform(*specular),
        shininess=float(np.exp(rng.uniform(math.log(8), math.log(80)))),
        exposure=rng.uniform(*exposure),
        white_balance=balance / balance.mean(),
        shadow=rng.uniform(0.6, 0.95),
    )


def shade(
    albedo: np.ndarray,
    normals: np.ndarray,
    view: np.ndarray,
    light: Light,
    shadowed: np.ndarray,
) -> np.ndarray:
    """(N, 3) colours of (N, 3) albedos with (N, 3) unit normals facing the camera, (N, 3)
    unit directions towards the camera and (N,) bool shadows (unclipped)."""
    direction = light.direction.astype(albedo.dtype)
    lit = light.intensity * (1.0 - light.shadow * shadowed.astype(albedo.dtype))
    diffuse = np.clip(normals @ direction, 0.0, None) * lit
    halfway = view + direction
    halfway /= np.maximum(np.sqrt(np.einsum("pc,pc->p", halfway, halfway)), 1e-12)[:, None]
    highlight = np.clip(np.einsum("pc,pc->p", normals, halfway), 0.0, None) ** light.shininess
    highlight = highlight * (light.specular * lit)
    gain = (light.color * light.exposure * light.white_balance).astype(albedo.dtype)
    return (albedo * (light.ambient + diffuse)[:, None] + highlight[:, None]) * gain


def procedural_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """An (size, size, 3) float32 tiling texture for a table top or floor: a random
    base colour with multi-scale noise, wood grain, speckle (carpet) or tiles."""
    kind = rng.choice(["noise", "wood", "speckle", "tiles"])
    grey = rng.uniform(0.2, 0.9)
    base = grey + rng.uniform(0.0, 0.35) * (rng.uniform(0.0, 1.0, 3) - 0.5)
    if rng.uniform() < 0.35:  # white and light grey tables are common
        base = np.full(3, rng.uniform(0.6, 0.95)) + rng.normal(0, 0.02, 3)
    field = np.zeros((size, size), dtype=np.float32)
    for octave in range(1, 6):
        cells = 2**octave
        noise = rng.normal(0, 1, (cells, cells)).astype(np.float32)
        noise = np.tile(noise, (2, 2))  # tiles seamlessly after the resize
        layer = cv2.resize(noise, (2 * size, 2 * size), interpolation=cv2.INTER_CUBIC)
        field += layer[size // 2 : size // 2 + size, size // 2 : size // 2 + size] / octave
    field /= max(float(field.std()), 1e-6)
    rows = np.arange(size)[:, None] / size
    if kind == "wood":
        rings = np.sin(2 * math.pi * (rng.integers(4, 14) * rows + 0.15 * field))
        shade_map = 0.85 + 0.12 * rings
    elif kind == "speckle":
        shade_map = 0.8 + 0.25 * np.clip(rng.normal(0, 1, (size, size)), -2, 2) / 2
        shade_map += 0.05 * field
    elif kind == "tiles":
        cols = np.arange(size)[None, :] / size
        count = int(rng.integers(2, 6))
        grout = (np.mod(rows * count, 1.0) < 0.04) | (np.mod(cols * count, 1.0) < 0.04)
        shade_map = np.where(grout, 0.6, 0.95) + 0.04 * field
    else:
        shade_map = 0.9 + rng.uniform(0.03, 0.12) * field
    texture = base[None, None, :] * shade_map[..., None]
    return np.clip(texture, 0.0, 1.0).astype(np.float32)

"""Digital twins of real frames: each frame of a YCB-layout list rendered anew from its own
``-meta.mat`` (poses, camera, depth factor) with the classes' textured meshes, on a
textured plane fitted to the frame's own background depth, into the same layout.

    python -m symlit.synth twin root=DIR frames=LIST out=DIR [meshes_root=DIR] [seed=S]

A twin differs from its real frame only in what the renderer makes of the scene, so
comparing a network on both (``benchmarks/twin_gap.py``) says where the gap between
renders and the sensor lies. Twins of frames measured on are for that diagnosis only:
never train on them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from symlit.data.ycb import DatasetError, Frame, read_frame, read_frame_list, resolve_list
from symlit.geometry import backproject
from symlit.progress import with_progress
from symlit.synth.generate import model_classes, render_meshes_of, write_classes, write_frame
from symlit.synth.mesh_frame import (
    RenderMesh,
    TexturedPlane,
    finish_frame,
    projector_position,
    render_meshes,
    sample_backdrop,
    scene_light,
)
from symlit.synth.scene import ObjectClass, RenderedFrame, SceneConfig

#: Background points within this distance of a candidate plane are its inliers, metres.
_PLANE_INLIER = 0.01


def fit_support_plane(
    depth: np.ndarray,
    label: np.ndarray,
    intrinsics: np.ndarray,
    rng: np.random.Generator,
    trials: int = 300,
    samples: int = 20000,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The dominant plane of a frame's unlabelled depth (the table), by RANSAC.

    Args:
        depth: (H, W) metres, 0 where missing.
        label: (H, W) class ids, 0 = background.
        intrinsics: (3, 3) camera matrix.

    Returns:
        normal: (3,) unit normal facing the camera, camera frame.
        point: (3,) a point on the plane (the inliers' centroid), metres.
        inliers: share of the background points within 1 cm of it.
    """
    rows, cols = np.nonzero((label == 0) & (depth > 0))
    if len(rows) < 100:
        raise DatasetError(
            f"the frame has {len(rows)} background pixels with depth; a support plane "
            "needs at least 100"
        )
    pick = rng.choice(len(rows), min(samples, len(rows)), replace=False)
    points = backproject(
        torch.from_numpy(cols[pick]).double(),
        torch.from_numpy(rows[pick]).double(),
        torch.from_numpy(depth[rows[pick], cols[pick]]).double(),
        torch.from_numpy(np.asarray(intrinsics, dtype=np.float64)),
    ).numpy()
    best_count, best = -1, None
    for _ in range(trials):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        length = np.linalg.norm(normal)
        if length < 1e-9:
            continue
        normal /= length
        count = int((np.abs((points - a) @ normal) < _PLANE_INLIER).sum())
        if count > best_count:
            best_count, best = count, (normal, a)
    normal, anchor = best
    inliers = points[np.abs((points - anchor) @ normal) < _PLANE_INLIER]
    centre = inliers.mean(0)
    _, _, vt = np.linalg.svd(inliers - centre, full_matrices=False)
    normal = vt[2] if vt[2] @ centre < 0 else -vt[2]  # towards the camera at the origin
    return normal, centre, len(inliers) / len(points)


def _plane_frame(normal: np.ndarray) -> np.ndarray:
    """A world-to-camera rotation whose world z is ``normal`` (camera frame)."""
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    x = np.cross(helper, normal)
    x /= np.linalg.norm(x)
    y = np.cross(normal, x)
    return np.stack([x, y, normal], 1)


def render_twin(
    classes: list[ObjectClass],
    meshes: list[RenderMesh],
    frame: Frame,
    config: SceneConfig,
    rng: np.random.Generator,
) -> RenderedFrame:
    """Render one real frame's objects (its meta's classes and poses, camera and image
    size) on its fitted support plane, with a backdrop and light drawn from ``rng``."""
    meta = frame.meta
    if meta.poses is None:
        raise DatasetError(f"{frame.frame_id}: a twin needs the frame's poses (meta.mat)")
    class_indices = [int(c) - 1 for c in meta.class_ids]
    normal, point, _ = fit_support_plane(frame.depth, frame.label, meta.intrinsics, rng)
    world_to_camera = _plane_frame(normal)
    # The plane's centre under the objects, so that its tiles and extent follow them.
    centre = meta.poses[:, :, 3].mean(0)
    centre = centre - ((centre - point) @ normal) * normal
    backdrop = sample_backdrop(rng)
    plane = TexturedPlane(
        centre,
        world_to_camera[:, 0],
        world_to_camera[:, 1],
        20.0,
        backdrop.table_texture,
        backdrop.table_tile,
    )
    height, width = frame.depth.shape
    config = dataclasses.replace(config, depth_factor=meta.depth_factor)
    light = scene_light(world_to_camera, config, rng)
    layers = render_meshes(
        [meshes[c] for c in class_indices],
        meta.poses,
        [plane],
        meta.intrinsics,
        height,
        width,
        light,
        projector_position(config),
    )
    return finish_frame(classes, class_indices, meta.poses, layers, meta.intrinsics, config, rng)


def render_twins(
    root: str | Path,
    frames: str | Path,
    out: str | Path,
    config: SceneConfig,
    models_root: str | Path,
    symmetries: str | Path,
    classes_file: str | Path,
    meshes_root: str | Path,
    seed: int = 0,
    progress: bool = True,
) -> list[str]:
    """Write the twin of every frame of the list ``frames`` (under ``root``) into ``out``
    in the YCB-Video layout (the classes, symmetries and models too, and the list as
    ``image_sets/<its name>``); returns the frame ids. Frame ``k`` of the list draws its
    backdrop, light and sensor noise from ``seed`` and ``k``."""
    root, out = Path(root), Path(out)
    listing = resolve_list(root, frames)
    frame_ids = read_frame_list(listing)
    if not frame_ids:
        raise DatasetError(f"{listing}: the frame list is empty (expected one frame id a line)")
    classes = model_classes(models_root, symmetries, classes_file, meshes_root)
    meshes = render_meshes_of(classes)
    out.mkdir(parents=True, exist_ok=True)
    write_classes(out, classes)
    shown = with_progress(frame_ids, f"Twins of {len(frame_ids)} frames", enabled=progress)
    for number, frame_id in enumerate(shown):
        frame = read_frame(root, frame_id, num_classes=len(classes))
        twin = render_twin(classes, meshes, frame, config, np.random.default_rng([seed, number]))
        stem = out / frame_id
        stem.parent.mkdir(parents=True, exist_ok=True)
        write_frame(stem, twin, frame.meta.depth_factor, png_compression=1)
    (out / "image_sets").mkdir(exist_ok=True)
    (out / "image_sets" / listing.name).write_text(
        "".join(f"{frame_id}\n" for frame_id in frame_ids)
    )
    return frame_ids

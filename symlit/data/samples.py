"""From a frame to per-instance ground truth and network samples (DESIGN.md section 1).

One sample is one object instance in one frame: N pixels of the object (its label value
and depth > 0) back-projected with the frame's own intrinsics, a DenseFusion-style colour
crop with the indices (``choose``) of those pixels inside it, and the instance's
ground-truth planes, occlusion degree and plane circumferences in the camera frame.
YCB-Video labels hold class ids, so a frame has at most one instance per class; the
instance mask of a plain RGB-D frame (:mod:`symlit.data.rgbd`) numbers its instances instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypedDict

import cv2
import numpy as np
import torch
from torch import Tensor

from symlit.data.augment import Augmentation
from symlit.data.objects import ObjectModel
from symlit.data.ycb import MAX_PLANES, Frame
from symlit.errors import is_integer, is_number, require
from symlit.geometry import (
    backproject,
    occlusion_degree,
    pose_planes,
    transform_points,
    visible_circumference,
    visible_points,
)

#: DenseFusion's crop sizes: a box side is grown to the next size of this ladder (pixels).
CROP_LADDER = (40, 80, 120, 160, 200, 240, 280, 320, 360, 400, 440, 480, 520, 560, 600, 640, 680)
#: Colour normalisation of the CNN input (ImageNet statistics, RGB in [0, 1]).
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


@dataclass(frozen=True)
class SampleConfig:
    """How samples are cut from frames.

    Attributes:
        num_points: N, points per sample (wrapped when the object has fewer pixels).
        min_valid_pixels: instances with fewer valid pixels are skipped.
        visibility_tolerance: a posed model point is visible when the measured depth at its
            pixel is within this distance of its own depth, metres.
        depth_window: side of the depth window each sample carries, pixels (see
            :func:`depth_window`).
        depth_window_scale: the window covers this many times the instance's box side.
        crop_size: None keeps DenseFusion's crop (side from :data:`CROP_LADDER`); an integer
            resizes every crop to ``crop_size x crop_size`` pixels.
        depth_gap: None keeps every labelled pixel with depth; a distance (metres) drops the
            pixels cut off from the instance's bulk by a depth jump larger than it (labels
            that bleed onto the background or an occluder: :func:`depth_bulk`).
        whole_label_classes: class ids whose instances keep every labelled pixel whatever
            ``depth_gap``: the classes whose model the inference registers to the view,
            which registers best to the whole label (docs/results.md).
    """

    num_points: int
    min_valid_pixels: int
    visibility_tolerance: float
    depth_window: int
    depth_window_scale: float
    crop_size: int | None = None
    depth_gap: float | None = None
    whole_label_classes: frozenset[int] = frozenset()

    def __post_init__(self) -> None:
        for key in ("num_points", "min_valid_pixels", "depth_window"):
            value = getattr(self, key)
            require(is_integer(value) and value >= 1, f"data.{key}", value, "an integer >= 1")
        for key in ("visibility_tolerance", "depth_window_scale"):
            value = getattr(self, key)
            require(is_number(value) and value > 0, f"data.{key}", value, "a number > 0")
        require(
            self.crop_size is None or (is_integer(self.crop_size) and self.crop_size >= 8),
            "data.crop_size",
            self.crop_size,
            "null or an integer >= 8 (pixels)",
        )
        require(
            self.depth_gap is None or (is_number(self.depth_gap) and self.depth_gap > 0),
            "data.depth_gap",
            self.depth_gap,
            "null or a distance > 0 (metres)",
        )


class Sample(TypedDict):
    """One instance, camera frame, metres. K_max = :data:`MAX_PLANES` planes, padded."""

    points: Tensor  # (N, 3) float32
    rgb: Tensor  # (3, h, w) float32, ImageNet-normalised crop
    choose: Tensor  # (N,) int64 index of each point's pixel in the flattened crop
    class_id: Tensor  # () int64, 1-based (0: unknown, frames without annotation)
    plane_normals: Tensor  # (K_max, 3) float32 unit, zeros where padded
    plane_points: Tensor  # (K_max, 3) float32
    plane_mask: Tensor  # (K_max,) bool, True for real planes
    circumference: Tensor  # (K_max,) float32 metres
    visible_circumference: Tensor  # (K_max,) float32 metres
    depth_window: Tensor  # (S, S) float32 metres around the instance, 0 = no reading
    window_intrinsics: Tensor  # (3, 3) float32 camera matrix of depth_window
    axis: Tensor  # (3,) float32 unit rotation axis, zeros if none ...
    axis_point: Tensor  # (3,) float32 ... through this point, zeros if none
    has_axis: Tensor  # () bool
    model_pose: Tensor  # (3, 4) float32 [R | t] model to camera (t moved with the points)
    occlusion: Tensor  # () float32 in [0, 1]
    valid_points: Tensor  # () int64 number of valid pixels of the instance
    frame: str  # root-relative frame id
    instance: int  # index of the instance in the frame's meta file


@dataclass
class InstanceAnnotation:
    """Ground truth of one instance, camera frame.

    Attributes:
        class_id: 1-based class id.
        valid_pixels: pixels with the instance's label and a depth reading.
        occlusion: share of the model's points the camera does not see, [0, 1].
        plane_normals: (K, 3) unit normals ``R n``.
        plane_points: (K, 3) points ``R c + t``, metres.
        circumference: (K,) full cut of each plane through the model, metres.
        visible_circumference: (K,) the seen part of that cut, metres.
        axis: (3,) rotation axis ``R a``, or None ...
        axis_point: (3,) ... through ``R c + t``, metres, or None.
        pose: (3, 4) ``[R | t]``, model frame to camera frame, metres; NaN where unknown.
    """

    class_id: int
    valid_pixels: int
    occlusion: float
    plane_normals: Tensor
    plane_points: Tensor
    circumference: Tensor
    visible_circumference: Tensor
    axis: Tensor | None
    axis_point: Tensor | None
    pose: Tensor


def instance_mask(frame: Frame, instance: int) -> np.ndarray:
    """(H, W) bool: the pixels labelled as ``instance`` (an index into ``frame.meta``)."""
    return frame.label == frame.meta.label_value(instance)


def depth_bulk(mask: np.ndarray, depth: np.ndarray, gap: float) -> np.ndarray:
    """(H, W) bool: the pixels of ``mask`` whose depths (metres) reach the median's without
    a jump larger than ``gap`` between consecutive sorted depths. Labels drawn from
    annotated poses bleed a pixel or two over the object's outline, onto the background
    behind it or an occluder in front: a real_val instance has 2.5 % such pixels (a median;
    docs/results.md), cut off from the object by the jump in depth at its outline."""
    values = np.sort(depth[mask])
    if values.size < 2:
        return mask
    middle = np.median(values)
    jumps = np.diff(values) > gap
    above = np.flatnonzero(jumps & (values[:-1] >= middle))
    below = np.flatnonzero(jumps & (values[1:] <= middle))
    upper = values[above[0]] if above.size else np.inf
    lower = values[below[-1] + 1] if below.size else -np.inf
    return mask & (depth >= lower) & (depth <= upper)


def valid_pixel_mask(frame: Frame, instance: int) -> np.ndarray:
    """(H, W) bool: the pixels of ``instance`` with a depth reading."""
    return instance_mask(frame, instance) & (frame.depth > 0)


def annotate_instance(
    frame: Frame, instance: int, model: ObjectModel, visibility_tolerance: float
) -> InstanceAnnotation:
    """Pose the model's planes into the frame and measure the instance's visibility.

    Args:
        frame: the frame (colour not needed).
        instance: index of the instance in ``frame.meta``.
        model: the instance's class model.
        visibility_tolerance: depth tolerance of a visible model point, metres.
    """
    class_id = int(frame.meta.class_ids[instance])
    if frame.meta.poses is None:
        raise ValueError(f"{frame.frame_id}: no poses, so no ground truth to work out")
    pose = torch.as_tensor(frame.meta.poses[instance], dtype=torch.float32)
    rotation, translation = pose[:, :3], pose[:, 3]
    posed_model = transform_points(model.points, rotation, translation)
    visible = visible_points(
        posed_model[None],
        torch.from_numpy(frame.label),
        torch.from_numpy(frame.depth),
        torch.tensor([frame.meta.label_value(instance)]),
        torch.as_tensor(frame.meta.intrinsics),
        visibility_tolerance,
    )[0]
    normals, points = pose_planes(model.plane_normals, model.plane_points, rotation, translation)
    axis = axis_point = None
    if model.axis is not None:  # a line poses like a plane: R a through R c + t
        axes, axis_points = pose_planes(model.axis[None], model.center[None], rotation, translation)
        axis, axis_point = axes[0], axis_points[0]
    return InstanceAnnotation(
        class_id=class_id,
        valid_pixels=int(valid_pixel_mask(frame, instance).sum()),
        occlusion=float(occlusion_degree(visible)),
        plane_normals=normals,
        plane_points=points,
        circumference=model.circumference,
        visible_circumference=visible_circumference(
            model.circumference, model.near_plane, visible.expand_as(model.near_plane)
        ),
        axis=axis,
        axis_point=axis_point,
        pose=pose,
    )


def unannotated_instance(frame: Frame, instance: int) -> InstanceAnnotation:
    """An instance of a frame without ground truth: its class id (0 if unknown) and
    pixel count, no planes, no axis, occlusion NaN (unknown)."""
    empty = torch.zeros(0, 3)
    return InstanceAnnotation(
        class_id=int(frame.meta.class_ids[instance]),
        valid_pixels=int(valid_pixel_mask(frame, instance).sum()),
        occlusion=float("nan"),
        plane_normals=empty,
        plane_points=empty,
        circumference=torch.zeros(0),
        visible_circumference=torch.zeros(0),
        axis=None,
        axis_point=None,
        pose=torch.full((3, 4), float("nan")),
    )


def observed_points(frame: Frame, instance: int) -> Tensor:
    """Every valid pixel of an instance back-projected: (V, 3) float32, camera frame, metres."""
    rows, cols = np.nonzero(valid_pixel_mask(frame, instance))
    return backproject(
        torch.from_numpy(cols.astype(np.float32)),
        torch.from_numpy(rows.astype(np.float32)),
        torch.from_numpy(frame.depth[rows, cols].astype(np.float32)),
        torch.as_tensor(frame.meta.intrinsics, dtype=torch.float32),
    )


def densefusion_bbox(
    mask: np.ndarray, ladder: tuple[int, ...] = CROP_LADDER
) -> tuple[int, int, int, int]:
    """DenseFusion's crop box around a mask: each side grown to the next ladder size.

    The box is centred on the mask's bounding box and shifted back inside the image.

    Args:
        mask: (H, W) bool, at least one True pixel.
        ladder: increasing allowed side lengths, pixels.

    Returns:
        ``(row_min, row_max, col_min, col_max)``, half-open.
    """
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        raise ValueError("densefusion_bbox needs a mask with at least one pixel")
    height, width = mask.shape
    boxes = []
    for low, high, size in ((rows[0], rows[-1] + 1, height), (cols[0], cols[-1] + 1, width)):
        side = min(next((step for step in ladder if step >= high - low), ladder[-1]), size)
        start = (int(low) + int(high)) // 2 - side // 2
        start = min(max(start, 0), size - side)
        boxes.append((start, start + side))
    (row_min, row_max), (col_min, col_max) = boxes
    return row_min, row_max, col_min, col_max


def depth_window(
    depth: np.ndarray, mask: np.ndarray, intrinsics: np.ndarray, size: int, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """The depth around an instance, resampled to ``size x size`` pixels (nearest).

    The window is the square of side ``scale`` times the larger side of the mask's box
    (at least ``size``) centred on it; pixels outside the image read 0 (no reading). The
    returned camera matrix projects camera-frame points into the window's pixels, so the
    free-space test of mirrored points (:func:`symlit.geometry.free_space_violations`)
    sees the object's surroundings without carrying the whole frame.

    Args:
        depth: (H, W) metres, 0 where missing.
        mask: (H, W) bool, the instance's pixels (at least one).
        intrinsics: (3, 3) the frame's camera matrix.
        size: window side, pixels.
        scale: window side over the box side.

    Returns:
        window (size, size) float32 metres and its (3, 3) float32 camera matrix.
    """
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    side = max(scale * max(rows[-1] - rows[0] + 1, cols[-1] - cols[0] + 1), size)
    step = side / size  # source pixels per window pixel
    row0 = 0.5 * (rows[0] + rows[-1]) - 0.5 * side + 0.5 * step
    col0 = 0.5 * (cols[0] + cols[-1]) - 0.5 * side + 0.5 * step
    source_rows = np.round(row0 + step * np.arange(size)).astype(np.int64)
    source_cols = np.round(col0 + step * np.arange(size)).astype(np.int64)
    height, width = depth.shape
    inside = ((source_rows >= 0) & (source_rows < height))[:, None] & (
        (source_cols >= 0) & (source_cols < width)
    )[None]
    window = depth[source_rows.clip(0, height - 1)][:, source_cols.clip(0, width - 1)]
    window = np.where(inside, window, 0.0).astype(np.float32)
    # Window pixel j sits at source pixel col0 + step j: u_window = (u - col0) / step.
    camera = np.asarray(intrinsics, dtype=np.float64).copy()
    camera[0] = camera[0] / step
    camera[1] = camera[1] / step
    camera[0, 2] -= col0 / step
    camera[1, 2] -= row0 / step
    return window, camera.astype(np.float32)


def choose_indices(num_valid: int, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """Pick ``num_points`` of ``num_valid`` items: distinct at random, or all, wrapped.

    Returns:
        (num_points,) int64 indices into the valid items.
    """
    if num_valid < 1:
        raise ValueError("choose_indices needs at least one valid item")
    if num_valid >= num_points:
        return np.sort(rng.choice(num_valid, size=num_points, replace=False)).astype(np.int64)
    return np.resize(np.arange(num_valid, dtype=np.int64), num_points)


def pad_planes(values: Tensor) -> Tensor:
    """Per-plane values (K, *) zero-padded to (K_max, *) float32."""
    padded = torch.zeros((MAX_PLANES, *values.shape[1:]), dtype=torch.float32)
    padded[: values.shape[0]] = values
    return padded


def plane_mask(count: int) -> Tensor:
    """(K_max,) bool: True for the first ``count`` (real) planes."""
    return torch.arange(MAX_PLANES) < count


@dataclass(frozen=True)
class PreparedInstance:
    """The part of an instance's samples that is the same in every epoch.

    Everything a sample takes from its frame: the instance's valid pixels inside its crop,
    the crop (resized when ``crop_size`` is set), the depth window and the ground truth.
    :func:`draw_sample` adds the random part (point choice, noise, shift, colour jitter).

    Attributes:
        frame: root-relative frame id.
        instance: index of the instance in the frame's meta file.
        rows, cols: (V,) int32 image pixel of each valid pixel of the crop, in the crop's
            row-major order.
        depth: (V,) float32 depth of those pixels, metres.
        box: ``(row_min, col_min, height, width)`` of the crop in the image, pixels.
        crop: (h, w, 3) uint8 RGB (the box resized to ``crop_size`` when that is set).
        intrinsics: (3, 3) float32 camera matrix of the frame.
        depth_window: (S, S) float32 metres; window_intrinsics: its (3, 3) camera matrix.
        annotation: the instance's ground truth.
    """

    frame: str
    instance: int
    rows: np.ndarray
    cols: np.ndarray
    depth: np.ndarray
    box: tuple[int, int, int, int]
    crop: np.ndarray
    intrinsics: np.ndarray
    depth_window: np.ndarray
    window_intrinsics: np.ndarray
    annotation: InstanceAnnotation


def prepare_instance(
    frame: Frame,
    instance: int,
    model: ObjectModel | None,
    config: SampleConfig,
    annotation: InstanceAnnotation | None = None,
) -> PreparedInstance:
    """Cut the fixed part of one instance's samples from a frame (colour must be loaded).

    Args:
        frame: the frame.
        instance: index of the instance in ``frame.meta``.
        model: the instance's class model (needed only without ``annotation``).
        config: sampling options.
        annotation: the instance's :func:`annotate_instance` (or
            :func:`unannotated_instance`), if already worked out.
    """
    if frame.color is None:
        raise ValueError(f"{frame.frame_id}: preparing a sample needs the colour image")
    if annotation is None:
        if model is None:
            raise ValueError("prepare_instance needs the class model or the annotation")
        annotation = annotate_instance(frame, instance, model, config.visibility_tolerance)
    if annotation.valid_pixels == 0:
        raise ValueError(
            f"{frame.frame_id}: instance {instance} (class {annotation.class_id}) has no pixels"
        )
    pixels = instance_mask(frame, instance)
    valid = pixels & (frame.depth > 0)
    if config.depth_gap is not None and annotation.class_id not in config.whole_label_classes:
        valid = depth_bulk(valid, frame.depth, config.depth_gap)
    row_min, row_max, col_min, col_max = densefusion_bbox(pixels)
    crop_rows, crop_cols = np.nonzero(valid[row_min:row_max, col_min:col_max])
    crop = np.ascontiguousarray(frame.color[row_min:row_max, col_min:col_max])
    if config.crop_size is not None:
        size = config.crop_size
        crop = cv2.resize(crop, (size, size), interpolation=cv2.INTER_LINEAR)
    window, window_camera = depth_window(
        frame.depth,
        pixels,
        frame.meta.intrinsics,
        config.depth_window,
        config.depth_window_scale,
    )
    return PreparedInstance(
        frame=frame.frame_id,
        instance=instance,
        rows=(crop_rows + row_min).astype(np.int32),
        cols=(crop_cols + col_min).astype(np.int32),
        depth=frame.depth[crop_rows + row_min, crop_cols + col_min].astype(np.float32),
        box=(row_min, col_min, row_max - row_min, col_max - col_min),
        crop=crop,
        intrinsics=np.asarray(frame.meta.intrinsics, dtype=np.float32),
        depth_window=window,
        window_intrinsics=window_camera,
        annotation=annotation,
    )


def draw_sample(
    prepared: PreparedInstance,
    num_points: int,
    rng: np.random.Generator,
    augmentation: Augmentation | None = None,
) -> Sample:
    """One sample of a prepared instance: ``num_points`` of its pixels, back-projected,
    with the augmentation's noise, shift and colour jitter drawn from ``rng``."""
    picked = choose_indices(prepared.depth.size, num_points, rng)
    rows, cols, depth = prepared.rows[picked], prepared.cols[picked], prepared.depth[picked]
    translation = np.zeros(3, dtype=np.float32)
    if augmentation is not None:
        depth = augmentation.perturb_depth(depth, rng)
        translation = augmentation.draw_translation(rng)
    points = backproject(
        torch.from_numpy(cols.astype(np.float32)),
        torch.from_numpy(rows.astype(np.float32)),
        torch.from_numpy(depth.astype(np.float32)),
        torch.from_numpy(prepared.intrinsics),
    ) + torch.from_numpy(translation)
    # Each point's pixel in the crop, scaled like the crop when it was resized.
    row_min, col_min, box_height, box_width = prepared.box
    height, width = prepared.crop.shape[:2]
    choose = ((rows - row_min) * height // box_height) * width + (
        cols - col_min
    ) * width // box_width
    crop = prepared.crop
    if augmentation is not None:
        crop = augmentation.jitter_color(crop, rng)
    rgb = (crop.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    annotation = prepared.annotation
    has_axis = annotation.axis is not None
    return Sample(
        points=points.to(torch.float32),
        rgb=torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))),
        choose=torch.from_numpy(choose.astype(np.int64)),
        class_id=torch.tensor(annotation.class_id, dtype=torch.int64),
        plane_normals=pad_planes(annotation.plane_normals),
        plane_points=pad_planes(annotation.plane_points + torch.from_numpy(translation)),
        plane_mask=plane_mask(annotation.plane_normals.shape[0]),
        circumference=pad_planes(annotation.circumference),
        visible_circumference=pad_planes(annotation.visible_circumference),
        depth_window=torch.from_numpy(np.array(prepared.depth_window, dtype=np.float32)),
        window_intrinsics=torch.from_numpy(np.array(prepared.window_intrinsics, np.float32)),
        axis=annotation.axis.to(torch.float32) if has_axis else torch.zeros(3),
        axis_point=(
            annotation.axis_point.to(torch.float32) + torch.from_numpy(translation)
            if has_axis
            else torch.zeros(3)
        ),
        has_axis=torch.tensor(has_axis),
        model_pose=torch.cat(
            [
                annotation.pose[:, :3],
                annotation.pose[:, 3:] + torch.from_numpy(translation)[:, None],
            ],
            dim=1,
        ).to(torch.float32),
        occlusion=torch.tensor(annotation.occlusion, dtype=torch.float32),
        valid_points=torch.tensor(annotation.valid_pixels, dtype=torch.int64),
        frame=prepared.frame,
        instance=prepared.instance,
    )


def build_sample(
    frame: Frame,
    instance: int,
    model: ObjectModel,
    config: SampleConfig,
    rng: np.random.Generator,
    augmentation: Augmentation | None = None,
    annotation: InstanceAnnotation | None = None,
) -> Sample:
    """Cut one instance's training sample from a frame (colour must be loaded):
    :func:`prepare_instance` then :func:`draw_sample`.

    Args:
        frame: the frame.
        instance: index of the instance in ``frame.meta``.
        model: the instance's class model.
        config: sampling options.
        rng: source of randomness for point choice and augmentation.
        augmentation: training-time perturbations, or None.
        annotation: the instance's :func:`annotate_instance`, if already worked out.
    """
    prepared = prepare_instance(frame, instance, model, config, annotation)
    return draw_sample(prepared, config.num_points, rng, augmentation)

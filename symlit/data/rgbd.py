"""A plain RGB-D frame with an instance mask from any segmenter, as a :class:`Frame`.

The mask is a single-channel integer image: value k > 0 marks instance k, 0 the
background. The depth is a 16-bit image in ``depth_scale`` units per metre (1000 for
millimetres) or a float image (TIFF, EXR or ``.npy``) in metres; 0 or a non-finite value
means no reading. Every reader raises :class:`DatasetError` naming the file and what was
expected.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from symlit.data.ycb import DatasetError, Frame, FrameMeta, MissingFileError, read_image

log = logging.getLogger(__name__)


def _image(path: Path, flags: int, what: str) -> np.ndarray:
    """:func:`symlit.data.ycb.read_image`, and ``.npy`` arrays."""
    if path.suffix != ".npy":
        return read_image(path, flags, what)
    if not path.is_file():
        raise MissingFileError(f"{path}: file not found (expected {what})")
    try:
        return np.load(path)
    except (OSError, ValueError) as error:
        raise DatasetError(f"{path}: cannot be read as a NumPy array (expected {what})") from error


def read_depth(path: str | Path, depth_scale: float | None) -> np.ndarray:
    """(H, W) float32 metres, 0 where there is no reading.

    Args:
        path: a 16-bit image (PNG, TIFF) in ``depth_scale`` units per metre, or a float
            image (TIFF, EXR, ``.npy``) in metres.
        depth_scale: units per metre of a 16-bit depth; ignored for float depth.
    """
    path = Path(path)
    what = "a single-channel 16-bit depth image or float depth in metres"
    raw = _image(path, cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH, what)
    if raw.ndim != 2:
        raise DatasetError(f"{path}: expected {what}, got shape {raw.shape}")
    if raw.dtype == np.uint16:
        if depth_scale is None or not depth_scale > 0:
            raise DatasetError(
                f"{path}: a 16-bit depth needs depth_scale (units per metre, e.g. 1000 for "
                f"millimetres), got {depth_scale}"
            )
        return raw.astype(np.float32) / np.float32(depth_scale)
    if raw.dtype not in (np.float32, np.float64):
        raise DatasetError(f"{path}: expected {what}, got {raw.dtype}")
    depth = raw.astype(np.float32)
    missing = ~np.isfinite(depth)
    if missing.any():
        log.info("%s: %d non-finite depth values read as no reading", path, int(missing.sum()))
        depth[missing] = 0.0
    if (depth < 0).any():
        raise DatasetError(f"{path}: negative depth values (expected metres >= 0)")
    if depth.max(initial=0.0) > 100.0:
        raise DatasetError(
            f"{path}: float depth up to {depth.max():.0f}, expected metres (a 16-bit image is "
            "read with depth_scale)"
        )
    return depth


def camera_matrix(intrinsics: Sequence[float] | None) -> np.ndarray:
    """(3, 3) float64 camera matrix from ``[fx, fy, cx, cy]`` (pixels)."""
    if intrinsics is None:
        raise DatasetError("intrinsics: missing (expected [fx, fy, cx, cy] in pixels)")
    values = [float(v) for v in intrinsics]
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise DatasetError(f"intrinsics: expected 4 finite numbers [fx, fy, cx, cy], got {values}")
    fx, fy, cx, cy = values
    if not (fx > 0 and fy > 0):
        raise DatasetError(f"intrinsics: focal lengths must be > 0, got fx={fx}, fy={fy}")
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def read_rgbd_frame(
    color: str | Path,
    depth: str | Path,
    mask: str | Path,
    intrinsics: Sequence[float] | None,
    depth_scale: float | None,
    class_ids: Sequence[int] | None = None,
    frame_id: str | None = None,
) -> Frame:
    """Read a colour image, its depth and an instance mask into a :class:`Frame`.

    Args:
        color: 8-bit colour image (as OpenCV reads it).
        depth: see :func:`read_depth`.
        mask: single-channel integer image, value k = instance k, 0 = background.
        intrinsics: ``[fx, fy, cx, cy]`` of the depth and colour images, pixels.
        depth_scale: units per metre of a 16-bit depth.
        class_ids: class id of instance k at position k - 1, or None (class 0, unknown).
        frame_id: the frame's id in predictions (default: the colour file's stem).

    Returns:
        the frame: one instance per mask value present, in increasing order, without
        poses; the meta's ``label_values`` hold the mask values.
    """
    color, depth, mask = Path(color), Path(depth), Path(mask)
    camera = camera_matrix(intrinsics)
    depth_image = read_depth(depth, depth_scale)
    labels = _image(mask, cv2.IMREAD_UNCHANGED, "a single-channel integer instance mask")
    if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise DatasetError(
            f"{mask}: expected a single-channel integer instance mask, got {labels.dtype} "
            f"with shape {labels.shape}"
        )
    if labels.shape != depth_image.shape:
        raise DatasetError(
            f"{mask}: size {labels.shape} differs from the depth's {depth_image.shape} ({depth})"
        )
    bgr = _image(color, cv2.IMREAD_COLOR, "an 8-bit colour image")
    if bgr.shape[:2] != depth_image.shape:
        raise DatasetError(
            f"{color}: size {bgr.shape[:2]} differs from the depth's {depth_image.shape} ({depth})"
        )
    values = np.unique(labels)
    values = values[values > 0].astype(np.int64)
    if values.size == 0:
        raise DatasetError(f"{mask}: no instance (every pixel is 0; expected values k > 0)")
    if class_ids is None:
        classes = np.zeros_like(values)
    else:
        table = [int(c) for c in class_ids]
        if len(table) < values.max():
            raise DatasetError(
                f"class_ids: {len(table)} given, but {mask} numbers instances up to "
                f"{values.max()} (expected one class id per mask value, k - 1 for value k)"
            )
        classes = np.array([table[k - 1] for k in values], dtype=np.int64)
    meta = FrameMeta(
        class_ids=classes,
        poses=None,
        intrinsics=camera,
        depth_factor=float(depth_scale) if depth_scale else 1.0,
        label_values=values,
    )
    return Frame(
        frame_id=frame_id or color.stem.removesuffix("-color"),
        color=bgr[..., ::-1],
        depth=depth_image,
        label=labels,
        meta=meta,
    )

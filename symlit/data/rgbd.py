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
from symlit.errors import InputError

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


_DEPTH = "a single-channel 16-bit depth image or float depth in metres"


def depth_metres(raw: np.ndarray, depth_scale: float | None, source: str) -> np.ndarray:
    """(H, W) float32 metres, 0 where there is no reading, from a 16-bit depth in
    ``depth_scale`` units per metre or a float depth in metres; ``source`` (a file or an
    argument) is named in errors."""
    if raw.ndim != 2:
        raise InputError(f"{source}: expected {_DEPTH}, got shape {raw.shape}")
    if raw.dtype == np.uint16:
        if depth_scale is None or not depth_scale > 0:
            raise InputError(
                f"{source}: a 16-bit depth needs depth_scale (units per metre, e.g. 1000 for "
                f"millimetres), got {depth_scale}"
            )
        return raw.astype(np.float32) / np.float32(depth_scale)
    if raw.dtype not in (np.float32, np.float64):
        raise InputError(f"{source}: expected {_DEPTH}, got {raw.dtype}")
    depth = raw.astype(np.float32)
    missing = ~np.isfinite(depth)
    if missing.any():
        log.info("%s: %d non-finite depth values read as no reading", source, int(missing.sum()))
        depth[missing] = 0.0
    if (depth < 0).any():
        raise InputError(f"{source}: negative depth values (expected metres >= 0)")
    if depth.max(initial=0.0) > 100.0:
        raise InputError(
            f"{source}: float depth up to {depth.max():.0f}, expected metres (a 16-bit depth "
            "is read with depth_scale)"
        )
    return depth


def camera_matrix(intrinsics: Sequence[float] | np.ndarray | None) -> np.ndarray:
    """(3, 3) float64 camera matrix from ``[fx, fy, cx, cy]`` or a (3, 3) matrix (pixels)."""
    if intrinsics is None:
        raise InputError("intrinsics: missing (expected [fx, fy, cx, cy] in pixels)")
    if isinstance(intrinsics, np.ndarray) and intrinsics.shape == (3, 3):
        matrix = intrinsics.astype(np.float64)
        if not np.isfinite(matrix).all():
            raise InputError(f"intrinsics: expected finite numbers, got {matrix.tolist()}")
        values = [matrix[0, 0], matrix[1, 1], matrix[0, 2], matrix[1, 2]]
    else:
        try:
            values = [float(v) for v in intrinsics]
        except (TypeError, ValueError) as error:
            raise InputError(
                f"intrinsics: expected 4 numbers [fx, fy, cx, cy], got {intrinsics!r}"
            ) from error
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise InputError(f"intrinsics: expected 4 finite numbers [fx, fy, cx, cy], got {values}")
    fx, fy, cx, cy = values
    if not (fx > 0 and fy > 0):
        raise InputError(f"intrinsics: focal lengths must be > 0, got fx={fx}, fy={fy}")
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def rgbd_frame(
    color: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray,
    intrinsics: Sequence[float] | np.ndarray | None,
    depth_scale: float | None,
    class_ids: Sequence[int] | None = None,
    frame_id: str = "frame",
    sources: dict[str, str] | None = None,
) -> Frame:
    """A colour image, its depth and an instance mask as a :class:`Frame`.

    Args:
        color: (H, W, 3) uint8 RGB.
        depth: (H, W) uint16 in ``depth_scale`` units per metre, or float metres; 0 or a
            non-finite value: no reading.
        mask: (H, W) integer, value k = instance k, 0 = background.
        intrinsics: ``[fx, fy, cx, cy]`` or the (3, 3) camera matrix of both images, pixels.
        depth_scale: units per metre of a 16-bit depth.
        class_ids: class id of instance k at position k - 1, or None (class 0, unknown).
        frame_id: the frame's id in predictions.
        sources: what errors call each argument (e.g. its file), default its name.

    Returns:
        the frame: one instance per mask value present, in increasing order, without
        poses; the meta's ``label_values`` hold the mask values.

    Raises:
        InputError: naming the argument (or its source), the value and what was expected.
    """
    names = {key: key for key in ("color", "depth", "mask")} | (sources or {})
    camera = camera_matrix(intrinsics)
    color, depth, mask = (np.asarray(a) for a in (color, depth, mask))
    depth_image = depth_metres(depth, depth_scale, names["depth"])
    if mask.ndim != 2 or not np.issubdtype(mask.dtype, np.integer):
        raise InputError(
            f"{names['mask']}: expected a single-channel integer instance mask, got "
            f"{mask.dtype} with shape {mask.shape}"
        )
    for key, image in (("mask", mask), ("color", color)):
        if image.shape[:2] != depth_image.shape:
            raise InputError(
                f"{names[key]}: size {image.shape[:2]} differs from the depth's "
                f"{depth_image.shape} ({names['depth']})"
            )
    if color.ndim != 3 or color.shape[2] != 3 or color.dtype != np.uint8:
        raise InputError(
            f"{names['color']}: expected an (H, W, 3) uint8 colour image, got {color.dtype} "
            f"with shape {color.shape}"
        )
    values = np.unique(mask)
    values = values[values > 0].astype(np.int64)
    if values.size == 0:
        raise InputError(f"{names['mask']}: no instance (every pixel is 0; expected values k > 0)")
    if class_ids is None:
        classes = np.zeros_like(values)
    else:
        table = [int(c) for c in class_ids]
        if len(table) < values.max():
            raise InputError(
                f"class_ids: {len(table)} given, but {names['mask']} numbers instances up to "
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
    return Frame(frame_id=frame_id, color=color, depth=depth_image, label=mask, meta=meta)


def read_rgbd_frame(
    color: str | Path,
    depth: str | Path,
    mask: str | Path,
    intrinsics: Sequence[float] | None,
    depth_scale: float | None,
    class_ids: Sequence[int] | None = None,
    frame_id: str | None = None,
) -> Frame:
    """Read a colour image, its depth and an instance mask into a :class:`Frame`
    (:func:`rgbd_frame`; errors name the files).

    Args:
        color: 8-bit colour image (as OpenCV reads it).
        depth: a 16-bit image (PNG, TIFF) in ``depth_scale`` units per metre, or a float
            image (TIFF, EXR, ``.npy``) in metres.
        mask: single-channel integer image, value k = instance k, 0 = background.
        intrinsics: ``[fx, fy, cx, cy]`` of the depth and colour images, pixels.
        depth_scale: units per metre of a 16-bit depth.
        class_ids: class id of instance k at position k - 1, or None (class 0, unknown).
        frame_id: the frame's id in predictions (default: the colour file's stem).
    """
    color, depth, mask = Path(color), Path(depth), Path(mask)
    camera_matrix(intrinsics)  # named before any file is read
    raw_depth = _image(depth, cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH, _DEPTH)
    labels = _image(mask, cv2.IMREAD_UNCHANGED, "a single-channel integer instance mask")
    bgr = _image(color, cv2.IMREAD_COLOR, "an 8-bit colour image")
    return rgbd_frame(
        bgr[..., ::-1],
        raw_depth,
        labels,
        intrinsics,
        depth_scale,
        class_ids,
        frame_id or color.stem.removesuffix("-color"),
        {"color": str(color), "depth": str(depth), "mask": str(mask)},
    )

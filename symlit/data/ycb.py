"""Readers for files in the YCB-Video layout.

A dataset root holds ``classes.txt``, ``symmetries.txt``, ``models/<class>/points.xyz``,
frame lists under ``image_sets/`` and frames ``data/<video>/<frame>-{color,depth,label}.png``
with ``-meta.mat`` (see ``../shared/ycb/README.md``). Every reader raises
:class:`DatasetError` naming the file and what was expected when a file is missing,
unreadable or malformed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from symlit.errors import DatasetError
from symlit.frame_ids import normalise_frame_id

#: Most reflective planes an object carries in ``symmetries.txt`` (rows 2 to 4 of a block).
MAX_PLANES = 3
#: Fields every ``-meta.mat`` must hold.
META_FIELDS = ("cls_indexes", "poses", "intrinsic_matrix", "factor_depth")
#: The fields that describe the camera alone.
CAMERA_FIELDS = ("intrinsic_matrix", "factor_depth")


class MissingFileError(DatasetError, FileNotFoundError):
    """A file the dataset layout requires does not exist."""


def _require_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise MissingFileError(f"{path}: file not found (expected {what})")
    return path


def _read_text(path: Path, what: str) -> str:
    _require_file(path, what)
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise DatasetError(f"{path}: cannot be read as text ({what}): {error}") from error


def read_classes(path: str | Path) -> list[str]:
    """Class folder names; line k (1-based) of the file is class id k."""
    path = Path(path)
    names = [line.strip() for line in _read_text(path, "one class name per line").splitlines()]
    names = [name for name in names if name]
    if not names:
        raise DatasetError(f"{path}: no class names found (expected one class name per line)")
    return names


@dataclass(frozen=True)
class SymmetryAnnotation:
    """One object's symmetry annotation, object frame.

    Attributes:
        center: (3,) a point on every reflective plane, metres.
        normals: (K, 3) unit normals of the K <= 3 reflective planes.
        axis: (3,) unit rotation-symmetry axis through ``center``, or None.
    """

    center: np.ndarray
    normals: np.ndarray
    axis: np.ndarray | None


def read_symmetries(path: str | Path, num_classes: int | None = None) -> list[SymmetryAnnotation]:
    """Parse ``symmetries.txt``: one block of 5 rows of 3 numbers per class.

    Rows: a point ``c`` on every plane, up to three plane normals (zero rows mean none),
    and a rotation axis (zeros mean none). Blocks are separated by blank lines.

    Args:
        path: the file.
        num_classes: if given, the number of blocks the file must hold.

    Returns:
        One annotation per class, in class-id order (index 0 is class id 1).
    """
    path = Path(path)
    text = _read_text(path, "blocks of 5 rows 'x y z' separated by blank lines")
    blocks: list[list[tuple[int, list[float]]]] = [[]]
    for line_number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            if blocks[-1]:
                blocks.append([])
            continue
        try:
            values = [float(token) for token in line.split()]
        except ValueError as error:
            raise DatasetError(
                f"{path}:{line_number}: expected 3 numbers, got {line.strip()!r}"
            ) from error
        if len(values) != 3:
            raise DatasetError(f"{path}:{line_number}: expected 3 numbers, got {len(values)}")
        if not np.isfinite(values).all():
            raise DatasetError(
                f"{path}:{line_number}: expected 3 finite numbers (zeros mean none), "
                f"got {line.strip()!r}"
            )
        blocks[-1].append((line_number, values))
    blocks = [block for block in blocks if block]
    if num_classes is not None and len(blocks) != num_classes:
        raise DatasetError(
            f"{path}: expected {num_classes} blocks (one per class), found {len(blocks)}"
        )
    annotations = []
    for block in blocks:
        if len(block) != 2 + MAX_PLANES:
            raise DatasetError(
                f"{path}:{block[0][0]}: expected a block of {2 + MAX_PLANES} rows, got {len(block)}"
            )
        rows = np.array([values for _, values in block], dtype=np.float64)
        lengths = np.linalg.norm(rows, axis=1)
        plane_rows = [k for k in range(1, 1 + MAX_PLANES) if lengths[k] > 1e-9]
        normals = rows[plane_rows] / lengths[plane_rows, None]
        axis = rows[-1] / lengths[-1] if lengths[-1] > 1e-9 else None
        annotations.append(
            SymmetryAnnotation(
                center=rows[0].astype(np.float32),
                normals=normals.astype(np.float32).reshape(-1, 3),
                axis=None if axis is None else axis.astype(np.float32),
            )
        )
    return annotations


def _format_row(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def write_symmetries(path: Path, symmetries: list[SymmetryAnnotation]) -> None:
    """``symmetries.txt`` (:func:`read_symmetries`' format), one block per class."""
    blocks = []
    for symmetry in symmetries:
        rows = [symmetry.center]
        rows += [
            symmetry.normals[k] if k < len(symmetry.normals) else np.zeros(3) for k in range(3)
        ]
        rows.append(np.zeros(3) if symmetry.axis is None else symmetry.axis)
        blocks.append("\n".join(_format_row(row) for row in rows))
    path.write_text("\n\n".join(blocks) + "\n")


def write_annotation(
    out: Path, names: list[str], symmetries: list[SymmetryAnnotation], points: list[np.ndarray]
) -> None:
    """``classes.txt``, ``symmetries.txt`` and ``models/<class>/points.xyz`` of classes
    (the readers' formats: :func:`read_classes`, :func:`read_symmetries`,
    :func:`read_model_points`)."""
    (out / "classes.txt").write_text("".join(f"{name}\n" for name in names))
    write_symmetries(out / "symmetries.txt", symmetries)
    for name, model_points in zip(names, points, strict=True):
        folder = out / "models" / name
        folder.mkdir(parents=True, exist_ok=True)
        lines = "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in model_points)
        (folder / "points.xyz").write_text(lines)


def read_model_points(path: str | Path) -> np.ndarray:
    """A model's surface points: (M, 3) float32, metres, object frame."""
    path = Path(path)
    _require_file(path, "model points, 'x y z' per line")
    try:
        points = np.loadtxt(path, dtype=np.float32, ndmin=2)
    except ValueError as error:
        raise DatasetError(f"{path}: expected 'x y z' per line: {error}") from error
    if points.shape[1] != 3 or len(points) == 0:
        raise DatasetError(f"{path}: expected M x 3 model points, got shape {points.shape}")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise DatasetError(
            f"{path}:{int(np.argmax(bad)) + 1}: {int(bad.sum())} model point(s) are not finite "
            "(expected metres)"
        )
    return points


def resolve_list(root: Path, list_file: str | Path) -> Path:
    """A frame list path: absolute as given, else under ``root``, else from the cwd."""
    path = Path(list_file).expanduser()
    candidates = [path] if path.is_absolute() else [root / path, path]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    tried = " or ".join(str(c) for c in candidates)
    raise MissingFileError(f"frame list {list_file!s} not found (looked for {tried})")


def read_frame_list(path: str | Path) -> list[str]:
    """Frame ids of a list file, normalised to the root-relative form; ``#`` starts a comment."""
    path = Path(path)
    lines = _read_text(path, "one frame id per line").splitlines()
    frames = [normalise_frame_id(line.split("#", 1)[0]) for line in lines]
    return [frame for frame in frames if frame != "data/"]


@dataclass
class FrameMeta:
    """The annotation of one frame, from its ``-meta.mat``.

    Attributes:
        class_ids: (N,) int64 class id of each instance (0: unknown).
        poses: (N, 3, 4) float64 object-to-camera ``[R|t]``, metres; None for a frame
            without ground truth (one to predict on).
        intrinsics: (3, 3) float64 camera matrix.
        depth_factor: depth PNG units per metre.
        label_values: (N,) the label image's value of each instance; None: its class id
            (the YCB-Video convention, one instance per class).
        visib_fract: (N,) BOP's visible fraction of each instance's silhouette, for frames
            converted from the BOP format (``bop_visib_fract``), else None.
    """

    class_ids: np.ndarray
    poses: np.ndarray | None
    intrinsics: np.ndarray
    depth_factor: float
    label_values: np.ndarray | None = None
    visib_fract: np.ndarray | None = None

    def label_value(self, instance: int) -> int:
        """The label image's value of the pixels of ``instance``."""
        values = self.class_ids if self.label_values is None else self.label_values
        return int(values[instance])


@dataclass
class Frame:
    """One RGB-D frame with its annotation.

    Attributes:
        frame_id: id relative to the dataset root (``data/0048/000001``).
        color: (H, W, 3) uint8 RGB, or None when not loaded.
        depth: (H, W) float32 metres, 0 where missing.
        label: (H, W) integer class ids, 0 = background.
        meta: the frame's annotation.
    """

    frame_id: str
    color: np.ndarray | None
    depth: np.ndarray
    label: np.ndarray
    meta: FrameMeta


def _load_mat(
    path: Path, fields: tuple[str, ...], optional: tuple[str, ...] = ()
) -> dict[str, np.ndarray]:
    _require_file(path, f"MATLAB meta file with {', '.join(fields)}")
    try:
        mat = scipy.io.loadmat(path, variable_names=(*fields, *optional))
    except Exception as error:  # scipy raises several types for corrupt files
        raise DatasetError(f"{path}: cannot be read as a MATLAB file: {error}") from error
    missing = [field for field in fields if field not in mat]
    if missing:
        raise DatasetError(
            f"{path}: missing field(s) {', '.join(missing)} (expected {', '.join(fields)})"
        )
    return mat


def _camera_fields(mat: dict[str, np.ndarray], path: Path) -> tuple[np.ndarray, float]:
    intrinsics = np.asarray(mat["intrinsic_matrix"], dtype=np.float64)
    if intrinsics.shape != (3, 3):
        raise DatasetError(
            f"{path}: field 'intrinsic_matrix' has shape {intrinsics.shape}, expected (3, 3)"
        )
    if not np.isfinite(intrinsics).all() or not (intrinsics[0, 0] > 0 and intrinsics[1, 1] > 0):
        raise DatasetError(
            f"{path}: field 'intrinsic_matrix' is {intrinsics.tolist()}, expected finite "
            "values with focal lengths > 0"
        )
    depth_factor = float(np.asarray(mat["factor_depth"]).reshape(-1)[0])
    if not (np.isfinite(depth_factor) and depth_factor > 0):
        raise DatasetError(f"{path}: field 'factor_depth' is {depth_factor}, expected > 0")
    return intrinsics, depth_factor


def read_camera(path: str | Path) -> tuple[np.ndarray, float]:
    """The camera of a ``-meta.mat`` file: (3, 3) float64 intrinsics and depth units per
    metre (``intrinsic_matrix`` and ``factor_depth``; no annotation needed)."""
    path = Path(path)
    return _camera_fields(_load_mat(path, CAMERA_FIELDS), path)


def read_meta(path: str | Path, num_classes: int | None = None) -> FrameMeta:
    """Read a ``-meta.mat`` file (without its large ``vertmap``). An optional field
    ``label_values`` (N x 1) gives each instance's value in the label image, where one
    class may show several instances (frames converted from the BOP format)."""
    path = Path(path)
    mat = _load_mat(path, META_FIELDS, ("label_values", "bop_visib_fract"))
    class_ids = np.asarray(mat["cls_indexes"]).reshape(-1).astype(np.int64)
    poses = np.asarray(mat["poses"], dtype=np.float64)
    if poses.ndim == 2:  # MATLAB drops the trailing singleton dimension of a 3x4x1 array
        poses = poses[:, :, None]
    if poses.shape[:2] != (3, 4) or poses.shape[2] != len(class_ids):
        raise DatasetError(
            f"{path}: field 'poses' has shape {poses.shape}, expected (3, 4, {len(class_ids)}) "
            "for the instances of 'cls_indexes'"
        )
    bad = [k for k in range(poses.shape[2]) if not np.isfinite(poses[:, :, k]).all()]
    if bad:
        raise DatasetError(
            f"{path}: field 'poses' is not finite for instance(s) {bad} (classes "
            f"{class_ids[bad].tolist()}; expected [R|t] in metres)"
        )
    intrinsics, depth_factor = _camera_fields(mat, path)
    if num_classes is not None:
        unknown = sorted({int(c) for c in class_ids if not 1 <= c <= num_classes})
        if unknown:
            raise DatasetError(
                f"{path}: class id(s) {unknown} in 'cls_indexes' are not in the classes file "
                f"(expected ids 1..{num_classes})"
            )
    label_values = None
    if "label_values" in mat:
        label_values = np.asarray(mat["label_values"]).reshape(-1).astype(np.int64)
        if label_values.shape != class_ids.shape or (label_values <= 0).any():
            raise DatasetError(
                f"{path}: field 'label_values' is {label_values.tolist()}, expected one value "
                f"> 0 per instance of 'cls_indexes' ({len(class_ids)})"
            )
    visib_fract = None
    if "bop_visib_fract" in mat:
        visib_fract = np.asarray(mat["bop_visib_fract"], dtype=np.float64).reshape(-1)
        if visib_fract.shape != class_ids.shape:
            raise DatasetError(
                f"{path}: field 'bop_visib_fract' has {visib_fract.size} values, expected one "
                f"per instance of 'cls_indexes' ({len(class_ids)})"
            )
    return FrameMeta(
        class_ids=class_ids,
        poses=np.ascontiguousarray(poses.transpose(2, 0, 1)),
        intrinsics=intrinsics,
        depth_factor=depth_factor,
        label_values=label_values,
        visib_fract=visib_fract,
    )


def read_image(path: Path, flags: int, what: str) -> np.ndarray:
    """An image decoded by OpenCV with ``flags``; a missing or undecodable file raises a
    :class:`DatasetError` naming it and ``what`` was expected."""
    _require_file(path, what)
    image = cv2.imread(str(path), flags)
    if image is None:
        raise DatasetError(f"{path}: cannot be decoded as an image (expected {what})")
    return image


#: The files of a frame (:func:`frame_path` suffixes).
FRAME_FILES = ("color.png", "depth.png", "label.png", "meta.mat")


def frame_path(root: str | Path, frame_id: str, suffix: str) -> Path:
    """Path of one of a frame's files, e.g. ``suffix='depth.png'``."""
    return Path(root) / f"{frame_id}-{suffix}"


def read_frame(
    root: str | Path,
    frame_id: str,
    num_classes: int | None = None,
    load_color: bool = True,
    annotated: bool = True,
) -> Frame:
    """Read a frame's colour, depth, label and meta files.

    Args:
        root: dataset root.
        frame_id: root-relative id (see :func:`normalise_frame_id`).
        num_classes: if given, class ids in the meta file must lie in 1..num_classes.
        load_color: skip decoding the colour image when False.
        annotated: take the instances and poses from the meta file; False takes only
            the camera from it and one instance per class id in the label image, in
            increasing order, without poses (a frame to predict on).
    """
    meta_path = frame_path(root, frame_id, "meta.mat")
    meta = read_meta(meta_path, num_classes) if annotated else None
    depth_path = frame_path(root, frame_id, "depth.png")
    depth_raw = read_image(depth_path, cv2.IMREAD_UNCHANGED, "16-bit depth PNG")
    if depth_raw.ndim != 2 or depth_raw.dtype != np.uint16:
        raise DatasetError(
            f"{depth_path}: expected a single-channel 16-bit depth PNG, got "
            f"{depth_raw.dtype} with shape {depth_raw.shape}"
        )
    label_path = frame_path(root, frame_id, "label.png")
    label = read_image(label_path, cv2.IMREAD_UNCHANGED, "single-channel label PNG")
    if label.ndim != 2 or label.shape != depth_raw.shape:
        raise DatasetError(
            f"{label_path}: expected a single-channel label of shape {depth_raw.shape}, "
            f"got {label.shape}"
        )
    if meta is None:
        intrinsics, depth_factor = read_camera(meta_path)
        class_ids = np.unique(label)
        class_ids = class_ids[class_ids > 0].astype(np.int64)
        if num_classes is not None and class_ids.size and class_ids.max() > num_classes:
            raise DatasetError(
                f"{label_path}: label value(s) {class_ids[class_ids > num_classes].tolist()} "
                f"are not class ids (expected 1..{num_classes})"
            )
        meta = FrameMeta(class_ids, None, intrinsics, depth_factor)
    color = None
    if load_color:
        color_path = frame_path(root, frame_id, "color.png")
        bgr = read_image(color_path, cv2.IMREAD_COLOR, "colour PNG")
        if bgr.shape[:2] != depth_raw.shape:
            raise DatasetError(
                f"{color_path}: expected size {depth_raw.shape}, got {bgr.shape[:2]}"
            )
        color = bgr[..., ::-1]  # RGB view: crops are copied later, the full frame never is
    depth = depth_raw.astype(np.float32) / np.float32(meta.depth_factor)
    return Frame(frame_id=frame_id, color=color, depth=depth, label=label, meta=meta)

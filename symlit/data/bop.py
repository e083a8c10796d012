"""The BOP format (scene-wise): BOP datasets read as YCB-layout roots, and YCB-layout roots
written in the BOP format.

    python -m symlit.data.bop export root=YCB_LAYOUT out=DIR [frames=LIST] [split=test]
    python -m symlit.data.bop convert root=BOP_ROOT split=test out=DIR \\
        [targets=test_targets_bop19.json] [classes=FILE] [symmetries=FILE ycb_models=DIR]
    python -m symlit.data.bop planes root=BOP_ROOT out=symmetries.txt [tolerance=1.5]

A BOP dataset (https://github.com/thodan/bop_toolkit, ``docs/bop_datasets_format.md``):
``models/obj_<id>.ply`` (millimetres, origin at the model's bounding-box centre) with
``models_info.json``; per scene ``<split>/<scene>/`` the images ``rgb/``, ``depth/``
(16-bit, ``depth_scale`` mm per unit), ``mask_visib/<im>_<gt>.png`` and the files
``scene_camera.json`` (``cam_K`` row-wise, ``depth_scale``), ``scene_gt.json``
(``obj_id``, ``cam_R_m2c`` row-wise, ``cam_t_m2c`` in mm) and ``scene_gt_info.json``
(``bbox_obj``, ``bbox_visib``, ``px_count_*``, ``visib_fract``).

Reading converts a split into the YCB-Video layout once, frame ids
``data_<split>/<scene>/<image>`` (the images linked, not copied;
one label image per frame whose value k + 1 marks GT instance k, so several instances of
one object stay apart; ``meta.mat`` with ``label_values`` and BOP's ``visib_fract``), so
that every reader, sample and metric of symlit runs unchanged. The reflective planes of
``symmetries.txt`` are moved into the BOP model frame by each model's offset, derived from
the models themselves (:func:`model_offset`); rotation axes come from ``models_info.json``
(``symmetries_continuous``). A dataset without a plane annotation gets one from its
models (``planes``: :func:`symlit.data.bop_planes.annotate_models`).
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import scipy.io
import torch
from scipy.spatial import cKDTree

from symlit.data.ycb import (
    DatasetError,
    SymmetryAnnotation,
    frame_path,
    read_classes,
    read_frame,
    read_frame_list,
    read_model_points,
    read_symmetries,
    resolve_list,
    write_annotation,
)
from symlit.errors import exit_on_bad_input
from symlit.geometry import estimate_normals

log = logging.getLogger(__name__)

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


def read_ply_vertices(path: str | Path) -> np.ndarray:
    """(V, 3) float64 vertex positions of a PLY file (ASCII or binary little-endian),
    in the file's units."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: file not found (expected a PLY model)")
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise DatasetError(f"{path}: not a PLY file (no 'ply' ... 'end_header' header)")
    header = data[:end].decode("ascii", "replace").splitlines()
    body = data[data.index(b"\n", end) + 1 :]
    fmt = next((line.split()[1] for line in header if line.startswith("format")), "")
    elements, current = [], None
    for line in header:
        words = line.split()
        if words[:1] == ["element"]:
            current = (words[1], int(words[2]), [])
            elements.append(current)
        elif words[:1] == ["property"] and current is not None:
            current[2].append(words[1:])
    if not elements or elements[0][0] != "vertex":
        raise DatasetError(f"{path}: expected the 'vertex' element first")
    _, count, properties = elements[0]
    names = [words[-1] for words in properties]
    if any(words[0] == "list" for words in properties) or not {"x", "y", "z"} <= set(names):
        raise DatasetError(f"{path}: vertex properties {names}, expected scalar x, y, z")
    if fmt == "ascii":
        rows = body.decode("ascii").split("\n")[:count]
        values = np.array([row.split()[: len(names)] for row in rows], dtype=np.float64)
    elif fmt == "binary_little_endian":
        pairs = zip(names, properties, strict=True)
        dtype = np.dtype([(n, "<" + _PLY_TYPES[w[0]]) for n, w in pairs])
        values = np.frombuffer(body, dtype=dtype, count=count)
        values = np.stack([values[n].astype(np.float64) for n in names], 1)
    else:
        raise DatasetError(f"{path}: PLY format {fmt!r}, expected ascii or binary_little_endian")
    if values.shape != (count, len(names)):
        raise DatasetError(f"{path}: {len(values)} vertices read, the header says {count}")
    vertices = values[:, [names.index(axis) for axis in "xyz"]]
    if not np.isfinite(vertices).all():
        raise DatasetError(f"{path}: non-finite vertex positions")
    return vertices


def write_ply(path: Path, vertices: np.ndarray, normals: np.ndarray) -> None:
    """An ASCII PLY of (V, 3) vertices with their (V, 3) normals (BOP's model format)."""
    lines = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(vertices)}",
        *(f"property float {name}" for name in ("x", "y", "z", "nx", "ny", "nz")),
        "end_header",
    ]
    rows = (
        " ".join(f"{v:.6f}" for v in (*point, *normal))
        for point, normal in zip(vertices, normals, strict=True)
    )
    path.write_text("\n".join([*lines, *rows]) + "\n")


def model_offset(bop_points: np.ndarray, points: np.ndarray, iterations: int = 10) -> np.ndarray:
    """The (3,) translation, metres, that moves a BOP model (its points in metres) onto the
    same object's model in another frame of the same axes (e.g. YCB-Video's): the
    bounding-box centres' difference, refined by nearest-neighbour steps."""
    offset = (points.min(0) + points.max(0)) / 2 - (bop_points.min(0) + bop_points.max(0)) / 2
    tree = cKDTree(points)
    for _ in range(iterations):
        moved = bop_points + offset
        _, nearest = tree.query(moved)
        step = np.median(points[nearest] - moved, axis=0)
        offset = offset + step
        if np.linalg.norm(step) < 1e-6:
            break
    return offset


def moved_symmetry(symmetry: SymmetryAnnotation, offset: np.ndarray) -> SymmetryAnnotation:
    """An annotation in a frame shifted by ``offset`` (new = old - offset, metres)."""
    return SymmetryAnnotation(np.asarray(symmetry.center) - offset, symmetry.normals, symmetry.axis)


def _rows(matrix: np.ndarray) -> list[float]:
    return [round(float(v), 8) for v in np.asarray(matrix).reshape(-1)]


def _mirror(normal: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(4, 4) reflection about the plane through ``point`` with unit ``normal``."""
    reflection = np.eye(4)
    reflection[:3, :3] -= 2 * np.outer(normal, normal)
    reflection[:3, 3] = 2 * float(normal @ point) * normal
    return reflection


def models_info(points: np.ndarray, symmetry: SymmetryAnnotation) -> dict:
    """A ``models_info.json`` entry of a model (millimetres, its own frame): the box, the
    diameter (sampled), the axis as ``symmetries_continuous``, and the 180-degree turns
    about the lines where two perpendicular mirror planes meet as ``symmetries_discrete``
    (two reflections compose to a rotation by twice their angle)."""
    low, high = points.min(0), points.max(0)
    sample = points[:: max(1, len(points) // 2000)]
    span = np.linalg.norm(sample[:, None] - sample[None], axis=-1).max()
    info = {
        "diameter": round(float(span), 6),
        **{f"min_{a}": round(float(v), 6) for a, v in zip("xyz", low, strict=True)},
        **{f"size_{a}": round(float(v), 6) for a, v in zip("xyz", high - low, strict=True)},
    }
    centre = np.asarray(symmetry.center) * 1000
    if symmetry.axis is not None:
        info["symmetries_continuous"] = [{"axis": _rows(symmetry.axis), "offset": _rows(centre)}]
        return info
    normals = np.asarray(symmetry.normals).reshape(-1, 3)
    turns = [
        _mirror(normals[i], centre) @ _mirror(normals[j], centre)
        for i in range(len(normals))
        for j in range(i + 1, len(normals))
        if abs(normals[i] @ normals[j]) < 1e-3
    ]
    if turns:
        info["symmetries_discrete"] = [_rows(turn) for turn in turns]
    return info


def _scene_and_image(frame_id: str, scenes: dict[str, int]) -> tuple[int, int]:
    """BOP's (scene id, image id) of a YCB-layout frame id (``data/0001/000005``)."""
    folder, _, image = frame_id.removeprefix("data/").rpartition("/")
    if folder not in scenes:
        scenes[folder] = int(folder) if folder.isdigit() else len(scenes)
    digits = re.sub(r"\D", "", image)
    return scenes[folder], int(digits) if digits else 0


def _write_json(path: Path, value) -> None:
    path.write_text(json.dumps(value, indent=2, sort_keys=True) + "\n")


def export_bop(root: Path, out: Path, frames: Sequence[str], split: str = "test") -> int:
    """Write the frames of a YCB-layout root (with ``classes.txt``, ``symmetries.txt`` and
    ``models/``) and its models in the BOP format under ``out``; returns the instances
    written. Each model's BOP frame is its own, re-centred on its bounding-box centre and
    in millimetres, as BOP did for YCB-Video; the masks are the label image's (visible
    parts); ``px_count_all`` (and ``visib_fract``) count the convex hull of the posed
    model's projection, an outline for objects that are not convex."""
    names = read_classes(root / "classes.txt")
    symmetries = read_symmetries(root / "symmetries.txt", len(names))
    points = [read_model_points(root / "models" / name / "points.xyz") for name in names]
    centres = [(p.min(0).astype(np.float64) + p.max(0)) / 2 for p in points]
    models = out / "models"
    models.mkdir(parents=True, exist_ok=True)
    info = {}
    for obj_id, (name, model, centre) in enumerate(zip(names, points, centres, strict=True), 1):
        local = (model.astype(np.float64) - centre) * 1000
        normals, _ = estimate_normals(torch.from_numpy(local[None] / 1000), 16)
        write_ply(models / f"obj_{obj_id:06d}.ply", local, normals[0].numpy())
        info[str(obj_id)] = models_info(local, moved_symmetry(symmetries[obj_id - 1], centre))
        log.info("model %d: %s, offset %s m", obj_id, name, np.round(centre, 6).tolist())
    _write_json(models / "models_info.json", info)
    scenes: dict[str, int] = {}
    files: dict[int, dict[str, dict]] = {}
    targets, count, camera = [], 0, None
    for frame_id in frames:
        frame = read_frame(root, frame_id, len(names), load_color=False)
        scene, image = _scene_and_image(frame_id, scenes)
        folder = out / split / f"{scene:06d}"
        for sub in ("rgb", "depth", "mask_visib"):
            (folder / sub).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(
            frame_path(root, frame_id, "color.png"), folder / "rgb" / f"{image:06d}.png"
        )
        shutil.copyfile(
            frame_path(root, frame_id, "depth.png"), folder / "depth" / f"{image:06d}.png"
        )
        meta = frame.meta
        scene_files = files.setdefault(
            scene, {"scene_camera": {}, "scene_gt": {}, "scene_gt_info": {}}
        )
        depth_scale = 1000.0 / meta.depth_factor  # mm per unit
        scene_files["scene_camera"][str(image)] = {
            "cam_K": _rows(meta.intrinsics),
            "depth_scale": depth_scale,
        }
        camera = camera or {
            "fx": meta.intrinsics[0, 0], "fy": meta.intrinsics[1, 1], "cx": meta.intrinsics[0, 2],
            "cy": meta.intrinsics[1, 2], "depth_scale": depth_scale,
            "width": frame.depth.shape[1], "height": frame.depth.shape[0],
        }  # fmt: skip
        gts, gt_info, per_object = [], [], {}
        for gt, class_id in enumerate(meta.class_ids.tolist()):
            rotation, translation = meta.poses[gt][:, :3], meta.poses[gt][:, 3]
            t_bop = (rotation @ centres[class_id - 1] + translation) * 1000
            gts.append(
                {"obj_id": class_id, "cam_R_m2c": _rows(rotation), "cam_t_m2c": _rows(t_bop)}
            )
            visible = frame.label == meta.label_value(gt)
            cv2.imwrite(
                str(folder / "mask_visib" / f"{image:06d}_{gt:06d}.png"),
                visible.astype(np.uint8) * 255,
            )
            gt_info.append(
                _gt_info(
                    visible, frame.depth, points[class_id - 1], meta.poses[gt], meta.intrinsics
                )
            )
            per_object[class_id] = per_object.get(class_id, 0) + 1
            count += 1
        scene_files["scene_gt"][str(image)] = gts
        scene_files["scene_gt_info"][str(image)] = gt_info
        targets += [
            {"im_id": image, "inst_count": n, "obj_id": obj, "scene_id": scene}
            for obj, n in sorted(per_object.items())
        ]
    for scene, contents in files.items():
        for name, value in contents.items():
            _write_json(out / split / f"{scene:06d}" / f"{name}.json", value)
    _write_json(out / "test_targets_bop19.json", targets)
    if camera is not None:
        _write_json(out / "camera.json", {key: float(v) for key, v in camera.items()})
    return count


def _box(mask: np.ndarray) -> list[int]:
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return [-1, -1, -1, -1]
    return [
        int(cols.min()),
        int(rows.min()),
        int(cols.max() - cols.min() + 1),
        int(rows.max() - rows.min() + 1),
    ]


def _gt_info(visible, depth, points, pose, intrinsics) -> dict:
    """A ``scene_gt_info.json`` entry: the silhouette is the convex hull of the posed
    model points' projection."""
    camera = points.astype(np.float64) @ pose[:, :3].T + pose[:, 3]
    projected = camera[camera[:, 2] > 0] @ np.asarray(intrinsics).T
    pixels = np.round(projected[:, :2] / projected[:, 2:]).astype(np.int32)
    silhouette = np.zeros(visible.shape, np.uint8)
    if len(pixels) >= 3:
        cv2.fillConvexPoly(silhouette, cv2.convexHull(pixels), 1)
    silhouette = silhouette.astype(bool) | visible
    count_all, count_visib = int(silhouette.sum()), int(visible.sum())
    return {
        "bbox_obj": _box(silhouette),
        "bbox_visib": _box(visible),
        "px_count_all": count_all,
        "px_count_valid": int((silhouette & (depth > 0)).sum()),
        "px_count_visib": count_visib,
        "visib_fract": round(count_visib / count_all, 6) if count_all else 0.0,
    }


def read_json(path: Path, what: str):
    if not path.is_file():
        raise DatasetError(f"{path}: file not found (expected {what})")
    try:
        return json.loads(path.read_text())
    except ValueError as error:
        raise DatasetError(f"{path}: not valid JSON ({error}; expected {what})") from error


def bop_frames(root: Path, split: str, targets: str | None) -> list[tuple[int, int]]:
    """The (scene id, image id) pairs of a split: those of a targets file (e.g.
    ``test_targets_bop19.json``, under ``root`` or a path), else every annotated image."""
    if targets:
        path = Path(targets) if Path(targets).is_absolute() else root / targets
        entries = read_json(path, "a list of {scene_id, im_id, obj_id, inst_count}")
        try:
            return sorted({(int(e["scene_id"]), int(e["im_id"])) for e in entries})
        except (KeyError, TypeError, ValueError) as error:
            raise DatasetError(f"{path}: entries need scene_id and im_id ({error})") from error
    folder = root / split
    if not folder.is_dir():
        raise DatasetError(f"{folder}: no such split folder (expected {root}/<split>/<scene>/)")
    pairs = []
    for scene in sorted(p for p in folder.iterdir() if p.is_dir() and p.name.isdigit()):
        gt = read_json(scene / "scene_gt.json", "per image: [{obj_id, cam_R_m2c, cam_t_m2c}]")
        pairs += [(int(scene.name), int(image)) for image in gt]
    return sorted(pairs)


def _image_file(folder: Path, sub: str, image: int) -> Path:
    for suffix in (".png", ".jpg", ".tif"):
        path = folder / sub / f"{image:06d}{suffix}"
        if path.is_file():
            return path
    raise DatasetError(f"{folder / sub}/{image:06d}.png: file not found (expected its {sub} image)")


def convert_bop(
    root: Path,
    split: str,
    out: Path,
    targets: str | None = None,
    classes: Path | None = None,
    symmetries: Path | None = None,
    ycb_models: Path | None = None,
) -> list[str]:
    """Write the split of a BOP dataset as a YCB-layout root under ``out`` (images linked):
    its models and annotation (:func:`convert_bop_models`), then its frames
    (:func:`convert_bop_split`); returns its frame ids (``out/image_sets/<split>.txt``).

    Args:
        root: the BOP dataset (``models/``, ``<split>/``).
        split: e.g. ``test``, ``train_pbr``, ``train_real``.
        out: the YCB-layout root to write.
        targets: a targets file naming the frames (default: every annotated image).
        classes, symmetries, ycb_models: see :func:`convert_bop_models`.
    """
    objects = convert_bop_models(root, out, classes, symmetries, ycb_models)
    return convert_bop_split(root, split, out, objects, targets)


def convert_bop_models(
    root: Path,
    out: Path,
    classes: Path | None = None,
    symmetries: Path | None = None,
    ycb_models: Path | None = None,
) -> int:
    """Write a BOP dataset's objects into the YCB-layout root ``out``: ``classes.txt``,
    ``symmetries.txt`` and ``models/<class>/points.xyz``; returns the number of objects.
    The same for every split: written once per conversion.

    Args:
        root: the BOP dataset (``models/``).
        out: the YCB-layout root to write.
        classes: class names, line k for ``obj_id`` k (default ``obj_000001``, ...).
        symmetries: ``symmetries.txt`` of the objects, in the frame of ``ycb_models``
            (``<class>/points.xyz``, metres) or, without them, in the BOP models' frame
            (metres); each annotation is moved by :func:`model_offset`. Without it the
            objects have no planes (their axes still come from ``models_info.json``).
    """
    info = read_json(root / "models" / "models_info.json", "per obj_id: the model's box")
    obj_ids = sorted(int(key) for key in info)
    if obj_ids != list(range(1, len(obj_ids) + 1)):
        raise DatasetError(
            f"{root / 'models' / 'models_info.json'}: obj_ids {obj_ids}, expected 1..N"
        )
    names = read_classes(classes) if classes else [f"obj_{i:06d}" for i in obj_ids]
    if len(names) != len(obj_ids):
        raise DatasetError(f"{classes}: {len(names)} classes for {len(obj_ids)} BOP models")
    annotation = read_symmetries(symmetries, len(names)) if symmetries else None
    models, moved = [], []
    for obj_id, name in zip(obj_ids, names, strict=True):
        points = read_ply_vertices(root / "models" / f"obj_{obj_id:06d}.ply") / 1000
        models.append(points.astype(np.float32))
        symmetry = SymmetryAnnotation(np.zeros(3), np.zeros((0, 3)), None)
        if annotation is not None:
            symmetry = annotation[obj_id - 1]
            if ycb_models is not None:
                offset = model_offset(points, read_model_points(ycb_models / name / "points.xyz"))
                symmetry = moved_symmetry(symmetry, offset)
        discrete = info[str(obj_id)].get("symmetries_discrete") or []
        if discrete:
            log.info(
                "obj_%06d: %d discrete rotational symmetries (not planes)", obj_id, len(discrete)
            )
        continuous = info[str(obj_id)].get("symmetries_continuous") or []
        if continuous:
            axis = np.asarray(continuous[0]["axis"], dtype=np.float64)
            centre = (
                symmetry.center
                if annotation is not None
                else np.asarray(continuous[0]["offset"]) / 1000
            )
            symmetry = SymmetryAnnotation(centre, symmetry.normals, axis / np.linalg.norm(axis))
        moved.append(symmetry)
    out.mkdir(parents=True, exist_ok=True)
    write_annotation(out, names, moved, models)
    return len(obj_ids)


def convert_bop_split(
    root: Path, split: str, out: Path, objects: int, targets: str | None = None
) -> list[str]:
    """Write the frames of a BOP split into the YCB-layout root ``out`` (images linked,
    label images and ``meta.mat`` written) and its list ``image_sets/<split>.txt``;
    returns its frame ids.

    Args:
        root: the BOP dataset (``<split>/``).
        split: e.g. ``test``, ``train_pbr``, ``train_real``.
        out: the YCB-layout root (its objects written by :func:`convert_bop_models`).
        objects: the dataset's number of objects (``obj_id`` 1..objects).
        targets: a targets file naming the frames (default: every annotated image).
    """
    scene_files: dict[int, dict] = {}
    frames = []
    for scene, image in bop_frames(root, split, targets):  # every entry checked first
        folder = root / split / f"{scene:06d}"
        if scene not in scene_files:
            scene_files[scene] = {
                name: read_json(folder / f"{name}.json", what)
                for name, what in (
                    ("scene_camera", "per image: {cam_K, depth_scale}"),
                    ("scene_gt", "per image: [{obj_id, cam_R_m2c, cam_t_m2c}]"),
                    ("scene_gt_info", "per image: [{visib_fract, ...}]"),
                )
            }
        frames.append((folder, image, _frame_fields(folder, image, scene_files[scene], objects)))
    out.mkdir(parents=True, exist_ok=True)
    frame_ids = []
    for folder, image, fields in frames:
        # data_<split>/<scene>/<image> (root-relative, like YCB-Video's data_syn/): the
        # splits number their scenes independently.
        frame_id = f"data_{split}/{int(folder.name):04d}/{image:06d}"
        _write_frame(out, frame_id, folder, image, fields)
        frame_ids.append(frame_id)
    (out / "image_sets").mkdir(exist_ok=True)
    (out / "image_sets" / f"{split}.txt").write_text("".join(f"{f}\n" for f in frame_ids))
    return frame_ids


def _link(source: Path, target: Path) -> None:
    target.unlink(missing_ok=True)
    os.symlink(source.resolve(), target)


def _frame_fields(folder: Path, image: int, files: dict, objects: int) -> dict:
    """The ``meta.mat`` fields of one BOP image (poses in metres), its entries checked."""
    key = str(image)
    missing = [name for name in ("scene_camera", "scene_gt") if key not in files[name]]
    if missing:
        raise DatasetError(f"{folder / missing[0]}.json: no entry for image {image}")
    camera, gts = files["scene_camera"][key], files["scene_gt"][key]
    try:
        intrinsics = np.asarray(camera["cam_K"], dtype=np.float64).reshape(3, 3)
        depth_scale = float(camera["depth_scale"])
        rotations = [np.reshape(g["cam_R_m2c"], (3, 3)) for g in gts]
        translations = [np.reshape(g["cam_t_m2c"], (3, 1)) / 1000 for g in gts]
        poses = np.concatenate([np.stack(rotations), np.stack(translations)], 2)
        obj_ids = np.array([int(g["obj_id"]) for g in gts])
    except (KeyError, TypeError, ValueError) as error:
        raise DatasetError(
            f"{folder}: image {image}: cam_K, depth_scale or a pose is malformed ({error})"
        ) from error
    if not (np.isfinite(intrinsics).all() and np.isfinite(poses).all() and depth_scale > 0):
        raise DatasetError(
            f"{folder}: image {image}: non-finite cam_K or pose, or depth_scale <= 0"
        )
    unknown = sorted({int(i) for i in obj_ids if not 1 <= i <= objects})
    if unknown:
        raise DatasetError(
            f"{folder / 'scene_gt.json'}: image {image}: obj_id {unknown} has no model "
            f"(expected 1..{objects})"
        )
    fields = {
        "cls_indexes": obj_ids.reshape(-1, 1).astype(np.float64),
        "poses": poses.transpose(1, 2, 0),
        "intrinsic_matrix": intrinsics,
        "factor_depth": np.array([[1000.0 / depth_scale]]),  # BOP: depth_scale mm per unit
        "label_values": np.arange(1, len(gts) + 1, dtype=np.float64).reshape(-1, 1),
    }
    fractions = [float(g.get("visib_fract", np.nan)) for g in files["scene_gt_info"].get(key, [])]
    if len(fractions) == len(gts):
        fields["bop_visib_fract"] = np.array(fractions).reshape(-1, 1)
    return fields


def _write_frame(out: Path, frame_id: str, folder: Path, image: int, fields: dict) -> None:
    """One BOP image as a YCB-layout frame: its colour and depth linked, a label image
    whose value k + 1 marks GT instance k (from ``mask_visib``), and ``meta.mat``."""
    color = _image_file(folder, "rgb" if (folder / "rgb").is_dir() else "gray", image)
    depth = _image_file(folder, "depth", image)
    stem = out / frame_id
    stem.parent.mkdir(parents=True, exist_ok=True)
    _link(color, Path(f"{stem}-color.png"))
    _link(depth, Path(f"{stem}-depth.png"))
    size = cv2.imread(str(depth), cv2.IMREAD_UNCHANGED).shape
    label = np.zeros(size, np.uint16)
    for gt in range(len(fields["label_values"])):
        path = folder / "mask_visib" / f"{image:06d}_{gt:06d}.png"
        if not path.is_file():
            raise DatasetError(f"{path}: file not found (expected the visible mask of GT {gt})")
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if mask is None or mask.shape != size:
            got = "nothing decodable" if mask is None else mask.shape
            raise DatasetError(f"{path}: expected a mask of the depth's size {size}, got {got}")
        label[(mask > 0) & (label == 0)] = gt + 1
    cv2.imwrite(f"{stem}-label.png", label)
    scipy.io.savemat(f"{stem}-meta.mat", fields, do_compression=False)


def main(argv: list[str] | None = None) -> None:
    """``export``, ``convert`` or ``planes`` with ``key=value`` arguments (the module's help)."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in ("export", "convert", "planes"):
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        sys.exit(2)
    arguments = dict(item.split("=", 1) for item in argv[1:] if "=" in item)
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    def run() -> None:
        need = ["root", "out"]
        missing = [key for key in need if key not in arguments]
        if missing:
            raise ValueError(f"{argv[0]} needs {', '.join(f'{k}=' for k in missing)}")
        root, out = Path(arguments["root"]).expanduser(), Path(arguments["out"]).expanduser()
        if argv[0] == "planes":
            from symlit.data.bop_planes import annotate_models  # it imports this module

            found = annotate_models(root, out, float(arguments.get("tolerance", 1.5)))
            planes = sum(len(a.normals) for a in found)
            print(f"wrote {planes} plane(s) of {len(found)} model(s) to {out}")
        elif argv[0] == "export":
            listing = arguments.get("frames", "image_sets/real_val.txt")
            frames = read_frame_list(resolve_list(root, listing))
            count = export_bop(root, out, frames, arguments.get("split", "test"))
            print(f"wrote {count} instance(s) of {len(frames)} frame(s) in the BOP format to {out}")
        else:
            paths = {
                key: Path(arguments[key])
                for key in ("classes", "symmetries", "ycb_models")
                if key in arguments
            }
            frames = convert_bop(
                root, arguments.get("split", "test"), out, arguments.get("targets"), **paths
            )
            print(f"wrote {len(frames)} frame(s) in the YCB-Video layout to {out}")

    exit_on_bad_input(run)


if __name__ == "__main__":
    main()

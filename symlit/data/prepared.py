"""Prepared instances: the fixed part of every sample of a split, worked out once.

Cutting a sample from its frame (decoding three PNGs and a MATLAB file, posing the model,
the crop, the depth window) costs about 18 ms; drawing a sample from what that leaves
(:func:`symlit.data.samples.draw_sample`: point choice, noise, shift, colour jitter) well
under one. :class:`PreparedInstances` holds the fixed part of every instance of a split
(:class:`symlit.data.samples.PreparedInstance`) in a few flat arrays, built once with the
data loader's workers and saved as ``.npy`` files under ``<cache_dir>/<key>/``, memory-mapped
by every later run and every worker process. The key hashes everything the arrays depend
on (frame and model files with their modification times, the sample settings), so a
changed dataset or setting builds a new cache. ``meta.json`` records each array's dtype,
shape and file (size, time and checksum, :mod:`symlit.data.integrity`); a store that
fails its check when opened is built again, with one warning naming the file and why.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from symlit.data.integrity import check_file, parse_record, record_file
from symlit.data.objects import ObjectLibrary
from symlit.data.samples import InstanceAnnotation, PreparedInstance, SampleConfig, prepare_instance
from symlit.data.ycb import FRAME_FILES, MAX_PLANES, DatasetError, frame_path, read_frame
from symlit.progress import with_progress

log = logging.getLogger(__name__)

#: Bump when the arrays' layout or their meaning changes.
PREPARED_VERSION = 4


def _stamp(path: Path) -> int:
    return path.stat().st_mtime_ns if path.exists() else -1


def prepared_key(
    root: Path,
    instances: Sequence[tuple[str, int]],
    objects: ObjectLibrary,
    config: SampleConfig,
) -> str:
    """Hash of everything the prepared arrays of ``instances`` (frame, instance) depend on."""
    digest = hashlib.sha1()
    fields = {
        key: getattr(config, key)
        for key in ("visibility_tolerance", "depth_window", "depth_window_scale", "crop_size")
    }
    if config.depth_gap is not None:  # stores made without it keep their keys
        fields["depth_gap"] = config.depth_gap
        if config.whole_label_classes:
            fields["whole_label_classes"] = sorted(config.whole_label_classes)
    digest.update(f"{PREPARED_VERSION}|{root.resolve()}|{sorted(fields.items())}".encode())
    digest.update(f"|{objects.circumference_band}".encode())
    for path in (objects.classes_file, objects.symmetries_file):
        digest.update(f"|{path.resolve()}:{_stamp(path)}".encode())
    for name in objects.names:
        path = objects.models_dir / name / "points.xyz"
        digest.update(f"|{path.resolve()}:{_stamp(path)}".encode())
    for frame_id in dict.fromkeys(frame for frame, _ in instances):
        stamps = [_stamp(frame_path(root, frame_id, suffix)) for suffix in FRAME_FILES]
        digest.update(f"|{frame_id}:{stamps}".encode())
    digest.update(f"|{[instance for _, instance in instances]}".encode())
    return digest.hexdigest()[:16]


class _FramePreparer(Dataset):
    """One item per frame: the prepared instances of that frame (for the loader's workers)."""

    def __init__(
        self,
        root: Path,
        groups: list[tuple[str, list[tuple[int, int]]]],
        objects: ObjectLibrary,
        config: SampleConfig,
    ) -> None:
        self.root, self.groups, self.objects, self.config = root, groups, objects, config

    def __len__(self) -> int:
        return len(self.groups)

    def __getitem__(self, item: int) -> tuple[str, list[tuple[int, PreparedInstance]], str]:
        frame_id, members = self.groups[item]
        prepared = []
        try:
            frame = read_frame(self.root, frame_id, self.objects.num_classes)
            for index, instance in members:
                model = self.objects[int(frame.meta.class_ids[instance])]
                prepared.append((index, prepare_instance(frame, instance, model, self.config)))
        except DatasetError as error:
            return frame_id, [], str(error)
        return frame_id, prepared, ""


def _owned(item: PreparedInstance) -> PreparedInstance:
    """``item`` with its annotation's tensors copied out of the worker's shared memory:
    each shared tensor holds a file descriptor while it lives, and a split's thousands of
    instances are all kept until they are packed."""
    annotation = item.annotation
    copies = {
        field.name: value.clone()
        for field in dataclasses.fields(annotation)
        if isinstance(value := getattr(annotation, field.name), torch.Tensor)
    }
    return dataclasses.replace(item, annotation=dataclasses.replace(annotation, **copies))


def _unbatched(item: tuple) -> tuple:
    """The loader's collate function: one frame's result, as it is."""
    return item


def _running(pid: str) -> bool:
    """Whether the process ``pid`` (a decimal string) exists."""
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:  # someone else's process
        return True
    return True


class PreparedInstances:
    """The prepared instances of one split, in flat (memory-mapped) arrays.

    Item ``i`` is the :class:`PreparedInstance` of the ``i``-th (frame, instance) the
    store was built from, or None when its frame could not be read (reported when built).
    Its depths, crop and depth window are read-only views into the arrays:
    :func:`symlit.data.samples.draw_sample` copies what it takes of them.
    """

    def __init__(self, arrays: dict[str, np.ndarray], unreadable: dict[str, str] | None = None):
        self.arrays = arrays
        #: The frames that could not be read when built, with why (a built store only).
        self.unreadable = dict(unreadable or {})

    def __len__(self) -> int:
        return len(self.arrays["usable"])

    def __getitem__(self, index: int) -> PreparedInstance | None:
        a = self.arrays
        if not a["usable"][index]:
            return None
        start, stop = a["pixel_offsets"][index], a["pixel_offsets"][index + 1]
        crop_start = a["crop_offsets"][index]
        height, width = a["crop_shapes"][index]
        row_min, col_min, box_height, box_width = (int(v) for v in a["boxes"][index])
        count = int(a["plane_count"][index])
        annotation = InstanceAnnotation(
            class_id=int(a["class_id"][index]),
            valid_pixels=int(a["valid_pixels"][index]),
            occlusion=float(a["occlusion"][index]),
            plane_normals=torch.from_numpy(np.array(a["plane_normals"][index, :count])),
            plane_points=torch.from_numpy(np.array(a["plane_points"][index, :count])),
            circumference=torch.from_numpy(np.array(a["circumference"][index, :count])),
            visible_circumference=torch.from_numpy(
                np.array(a["visible_circumference"][index, :count])
            ),
            axis=torch.from_numpy(np.array(a["axis"][index])) if a["has_axis"][index] else None,
            axis_point=(
                torch.from_numpy(np.array(a["axis_point"][index])) if a["has_axis"][index] else None
            ),
            pose=torch.from_numpy(np.array(a["pose"][index])),
        )
        return PreparedInstance(
            frame=str(a["frames"][index]),
            instance=int(a["instances"][index]),
            rows=a["rows"][start:stop].astype(np.int32),
            cols=a["cols"][start:stop].astype(np.int32),
            depth=a["depth"][start:stop],
            box=(row_min, col_min, box_height, box_width),
            crop=a["crops"][crop_start : crop_start + height * width * 3].reshape(height, width, 3),
            intrinsics=np.array(a["intrinsics"][index]),
            depth_window=a["depth_windows"][index],
            window_intrinsics=np.array(a["window_intrinsics"][index]),
            annotation=annotation,
        )

    @classmethod
    def build(
        cls,
        root: Path,
        instances: Sequence[tuple[str, int]],
        objects: ObjectLibrary,
        config: SampleConfig,
        skip_bad_frames: bool,
        num_workers: int = 0,
    ) -> PreparedInstances:
        """Read every frame of ``instances`` once (in ``num_workers`` processes) and keep
        the fixed part of each instance. A frame that cannot be read raises, or is logged
        and its instances marked unusable when ``skip_bad_frames``."""
        groups: dict[str, list[tuple[int, int]]] = {}
        for index, (frame_id, instance) in enumerate(instances):
            groups.setdefault(frame_id, []).append((index, instance))
        loader = DataLoader(
            _FramePreparer(root, list(groups.items()), objects, config),
            batch_size=None,
            num_workers=num_workers,
            collate_fn=_unbatched,
        )
        log.info("preparing %d instances of %d frames under %s", len(instances), len(groups), root)
        prepared: list[PreparedInstance | None] = [None] * len(instances)
        unreadable = {}
        for frame_id, members, error in with_progress(
            loader, "Preparing instances", total=len(groups)
        ):
            if error:
                if not skip_bad_frames:
                    raise DatasetError(error)
                unreadable[frame_id] = error
                log.warning("skipping frame %s: %s", frame_id, error)
            for index, item in members:
                prepared[index] = _owned(item)
        if unreadable:
            log.warning(
                "%d of %d frames under %s could not be read: their instances are skipped",
                len(unreadable),
                len(groups),
                root,
            )
        return cls(_pack(prepared, config.depth_window), unreadable)

    @classmethod
    def cached(
        cls,
        cache_dir: Path | None,
        root: Path,
        instances: Sequence[tuple[str, int]],
        objects: ObjectLibrary,
        config: SampleConfig,
        skip_bad_frames: bool,
        num_workers: int = 0,
    ) -> PreparedInstances:
        """The store of ``instances`` from ``cache_dir``, built and saved there first when
        missing (a store with skipped frames is not saved, so they are retried next run);
        built in memory only when ``cache_dir`` is None."""
        if cache_dir is None:
            return cls.build(root, instances, objects, config, skip_bad_frames, num_workers)
        folder = Path(cache_dir) / prepared_key(root, instances, objects, config)
        if folder.exists():
            try:
                store = cls.load(folder)
            except DatasetError as error:
                log.warning("rebuilding the prepared instances: %s", error)
                shutil.rmtree(folder, ignore_errors=True)
            else:
                log.info("using the prepared instances in %s", folder)
                return store
        store = cls.build(root, instances, objects, config, skip_bad_frames, num_workers)
        if not bool(store.arrays["usable"].all()):
            return store
        store.save(folder)
        return cls.load(folder)

    def save(self, folder: Path) -> None:
        """Write the arrays as ``.npy`` files; the folder appears complete or not at all."""
        for stale in folder.parent.glob(f"{folder.name}.partial-*"):
            if not _running(stale.name.rpartition("-")[2]):  # left by a killed run
                shutil.rmtree(stale, ignore_errors=True)
        partial = folder.with_name(f"{folder.name}.partial-{os.getpid()}")
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        arrays = {}
        for name, array in self.arrays.items():
            np.save(partial / f"{name}.npy", array)
            record = record_file(partial / f"{name}.npy")
            arrays[name] = {
                "dtype": array.dtype.str,
                "shape": list(array.shape),
                **record._asdict(),
            }
        meta = {"version": PREPARED_VERSION, "instances": len(self), "arrays": arrays}
        (partial / "meta.json").write_text(json.dumps(meta))
        try:
            partial.rename(folder)
        except OSError:  # another run saved the same store first
            shutil.rmtree(partial, ignore_errors=True)

    @classmethod
    def load(cls, folder: Path) -> PreparedInstances:
        """Memory-map a saved store, checked against its ``meta.json``.

        Raises:
            DatasetError: naming the file that is missing, of another size, dtype or shape,
                or whose bytes differ from those written.
        """
        meta_file = folder / "meta.json"
        try:
            meta = json.loads(meta_file.read_text())
            arrays = dict(meta["arrays"])
            version = meta["version"]
        except (OSError, ValueError, TypeError, KeyError) as error:
            raise DatasetError(f"{meta_file}: missing or unreadable ({error})") from error
        if version != PREPARED_VERSION:
            raise DatasetError(f"{meta_file}: version {version}, expected {PREPARED_VERSION}")
        loaded = {}
        for name, expected in arrays.items():
            path = folder / f"{name}.npy"
            try:
                record = parse_record(expected)
            except (KeyError, TypeError, ValueError) as error:
                raise DatasetError(f"{meta_file}: no record of {path.name} ({error})") from error
            why = check_file(path, record)
            if why is not None:
                raise DatasetError(why)
            try:
                array = np.load(path, mmap_mode="r")
            except (OSError, ValueError) as error:
                raise DatasetError(f"{path}: cannot be read as an array ({error})") from error
            if array.dtype.str != expected["dtype"] or list(array.shape) != expected["shape"]:
                raise DatasetError(
                    f"{path}: {array.dtype.str} {list(array.shape)}, expected "
                    f"{expected['dtype']} {expected['shape']}"
                )
            loaded[name] = array
        return cls(loaded)


def _pack(prepared: Sequence[PreparedInstance | None], window: int) -> dict[str, np.ndarray]:
    """Flat arrays of prepared instances (zeros and ``usable=False`` for missing ones)."""
    count = len(prepared)
    kept = [item for item in prepared if item is not None]
    pixels = np.zeros(count + 1, dtype=np.int64)
    pixels[1:] = np.cumsum([0 if item is None else item.depth.size for item in prepared])
    crop_sizes = [0 if item is None else item.crop.size for item in prepared]
    crop_offsets = np.concatenate([[0], np.cumsum(crop_sizes)[:-1]]).astype(np.int64)

    def per_instance(shape: tuple[int, ...], dtype, value) -> np.ndarray:
        array = np.zeros((count, *shape), dtype=dtype)
        for index, item in enumerate(prepared):
            if item is not None:
                array[index] = value(item)
        return array

    def joined(value, dtype) -> np.ndarray:
        parts = [np.asarray(value(item), dtype=dtype).ravel() for item in kept]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)

    def planes(value, shape: tuple[int, ...]) -> np.ndarray:
        def padded(item: PreparedInstance) -> np.ndarray:
            values = value(item.annotation).numpy()
            out = np.zeros((MAX_PLANES, *shape), dtype=np.float32)
            out[: values.shape[0]] = values
            return out

        return per_instance((MAX_PLANES, *shape), np.float32, padded)

    return {
        "usable": np.array([item is not None for item in prepared], dtype=bool),
        "frames": np.array([item.frame if item else "" for item in prepared], dtype=str),
        "instances": per_instance((), np.int64, lambda item: item.instance),
        "pixel_offsets": pixels,
        "rows": joined(lambda item: item.rows, np.int16),
        "cols": joined(lambda item: item.cols, np.int16),
        "depth": joined(lambda item: item.depth, np.float32),
        "boxes": per_instance((4,), np.int64, lambda item: item.box),
        "crop_offsets": crop_offsets,
        "crop_shapes": per_instance((2,), np.int64, lambda item: item.crop.shape[:2]),
        "crops": joined(lambda item: item.crop, np.uint8),
        "intrinsics": per_instance((3, 3), np.float32, lambda item: item.intrinsics),
        "depth_windows": per_instance((window, window), np.float32, lambda i: i.depth_window),
        "window_intrinsics": per_instance((3, 3), np.float32, lambda i: i.window_intrinsics),
        "class_id": per_instance((), np.int64, lambda item: item.annotation.class_id),
        "valid_pixels": per_instance((), np.int64, lambda item: item.annotation.valid_pixels),
        "occlusion": per_instance((), np.float64, lambda item: item.annotation.occlusion),
        "plane_count": per_instance(
            (), np.int64, lambda item: item.annotation.plane_normals.shape[0]
        ),
        "plane_normals": planes(lambda a: a.plane_normals, (3,)),
        "plane_points": planes(lambda a: a.plane_points, (3,)),
        "circumference": planes(lambda a: a.circumference, ()),
        "visible_circumference": planes(lambda a: a.visible_circumference, ()),
        "has_axis": per_instance((), bool, lambda item: item.annotation.axis is not None),
        "axis": per_instance(
            (3,),
            np.float32,
            lambda item: np.zeros(3) if item.annotation.axis is None else item.annotation.axis,
        ),
        "axis_point": per_instance(
            (3,),
            np.float32,
            lambda item: (
                np.zeros(3) if item.annotation.axis_point is None else item.annotation.axis_point
            ),
        ),
        "pose": per_instance((3, 4), np.float32, lambda item: item.annotation.pose),
    }

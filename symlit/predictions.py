"""The predictions file, ``predictions.jsonl``: one JSON object per instance.

    {"frame": "data/0001/000001", "class_id": 1, "instance": 0,
     "planes": [{"normal": [nx, ny, nz], "point": [x, y, z], "confidence": c}, ...]}

Camera frame, metres, planes best first. ``symlit.predict`` and ``symlit.evaluate`` write
it, ``symlit.evaluate predictions=FILE`` scores it; frame ids are accepted relative to
the dataset root or to its ``data/`` folder. JSON is read and written here only: inside,
planes are :class:`symlit.detections.FusedPlanes`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import torch

from symlit.data.ycb import DatasetError, normalise_frame_id
from symlit.detections import Detections, FusedPlanes


def planes_to_json(planes: FusedPlanes, index: int) -> list[dict[str, Any]]:
    """The real planes of one object, best first, as predictions-file entries."""
    entries = []
    for k in range(planes.mask.shape[1]):
        if planes.mask[index, k]:
            entries.append(
                {
                    "normal": [round(float(v), 6) for v in planes.normals[index, k]],
                    "point": [round(float(v), 6) for v in planes.points[index, k]],
                    "confidence": round(float(planes.confidence[index, k]), 6),
                }
            )
    return entries


def planes_from_json(rows: list[list[dict[str, Any]]], source: str | Path) -> FusedPlanes:
    """Pad a batch of predictions-file plane lists into :class:`FusedPlanes`."""
    size = max([len(r) for r in rows] + [1])
    normals = torch.zeros(len(rows), size, 3, dtype=torch.float64)
    points = torch.zeros_like(normals)
    confidence = torch.zeros(len(rows), size, dtype=torch.float64)
    mask = torch.zeros(len(rows), size, dtype=torch.bool)
    for b, entries in enumerate(rows):
        for k, plane in enumerate(entries):
            try:
                normals[b, k] = torch.tensor(plane["normal"], dtype=torch.float64)
                points[b, k] = torch.tensor(plane["point"], dtype=torch.float64)
                confidence[b, k] = float(plane["confidence"])
            except (KeyError, TypeError, ValueError, RuntimeError) as error:
                raise DatasetError(
                    f"{source}: a plane needs 'normal' [3], 'point' [3] and 'confidence', "
                    f"got {plane!r}"
                ) from error
            mask[b, k] = True
    normals = torch.nn.functional.normalize(normals, dim=-1)
    return FusedPlanes(normals, points, confidence, mask)


def prediction_rows(detections: Detections) -> list[dict[str, Any]]:
    """One predictions-file row per instance of ``detections``."""
    return [
        {
            "frame": frame,
            "class_id": int(detections.class_id[b]),
            "instance": instance,
            "planes": planes_to_json(detections.planes, b),
        }
        for b, (frame, instance) in enumerate(
            zip(detections.frame, detections.instance, strict=True)
        )
    ]


#: A row's instance: frame id, class id, and instance index (None where the row has none).
RowKey = tuple[str, int, int | None]


def _plane_problem(plane: Any) -> str | None:
    """What is wrong with one plane entry, or None."""
    if not isinstance(plane, dict):
        return f"a plane must be an object, got {plane!r}"
    for key in ("normal", "point"):
        value = plane.get(key)
        if not (isinstance(value, list) and len(value) == 3):
            return f"'{key}' must be 3 numbers, got {value!r}"
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in value):
            return f"'{key}' must be finite, got {value!r}"
    if math.hypot(*plane["normal"]) < 1e-9:
        return f"'normal' has length 0: {plane['normal']!r}"
    confidence = plane.get("confidence")
    if not (isinstance(confidence, int | float) and 0.0 <= confidence <= 1.0):
        return f"'confidence' must be a number in [0, 1], got {confidence!r}"
    return None


def read_predictions(path: str | Path) -> dict[RowKey, list[dict[str, Any]]]:
    """A predictions file, checked: ``(frame id, class id, instance) -> planes``.

    Frame ids are accepted in either form; ``instance`` may be left out (YCB-Video has one
    instance per class and frame). Every row needs ``planes`` (``[]`` for none), every
    plane a finite ``point``, a finite non-zero ``normal`` and a ``confidence`` in [0, 1];
    one row per instance. Anything else raises a :class:`DatasetError` naming the line.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: predictions file not found")
    table: dict[RowKey, list[dict[str, Any]]] = {}
    lines: dict[RowKey, int] = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            instance = row.get("instance")
            key = (
                normalise_frame_id(row["frame"]),
                int(row["class_id"]),
                None if instance is None else int(instance),
            )
            planes = row["planes"]
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as error:
            raise DatasetError(
                f"{path}:{number}: expected a JSON object with 'frame', 'class_id', "
                f"'planes' (and optionally 'instance'): {error!r}"
            ) from error
        if not isinstance(planes, list):
            raise DatasetError(f"{path}:{number}: 'planes' must be a list, got {planes!r}")
        for plane in planes:
            problem = _plane_problem(plane)
            if problem is not None:
                raise DatasetError(f"{path}:{number}: {problem}")
        if key in lines:
            raise DatasetError(
                f"{path}:{number}: a second row for frame {key[0]}, class {key[1]}, instance "
                f"{key[2]} (the first is line {lines[key]}); expected one row per instance"
            )
        lines[key] = number
        table[key] = planes
    return table


def check_rows_known(
    table: dict[RowKey, list[dict[str, Any]]],
    instances: list[tuple[str, int, int]],
    source: str | Path,
    skipped_frames: set[str],
) -> None:
    """Raise a :class:`DatasetError` when a row names no instance of ``instances``
    (frame, class id, instance) or two rows name one instance (with and without
    ``instance``). Rows of ``skipped_frames`` (unreadable, reported already) are let be."""
    known = set(instances)
    by_class = {(frame, class_id) for frame, class_id, _ in instances}
    unknown = [
        key
        for key in table
        if key[0] not in skipped_frames
        and (key not in known if key[2] is not None else key[:2] not in by_class)
    ]
    if unknown:
        frame, class_id, instance = unknown[0]
        raise DatasetError(
            f"{source}: {len(unknown)} row(s) name no instance of the split, e.g. frame "
            f"{frame}, class {class_id}, instance {instance} (expected the frames of the "
            "evaluated list)"
        )
    both = [key for key in table if key[2] is not None and (*key[:2], None) in table]
    if both:
        raise DatasetError(
            f"{source}: frame {both[0][0]}, class {both[0][1]} has rows with and without "
            "'instance'; expected one row per instance"
        )


def planes_of(table: dict[RowKey, list[dict[str, Any]]], key: RowKey) -> list[dict[str, Any]]:
    """The planes a file gives an instance (its row, else its frame and class's row
    without ``instance``; none if neither is there)."""
    return table.get(key, table.get((*key[:2], None), []))

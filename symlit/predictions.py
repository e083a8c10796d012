"""The predictions file, ``predictions.jsonl``: one JSON object per instance.

    {"frame": "data/0001/000001", "class_id": 1, "instance": 0,
     "planes": [{"normal": [nx, ny, nz], "point": [x, y, z], "confidence": c}, ...],
     "axes": [{"direction": [dx, dy, dz], "point": [x, y, z], "confidence": c}]}

Camera frame, metres, planes best first; ``axes`` only from methods that detect rotation
axes. ``symlit.predict`` and ``symlit.evaluate`` write it, ``symlit.evaluate
predictions=FILE`` scores it; frame ids are accepted relative to
the dataset root or to its ``data/`` folder. JSON is read and written here only: inside,
planes are :class:`symlit.detections.FusedPlanes` and axes :class:`~symlit.detections.FusedAxes`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import torch

from symlit.detections import Detections, FusedAxes, FusedPlanes
from symlit.errors import DatasetError
from symlit.frame_ids import normalise_frame_id

#: The entry keys of each kind of detection: its vector, its point, its confidence.
ENTRY_KEYS = {FusedPlanes: "normal", FusedAxes: "direction"}


def entries_to_json(found: FusedPlanes | FusedAxes, index: int) -> list[dict[str, Any]]:
    """The real planes (or axes) of one object, best first, as predictions-file entries."""
    return [
        {
            ENTRY_KEYS[type(found)]: [round(float(v), 6) for v in vector],
            "point": [round(float(v), 6) for v in point],
            "confidence": round(confidence, 6),
        }
        for vector, point, confidence in found.real(index)
    ]


def entries_from_json(
    rows: list[list[dict[str, Any]]], kind: type[FusedPlanes] | type[FusedAxes], source: str | Path
) -> FusedPlanes | FusedAxes:
    """Pad a batch of predictions-file entry lists into ``kind`` (float64)."""
    vector_key = ENTRY_KEYS[kind]
    size = max([len(r) for r in rows] + [1])
    vectors = torch.zeros(len(rows), size, 3, dtype=torch.float64)
    points = torch.zeros_like(vectors)
    confidence = torch.zeros(len(rows), size, dtype=torch.float64)
    mask = torch.zeros(len(rows), size, dtype=torch.bool)
    for b, entries in enumerate(rows):
        for k, entry in enumerate(entries):
            try:
                vectors[b, k] = torch.tensor(entry[vector_key], dtype=torch.float64)
                points[b, k] = torch.tensor(entry["point"], dtype=torch.float64)
                confidence[b, k] = float(entry["confidence"])
            except (KeyError, TypeError, ValueError, RuntimeError) as error:
                raise DatasetError(
                    f"{source}: an entry needs '{vector_key}' [3], 'point' [3] and "
                    f"'confidence', got {entry!r}"
                ) from error
            mask[b, k] = True
    vectors = torch.nn.functional.normalize(vectors, dim=-1)
    return kind(vectors, points, confidence, mask)


def prediction_rows(detections: Detections) -> list[dict[str, Any]]:
    """One predictions-file row per instance of ``detections``."""
    rows = []
    for b, (frame, instance) in enumerate(zip(detections.frame, detections.instance, strict=True)):
        row = {
            "frame": frame,
            "class_id": int(detections.class_id[b]),
            "instance": instance,
            "planes": entries_to_json(detections.planes, b),
        }
        if detections.axes is not None:
            row["axes"] = entries_to_json(detections.axes, b)
        rows.append(row)
    return rows


#: A row's instance: frame id, class id, and instance index (None where the row has none).
RowKey = tuple[str, int, int | None]
#: A row's detections: ``planes`` and, from methods that detect them, ``axes``.
RowEntries = dict[str, list[dict[str, Any]]]


def _entry_problem(entry: Any, vector_key: str) -> str | None:
    """What is wrong with one plane (``vector_key`` "normal") or axis ("direction") entry,
    or None."""
    what = "a plane" if vector_key == "normal" else "an axis"
    if not isinstance(entry, dict):
        return f"{what} must be an object, got {entry!r}"
    for key in (vector_key, "point"):
        value = entry.get(key)
        if not (isinstance(value, list) and len(value) == 3):
            return f"'{key}' must be 3 numbers, got {value!r}"
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in value):
            return f"'{key}' must be finite, got {value!r}"
    if math.hypot(*entry[vector_key]) < 1e-9:
        return f"'{vector_key}' has length 0: {entry[vector_key]!r}"
    confidence = entry.get("confidence")
    if not (isinstance(confidence, int | float) and 0.0 <= confidence <= 1.0):
        return f"'confidence' must be a number in [0, 1], got {confidence!r}"
    return None


def read_predictions(path: str | Path) -> dict[RowKey, RowEntries]:
    """A predictions file, checked: ``(frame id, class id, instance) -> entries``.

    Frame ids are accepted in either form; ``instance`` may be left out (YCB-Video has one
    instance per class and frame). Every row needs ``planes`` (``[]`` for none), every
    plane a finite ``point``, a finite non-zero ``normal`` and a ``confidence`` in [0, 1];
    ``axes``, where a row has them, the same with a ``direction``; one row per instance.
    Anything else raises a :class:`DatasetError` naming the line.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: predictions file not found")
    table: dict[RowKey, RowEntries] = {}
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
        entries = (
            {"planes": planes} if "axes" not in row else {"planes": planes, "axes": row["axes"]}
        )
        for name, vector_key in (("planes", "normal"), ("axes", "direction")):
            found = entries.get(name, [])
            if not isinstance(found, list):
                raise DatasetError(f"{path}:{number}: '{name}' must be a list, got {found!r}")
            for entry in found:
                problem = _entry_problem(entry, vector_key)
                if problem is not None:
                    raise DatasetError(f"{path}:{number}: {problem}")
        if key in lines:
            raise DatasetError(
                f"{path}:{number}: a second row for frame {key[0]}, class {key[1]}, instance "
                f"{key[2]} (the first is line {lines[key]}); expected one row per instance"
            )
        lines[key] = number
        table[key] = entries
    return table


def check_rows_known(
    table: dict[RowKey, RowEntries],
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


def entries_of(table: dict[RowKey, RowEntries], key: RowKey, name: str) -> list[dict[str, Any]]:
    """The ``planes`` or ``axes`` a file gives an instance (its row, else its frame and
    class's row without ``instance``; none if neither is there)."""
    return table.get(key, table.get((*key[:2], None), {})).get(name, [])


def has_axes(table: dict[RowKey, RowEntries]) -> bool:
    """Whether the file comes from a method that detects axes (a row has ``axes``)."""
    return any("axes" in entries for entries in table.values())

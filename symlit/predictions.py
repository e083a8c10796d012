"""The predictions file, ``predictions.jsonl``: one JSON object per instance.

    {"frame": "data/0001/000001", "class_id": 1, "instance": 0,
     "planes": [{"normal": [nx, ny, nz], "point": [x, y, z], "confidence": c}, ...]}

Camera frame, metres, planes best first. ``symlit.predict`` and ``symlit.evaluate`` write
it, ``symlit.evaluate predictions=FILE`` scores it; frame ids are accepted relative to
the dataset root or to its ``data/`` folder. JSON is read and written here only: inside,
planes are :class:`symlit.inference.FusedPlanes`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from symlit.data.ycb import DatasetError, normalise_frame_id
from symlit.inference import Detections, FusedPlanes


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


def read_predictions(path: str | Path) -> dict[tuple[str, int], list[dict[str, Any]]]:
    """A predictions file: ``(frame id, class id) -> planes``; frame ids in either form."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: predictions file not found")
    table: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            key = (normalise_frame_id(row["frame"]), int(row["class_id"]))
            table[key] = list(row.get("planes", []))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
            raise DatasetError(
                f"{path}:{number}: expected a JSON object with 'frame', 'class_id' and "
                f"'planes': {error}"
            ) from error
    return table

"""Data layer: YCB-Video-layout files -> instance samples -> batches.

The names below are imported on first use (PEP 562): the file reader and the renderer's
worker processes import :mod:`symlit.data.ycb` without paying for Lightning, which only
the data module needs.
"""

from __future__ import annotations

import importlib
from typing import Any

_SOURCES = {
    "Augmentation": "augment",
    "collate_samples": "collate",
    "SymmetryDataModule": "datamodule",
    "InstanceRef": "dataset",
    "SymmetryDataset": "dataset",
    "ObjectLibrary": "objects",
    "ObjectModel": "objects",
    "PreparedInstances": "prepared",
    "PreparedInstance": "samples",
    "Sample": "samples",
    "SampleConfig": "samples",
    "annotate_instance": "samples",
    "build_sample": "samples",
    "draw_sample": "samples",
    "prepare_instance": "samples",
    "DatasetError": "ycb",
    "MissingFileError": "ycb",
    "read_frame": "ycb",
    "read_frame_list": "ycb",
}

__all__ = sorted(_SOURCES)


def __getattr__(name: str) -> Any:
    if name not in _SOURCES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_SOURCES[name]}"), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_SOURCES))

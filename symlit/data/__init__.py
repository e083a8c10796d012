"""Data layer: YCB-Video-layout files -> instance samples -> batches."""

from symlit.data.augment import Augmentation
from symlit.data.collate import collate_samples
from symlit.data.datamodule import SymmetryDataModule
from symlit.data.dataset import InstanceRef, SymmetryDataset
from symlit.data.objects import ObjectLibrary, ObjectModel
from symlit.data.prepared import PreparedInstances
from symlit.data.samples import (
    PreparedInstance,
    Sample,
    SampleConfig,
    annotate_instance,
    build_sample,
    draw_sample,
    prepare_instance,
)
from symlit.data.ycb import DatasetError, MissingFileError, read_frame, read_frame_list

__all__ = [
    "Augmentation",
    "DatasetError",
    "InstanceRef",
    "MissingFileError",
    "ObjectLibrary",
    "ObjectModel",
    "PreparedInstance",
    "PreparedInstances",
    "Sample",
    "SampleConfig",
    "SymmetryDataModule",
    "SymmetryDataset",
    "annotate_instance",
    "build_sample",
    "collate_samples",
    "draw_sample",
    "prepare_instance",
    "read_frame",
    "read_frame_list",
]

"""Data layer: YCB-Video-layout files -> instance samples -> batches."""

from symlit.data.augment import Augmentation
from symlit.data.collate import collate_samples
from symlit.data.datamodule import SymmetryDataModule
from symlit.data.dataset import InstanceRef, SymmetryDataset
from symlit.data.objects import ObjectLibrary, ObjectModel
from symlit.data.samples import Sample, SampleConfig, annotate_instance, build_sample
from symlit.data.ycb import DatasetError, MissingFileError, read_frame, read_frame_list

__all__ = [
    "Augmentation",
    "DatasetError",
    "InstanceRef",
    "MissingFileError",
    "ObjectLibrary",
    "ObjectModel",
    "Sample",
    "SampleConfig",
    "SymmetryDataModule",
    "SymmetryDataset",
    "annotate_instance",
    "build_sample",
    "collate_samples",
    "read_frame",
    "read_frame_list",
]

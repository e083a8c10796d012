"""`SymmetryDataModule`: train/val/test instance datasets over a YCB-Video-layout root."""

from __future__ import annotations

import dataclasses
import inspect
import logging
import weakref
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch.utils.data import DataLoader

from symlit.data.augment import Augmentation
from symlit.data.collate import collate_samples
from symlit.data.dataset import SymmetryDataset, require_instances
from symlit.data.objects import ObjectLibrary
from symlit.data.sampler import FrameGroupedSampler, ResumableLoader
from symlit.data.samples import SampleConfig
from symlit.data.ycb import read_frame_list, resolve_list
from symlit.errors import ConfigError, is_integer, require

log = logging.getLogger(__name__)


def plain_values(value: Any) -> Any:
    """``value`` as plain Python (paths as strings, dataclasses as dicts, sequences as
    lists, recursively), fit for a checkpoint opened with ``weights_only``."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = {field.name: getattr(value, field.name) for field in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(key): plain_values(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [plain_values(item) for item in value]
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return str(value)


class SymmetryDataModule(L.LightningDataModule):
    """Object-instance samples for training, validation and testing.

    Batches come from :func:`symlit.data.collate.collate_samples`: crops zero-padded to
    the batch's largest (or all resized to ``crop_size``), planes padded to K_max = 3 with
    ``plane_mask``. Training batches follow a :class:`FrameGroupedSampler` (frames in random
    order, each frame's instances together), so a frame is decoded once per epoch, through a
    :class:`ResumableLoader`, so that a run resumed inside an epoch sees the batches it would
    have seen.

    Args:
        root: dataset root in the YCB-Video layout.
        train_list, val_list, test_list: frame lists (under ``root`` or paths); None skips
            that split.
        classes, symmetries, models_root: ``classes.txt``, ``symmetries.txt`` and the
            ``models/`` folder.
        meshes_root: the classes' textured meshes (``<class>/textured.obj``), whose
            colours the class templates carry, or None (a class without one: no colour).
        num_points: points per sample.
        min_valid_pixels: instances with fewer valid pixels are skipped.
        visibility_tolerance: depth tolerance of a visible model point, metres.
        circumference_band: near-plane band of a plane's cut, metres.
        depth_window, depth_window_scale: the depth window of each sample (pixels, and
            times the instance's box side) for verifying planes against free space.
        crop_size: None keeps DenseFusion crops; an int resizes crops to that square size.
        depth_gap: see :class:`symlit.data.samples.SampleConfig`.
        batch_size: samples per batch.
        num_workers: DataLoader worker processes.
        augmentation: training-time perturbations (see :class:`Augmentation`); None for none.
        seed: seeds point choice, augmentation and shuffling.
        skip_bad_frames: log and skip unreadable frames instead of raising.
        cache_dir: where the instance index is cached (``index/`` inside), or None.
        prepare_instances: cut the fixed part of every training and validation instance
            once and keep it in ``cache_dir`` (``instances/`` inside; in memory without a
            cache; see :class:`symlit.data.prepared.PreparedInstances`), so that an epoch
            only draws the random part; False reads the frames for every sample.
        holdout_classes: classes (names of ``classes.txt`` or ids) left out of the
            training and validation splits; None or empty: none.
        test_classes: the test split's classes: ``all``, ``seen`` (those not held out) or
            ``holdout`` (exactly the held-out ones).
    """

    def __init__(
        self,
        root: str | Path,
        train_list: str | Path | None,
        val_list: str | Path | None,
        test_list: str | Path | None,
        classes: str | Path,
        symmetries: str | Path,
        models_root: str | Path,
        meshes_root: str | Path | None,
        num_points: int,
        min_valid_pixels: int,
        visibility_tolerance: float,
        circumference_band: float,
        depth_window: int,
        depth_window_scale: float,
        *,
        crop_size: int | None,
        depth_gap: float | None,
        batch_size: int,
        num_workers: int,
        augmentation: Augmentation | None,
        seed: int,
        skip_bad_frames: bool,
        cache_dir: str | Path | None,
        prepare_instances: bool,
        holdout_classes: Sequence[str | int] | None,
        test_classes: str,
    ) -> None:
        arguments = {
            name: value for name, value in locals().items() if name not in ("self", "__class__")
        }
        super().__init__()
        # The settings in the checkpoints (plain values: they load with weights_only). Given
        # this frame, Lightning makes no frame object of its own, whose reference cycle
        # would keep this module (and its loaders' workers) alive until a collection.
        self.save_hyperparameters(plain_values(arguments), frame=inspect.currentframe())
        self.root = Path(root).expanduser()
        self.lists = {"fit": train_list, "validate": val_list, "test": test_list}
        self.classes = Path(classes).expanduser()
        self.symmetries = Path(symmetries).expanduser()
        self.models_root = Path(models_root).expanduser()
        self.meshes_root = None if meshes_root is None else Path(meshes_root).expanduser()
        self.circumference_band = circumference_band
        self.sample_config = SampleConfig(
            num_points=num_points,
            min_valid_pixels=min_valid_pixels,
            visibility_tolerance=visibility_tolerance,
            depth_window=depth_window,
            depth_window_scale=depth_window_scale,
            crop_size=crop_size,
            depth_gap=depth_gap,
        )
        require(
            is_integer(batch_size) and batch_size >= 1,
            "data.batch_size",
            batch_size,
            "an integer >= 1",
        )
        require(
            is_integer(num_workers) and num_workers >= 0,
            "data.num_workers",
            num_workers,
            "an integer >= 0",
        )
        require(
            test_classes in ("all", "seen", "holdout"),
            "data.test_classes",
            test_classes,
            "all, seen or holdout",
        )
        require(
            test_classes == "all" or bool(holdout_classes),
            "data.holdout_classes",
            holdout_classes,
            f"a list of classes for test_classes={test_classes}",
        )
        self.holdout_classes = list(holdout_classes or [])
        self.test_classes = test_classes
        self.augmentation = augmentation
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.seed = seed
        self.skip_bad_frames = skip_bad_frames
        cache_root = None if cache_dir is None else Path(cache_dir).expanduser()
        self.cache_dir = None if cache_root is None else cache_root / "index"
        self.prepare_instances = prepare_instances
        self.prepared_dir = None if cache_root is None else cache_root / "instances"
        self.objects: ObjectLibrary | None = None
        self.datasets: dict[str, SymmetryDataset] = {}
        self._shuffle_generator = torch.Generator().manual_seed(seed)
        self._train_loader: ResumableLoader | None = None
        self._order_state: dict[str, Any] | None = None  # a checkpoint's, for the next loader

    def _dataset(self, split: str) -> SymmetryDataset:
        if split not in self.datasets:
            dataset = self._build_dataset(split)
            self._require_instances(split, dataset)
            self.datasets[split] = dataset
        return self.datasets[split]

    def library(self) -> ObjectLibrary:
        """The class models and annotation of the data (read once; after
        :meth:`prepare_data`, which renders or converts the data of subclasses)."""
        if self.objects is None:
            self.objects = ObjectLibrary(
                self.classes,
                self.symmetries,
                self.models_root,
                self.circumference_band,
                self.meshes_root,
            )
        return self.objects

    def keep_whole_labels(self, classes: frozenset[int]) -> None:
        """Let the instances of ``classes`` keep every labelled pixel whatever
        ``depth_gap`` (the classes whose model the inference registers); before the
        splits are built."""
        if self.datasets:
            raise RuntimeError("keep_whole_labels comes before setup: the splits are built")
        self.sample_config = dataclasses.replace(self.sample_config, whole_label_classes=classes)
        if classes and self.sample_config.depth_gap is not None:
            log.info(
                "%d registered classes keep their whole labels; the others are cut at depth "
                "gaps over %g m",
                len(classes),
                self.sample_config.depth_gap,
            )

    def _build_dataset(self, split: str) -> SymmetryDataset:
        list_file = self.lists[split]
        if list_file is None:
            raise ValueError(f"no frame list configured for the {split!r} split")
        frames = read_frame_list(resolve_list(self.root, list_file))
        return SymmetryDataset(
            self.root,
            frames,
            self.library(),
            self.sample_config,
            classes=self._split_classes(split),
            augmentation=self.augmentation if split == "fit" else None,
            seed=self.seed,
            skip_bad_frames=self.skip_bad_frames,
            cache_dir=self.cache_dir,
            prepare=self.prepare_instances and split in ("fit", "validate"),
            prepared_dir=self.prepared_dir,
            prepare_workers=self.num_workers,
        )

    def _require_instances(self, split: str, dataset: SymmetryDataset) -> None:
        """Raise a :class:`DatasetError` naming the split's list when it holds no usable
        instance."""
        key = {"fit": "data.train_list", "validate": "data.val_list", "test": "data.test_list"}
        task = {"fit": "train on", "validate": "validate", "test": "evaluate"}[split]
        prepared = dataset.prepared
        count = len(dataset) if prepared is None else int(prepared.arrays["usable"].sum())
        require_instances(
            count,
            dataset.frames,
            dataset.skipped,
            f"{key[split]}={self.lists[split]} (under {self.root})",
            self.sample_config.min_valid_pixels,
            task,
        )

    def held_out(self) -> set[int]:
        """The ids of ``holdout_classes`` (names resolved through ``classes.txt``)."""
        names, ids = self.library().names, set()
        for entry in self.holdout_classes:
            if is_integer(entry) and 1 <= entry <= len(names):
                ids.add(int(entry))
            elif isinstance(entry, str) and entry in names:
                ids.add(names.index(entry) + 1)
            else:
                raise ConfigError(
                    f"data.holdout_classes: {entry!r} is not a class of {self.classes} "
                    f"(expected one of its names or ids 1..{len(names)})"
                )
        return ids

    def _split_classes(self, split: str) -> set[int] | None:
        """The classes a split keeps (None: all)."""
        held = self.held_out()
        if not held:
            return None
        everything = set(range(1, len(self.library().names) + 1))
        if split in ("fit", "validate"):
            return everything - held
        return {"all": None, "seen": everything - held, "holdout": held}[self.test_classes]

    def setup(self, stage: str | None = None) -> None:
        """Build the splits a stage needs (all configured ones when ``stage`` is None)."""
        stages = {
            "fit": ["fit", "validate"],
            "validate": ["validate"],
            "test": ["test"],
            "predict": ["test"],
            None: ["fit", "validate", "test"],
        }[stage]
        for split in stages:
            if self.lists[split] is not None:
                self._dataset(split)

    def _loader(self, split: str) -> DataLoader:
        return DataLoader(
            self._dataset(split),
            batch_size=self.batch_size,
            num_workers=self.num_workers,
            collate_fn=collate_samples,
            persistent_workers=self.num_workers > 0,
            drop_last=False,
        )

    def train_dataloader(self) -> ResumableLoader:
        """Shuffled by frame, each item's augmentation seeded by the order (resumable)."""
        dataset = self._dataset("fit")
        loader = ResumableLoader(
            dataset,
            sampler=FrameGroupedSampler(dataset.instances, self._shuffle_generator),
            # Weakly: the loader must not keep the data module (and through it, itself and
            # its persistent workers) alive in a cycle that only the garbage collector ends.
            epoch_length=partial(_epoch_length, weakref.ref(self)),
            batch_size=self.batch_size,
            num_workers=self.num_workers,
            collate_fn=collate_samples,
            # Workers draw nothing (the order seeds each item); their base seed is fixed.
            generator=torch.Generator().manual_seed(self.seed),
            persistent_workers=self.num_workers > 0,
            drop_last=False,
        )
        if self._order_state is not None:
            loader.load_state_dict(self._order_state)
            self._order_state = None
        self._train_loader = loader
        return loader

    def val_dataloader(self) -> DataLoader | list:
        return self._loader("validate") if self.lists["validate"] else []

    def test_dataloader(self) -> DataLoader:
        return self._loader("test")

    def predict_dataloader(self) -> DataLoader:
        return self.test_dataloader()

    def state_dict(self) -> dict[str, Any]:
        """The training order's place, saved with every checkpoint."""
        return {} if self._train_loader is None else {"order": self._train_loader.state_dict()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        # Lightning restores the loader's own state only when the loader is made after the
        # checkpoint is read, not when configure_optimizers asked for the run's length first
        # (the scheduler does); the datamodule's state is restored before either.
        order = state_dict.get("order")
        if not order:
            return
        if self.trainer is not None and self.trainer.world_size > 1:
            # Lightning shards the order with a sampler of its own under DDP.
            log.warning(
                "resuming under DDP: the epoch's training order is drawn anew (a resume "
                "inside an epoch is exact in a single process only)"
            )
            return
        if self._train_loader is None:
            self._order_state = order
        else:
            self._train_loader.load_state_dict(order)


def _epoch_length(owner: weakref.ref[SymmetryDataModule]) -> int | float | None:
    """The training batches of an epoch of the data module's trainer (None without one)."""
    datamodule = owner()
    trainer = None if datamodule is None else datamodule.trainer
    return None if trainer is None else trainer.num_training_batches

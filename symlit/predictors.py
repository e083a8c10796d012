"""Plane predictors: from batches of instance samples to :class:`Detections`.

One interface for every way symlit produces planes, used by ``symlit.predict`` and
``symlit.evaluate`` alike: :meth:`PlanePredictor.detect` takes a loader of collated
samples (with or without ground truth) and yields one :class:`Detections` per batch, in
the loader's order.

- :class:`NetworkPredictor`: a trained :class:`SymmetryModule` through ``trainer.predict``
  (batching, devices and precision as in training) and its ``predict_step``;
- :class:`GeometricPredictor`: the geometric baseline (Ecins et al.) on every valid pixel
  of each instance, with the frame's depth image (planes and, with ``axes``, the axis);
- :class:`RegistrationPredictor`: the class model alone, registered to each instance's
  points with no network (``method=registration``);
- :class:`FilePredictor`: planes read from a predictions file.
"""

from __future__ import annotations

import logging
import warnings
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Protocol

import lightning as L
import torch
from torch import Tensor
from torch.utils.data import DataLoader

from symlit.baselines.geometric import (
    GeometricConfig,
    axis_of_cloud,
    planes_of_cloud,
    prepare_cloud,
)
from symlit.callbacks import progress_bar
from symlit.class_prior import TemplateCandidates, TemplateConfig, template_candidates
from symlit.data.collate import point_grey
from symlit.data.objects import ObjectLibrary
from symlit.data.samples import observed_points
from symlit.data.ycb import Frame
from symlit.detections import Detections, FusedAxes, FusedPlanes
from symlit.errors import ConfigError
from symlit.geometry import Templates
from symlit.model.module import SymmetryModule
from symlit.network_planes import InferenceConfig
from symlit.predictions import RowEntries, RowKey, entries_from_json, entries_of, has_axes
from symlit.progress import with_progress


class PlanePredictor(Protocol):
    """Anything that detects planes on batches of instance samples."""

    def detect(self, loader: DataLoader) -> Iterator[Detections]:
        """One :class:`Detections` per non-empty batch of ``loader``, in order."""
        ...


class NetworkPredictor:
    """A trained network and the fusion of its outputs (``inference``).

    Args:
        module: the trained module (e.g. :func:`symlit.checkpoints.load_module`).
        inference: how planes are detected from the outputs.
        trainer: runs ``trainer.predict`` (its accelerator and precision).
        seed: seeds the fusion's random draws, once per run.
    """

    def __init__(
        self,
        module: SymmetryModule,
        inference: InferenceConfig,
        trainer: L.Trainer,
        seed: int,
    ) -> None:
        self.module = module
        self.inference = inference
        self.trainer = trainer
        self.seed = seed

    def detect(self, loader: DataLoader) -> Iterator[Detections]:
        self.module.inference = self.inference
        self.module.prediction_seed = self.seed
        for detections in self.trainer.predict(self.module, dataloaders=loader) or []:
            if detections is not None:
                yield detections


class GeometricPredictor:
    """The geometric baseline on each instance's pixels, with the frame's depth image.

    Each instance draws its random numbers from a seed of its own (``seed``, frame,
    instance), so its planes do not depend on which other instances are detected.

    Args:
        config: the baseline's parameters (``conf/baseline/geometric.yaml``).
        seed: base seed.
        frame: the frame of an id (the dataset's ``frame``), for all of an instance's
            pixels and the depth image.
    """

    def __init__(self, config: GeometricConfig, seed: int, frame: Callable[[str], Frame]) -> None:
        self.config = config
        self.seed = seed
        self.frame = frame

    def detect_instance(self, frame: Frame, instance: int) -> tuple[FusedPlanes, FusedAxes]:
        """The planes and the axis of one instance: (1, K) :class:`FusedPlanes` and (1, 1)
        :class:`FusedAxes` (none where ``config.axes`` is None)."""
        key = zlib.crc32(f"{frame.frame_id}/{instance}".encode())
        generator = torch.Generator().manual_seed(self.seed * 2**32 + key)
        depth = torch.from_numpy(frame.depth)
        intrinsics = torch.as_tensor(frame.meta.intrinsics, dtype=torch.float32)
        cloud = prepare_cloud(observed_points(frame, instance), self.config, generator)
        planes = planes_of_cloud(cloud, self.config, depth, intrinsics, generator)
        return planes, axis_of_cloud(cloud, self.config, depth, intrinsics, generator)

    def detect(self, loader: DataLoader) -> Iterator[Detections]:
        for batch in with_progress(loader, "Geometric baseline"):
            if batch is None:
                continue
            planes, axes = zip(
                *(
                    self.detect_instance(self.frame(frame_id), instance)
                    for frame_id, instance in zip(batch["frame"], batch["instance"], strict=True)
                ),
                strict=True,
            )
            axes_found = None if self.config.axes is None else FusedAxes.cat(axes)
            yield Detections.of_batch(batch, FusedPlanes.cat(planes), axes_found)


class RegistrationPredictor:
    """The class model registered to each instance's observed points, no network: the best
    pose's annotated planes and axis (:func:`symlit.class_prior.template_candidates`, the
    verified default's registration), the confidence of each its pose's inlier share times
    one minus its seen-through share times the plane's consensus (the share of the poses
    that explain the view about as well that pose it too). What the network adds is the
    gap to this.

    Args:
        templates: one row per class id (:meth:`symlit.data.objects.ObjectLibrary.templates`).
        config: the registration's settings (``inference.verification.templates``).
        seed: seeds the registered subset of each batch's points, once per run.
    """

    def __init__(self, templates: Templates, config: TemplateConfig, seed: int) -> None:
        self.templates = templates
        self.config = config
        self.seed = seed

    def detect(self, loader: DataLoader) -> Iterator[Detections]:
        generator = torch.Generator().manual_seed(self.seed)
        for batch in with_progress(loader, "Registration"):
            if batch is None:
                continue
            found = template_candidates(
                batch["points"],
                self.templates.rows(batch["class_id"]),
                batch["depth_window"],
                batch["window_intrinsics"],
                self.config,
                generator,
                point_grey(batch["rgb"], batch["choose"]),
            )
            yield Detections.of_batch(batch, best_pose_planes(batch["points"], found), found.axes)


def best_pose_planes(points: Tensor, found: TemplateCandidates) -> FusedPlanes:
    """``method=registration``'s planes: the best pose's planes of ``found``
    (:func:`template_candidates` of ``points``, (B, N, 3)), each through the foot of the
    object's centroid, confidence inliers x (1 - violation) x consensus."""
    best = slice(0, found.planes_per_pose)
    planes, mask = found.planes[:, best], found.mask[:, best]
    normals = planes[..., :3]
    centroid = points.mean(1, keepdim=True)
    offset = (normals * centroid).sum(-1, keepdim=True) + planes[..., 3:]
    score = found.inliers[:, best] * (1 - found.violation[:, best]) * found.consensus[:, best]
    return FusedPlanes(normals, centroid - offset * normals, torch.where(mask, score, 0.0), mask)


def registration_predictor(
    inference: InferenceConfig, objects: ObjectLibrary, seed: int
) -> RegistrationPredictor:
    """``method=registration``'s predictor: the templates of ``objects`` with the settings of
    ``inference.verification.templates``."""
    verification = inference.verification
    if verification is None or verification.templates is None:
        raise ConfigError(
            "method=registration registers the class models with "
            "inference.verification.templates: it may not be null"
        )
    config = verification.templates
    # Built once for every class, as the module's: the batches only pick rows.
    templates = objects.templates(config.points, verification.neighbours).with_grid(
        config.registration.grid_cells, config.registration.grid_neighbours
    )
    return RegistrationPredictor(templates, config, seed)


def accelerator(device: str) -> str:
    """Lightning's accelerator of a ``device`` setting (``auto``, ``cpu``, ``cuda``)."""
    accelerators = {"auto": "auto", "cpu": "cpu", "cuda": "gpu"}
    if device not in accelerators:
        raise ValueError(f"device={device!r} is not available (expected auto, cpu or cuda)")
    return accelerators[device]


def prediction_trainer(device: str, precision: str, progress: bool = True) -> L.Trainer:
    """A quiet Lightning trainer for ``trainer.predict`` on one device.

    Args:
        device: ``auto``, ``cpu`` or ``cuda``.
        precision: Lightning's precision (``32-true``, ``bf16-mixed``, ...).
        progress: show a progress bar.
    """
    chosen = accelerator(device)
    # Inference needs none of the trainer's start-up notes (devices found, tips).
    logging.getLogger("lightning.pytorch.utilities.rank_zero").setLevel(logging.WARNING)
    warnings.filterwarnings("ignore", message=".*LeafSpec.*is deprecated")
    return L.Trainer(
        accelerator=chosen,
        devices=1,
        precision=precision,
        logger=False,
        enable_checkpointing=False,
        enable_model_summary=False,
        enable_progress_bar=progress,
        callbacks=[progress_bar()] if progress else None,
    )


class FilePredictor:
    """Planes (and axes) read from a predictions file; instances missing from it have none.

    Args:
        table: ``(frame id, class id, instance) -> entries``
            (:func:`symlit.predictions.read_predictions`).
        source: the file, named in errors about its entries.
    """

    def __init__(self, table: dict[RowKey, RowEntries], source: Path) -> None:
        self.table = table
        self.source = source
        self.axes = has_axes(table)

    def detect(self, loader: DataLoader) -> Iterator[Detections]:
        for batch in with_progress(loader, "Scoring predictions"):
            if batch is None:
                continue
            keys = zip(batch["frame"], batch["class_id"].tolist(), batch["instance"], strict=True)
            keys = list(keys)
            planes = [entries_of(self.table, key, "planes") for key in keys]
            axes = [entries_of(self.table, key, "axes") for key in keys]
            yield Detections.of_batch(
                batch,
                entries_from_json(planes, FusedPlanes, self.source),
                entries_from_json(axes, FusedAxes, self.source) if self.axes else None,
            )

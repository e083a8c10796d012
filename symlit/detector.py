"""The detector as a Python object: arrays in, planes and axes out, the model loaded once.

    from symlit import Detector
    detector = Detector.from_checkpoint()      # the shipped model; or a path, overrides
    result = detector.detect(color, depth, mask, intrinsics, depth_scale=1000, class_ids=[...])
    result.planes[k]   # the planes of mask value k, best first: normal, point, confidence
    result.axes[k]     # its rotation axes: direction, point, confidence

``symlit.predict`` runs the same :class:`Detector` on files (one implementation): frames
-> :class:`~symlit.data.dataset.FrameInstanceDataset` -> batches -> the network and the
fusion (:class:`~symlit.predictors.NetworkPredictor`) or the geometric baseline ->
:class:`~symlit.detections.Detections`. Camera frame (OpenCV: x right, y down, z
forward), metres.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import DataLoader

from symlit.checkpoints import SHIPPED, checkpoint_path, load_module
from symlit.data.collate import collate_samples
from symlit.data.dataset import FrameInstanceDataset, FrameReader, require_instances
from symlit.data.objects import ObjectLibrary
from symlit.data.rgbd import rgbd_frame
from symlit.data.samples import SampleConfig
from symlit.data.ycb import Frame
from symlit.detections import Detections, FusedAxes, FusedPlanes
from symlit.errors import DatasetError, InputError, instantiate
from symlit.paths import CONFIG_DIR
from symlit.predictors import (
    GeometricPredictor,
    NetworkPredictor,
    RegistrationPredictor,
    accelerator,
    prediction_trainer,
    registration_predictor,
)

log = logging.getLogger(__name__)

METHODS = ("network", "geometric", "registration")


def require_method(method: str) -> None:
    """Raise a ``ValueError`` naming ``method`` unless it is one of :data:`METHODS`."""
    if method not in METHODS:
        raise ValueError(
            f"method={method!r} is not available (expected one of {', '.join(METHODS)})"
        )


@dataclass(frozen=True)
class Plane:
    """A reflective symmetry plane: (3,) unit ``normal`` and a (3,) ``point`` on it,
    camera frame, metres; ``confidence`` in [0, 1]."""

    normal: np.ndarray
    point: np.ndarray
    confidence: float


@dataclass(frozen=True)
class Axis:
    """A rotation axis: (3,) unit ``direction`` and a (3,) ``point`` on it, camera frame,
    metres; ``confidence`` in [0, 1]."""

    direction: np.ndarray
    point: np.ndarray
    confidence: float


@dataclass(frozen=True)
class FrameResult:
    """What the detector found on one frame, by mask value.

    Attributes:
        frame_id: the frame's id.
        class_ids: the class id of each detected mask value (0: unknown).
        planes: each detected mask value's planes, best first (empty: none found).
        axes: its rotation axes (empty where the method looks for none).
        skipped: the mask values left out, and why (too few pixels with depth).
    """

    frame_id: str
    class_ids: dict[int, int]
    planes: dict[int, list[Plane]]
    axes: dict[int, list[Axis]]
    skipped: dict[int, str]


def _entries(found: FusedPlanes | FusedAxes, index: int) -> list[Any]:
    kind = Plane if isinstance(found, FusedPlanes) else Axis
    return [
        kind(vector.double().numpy(), point.double().numpy(), confidence)
        for vector, point, confidence in found.real(index)
    ]


def predict_config(overrides: Sequence[str] = ()) -> DictConfig:
    """``conf/predict.yaml`` composed with ``overrides`` (Hydra override strings), also
    from inside another Hydra application (whose global state is put back)."""
    state = GlobalHydra.instance()
    held = state.hydra if state.is_initialized() else None
    state.clear()
    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            return compose("predict", overrides=list(overrides))
    finally:
        if held is not None:  # Hydra swaps the instance on exit: fetch it again
            GlobalHydra.instance().clear()
            GlobalHydra.instance().initialize(held)


def class_library(cfg: DictConfig) -> ObjectLibrary | None:
    """The class models and annotation under ``data.root`` (``data.classes``,
    ``data.symmetries``, ``data.models_root``; the meshes of ``data.meshes_root`` where
    there are some) where it has all three, else None."""
    if cfg.data.root is None:
        return None
    files = [Path(cfg.data[key]).expanduser() for key in ("classes", "symmetries", "models_root")]
    missing = [str(path) for path in files if not path.exists()]
    if missing:
        log.info("no class library (missing %s): the checkpoint's class priors", ", ".join(missing))
        return None
    return ObjectLibrary(*files, cfg.data.circumference_band, cfg.data.meshes_root)


class Detector:
    """Planes and axes of the instances of RGB-D frames, by the method of a predict
    config (``conf/predict.yaml``: ``method``, ``ckpt_path``, ``inference``, ``baseline``,
    ``data``, ``device``, ``precision``, ``seed``).

    Args:
        cfg: the composed config (:func:`predict_config`, or ``symlit.predict``'s).
    """

    def __init__(self, cfg: DictConfig) -> None:
        require_method(cfg.method)
        if cfg.method == "network" and not cfg.ckpt_path:
            raise ValueError(
                f"method=network needs ckpt_path=CKPT ({SHIPPED}: the shipped model; "
                "method=geometric needs none)"
            )
        accelerator(cfg.device)  # checked before any work
        self.cfg = cfg
        self.module = None
        settings: dict[str, Any] = {}
        if cfg.method == "network":
            self.checkpoint = checkpoint_path(cfg.ckpt_path)
            self.module, settings = load_module(self.checkpoint)
        data = {**OmegaConf.to_container(cfg.data, resolve=True), **settings}
        self.batch_size: int = data["batch_size"]
        self.num_workers: int = data["num_workers"]
        self.skip_bad_frames: bool = data["skip_bad_frames"]
        self.sample_config = SampleConfig(
            num_points=data["num_points"],
            min_valid_pixels=data["min_valid_pixels"],
            visibility_tolerance=data["visibility_tolerance"],
            depth_window=data["depth_window"],
            depth_window_scale=data["depth_window_scale"],
            crop_size=data["crop_size"],
            depth_gap=data["depth_gap"],
        )
        self._network: NetworkPredictor | None = None
        self._registration: RegistrationPredictor | None = None
        if self.module is not None:
            inference = instantiate(cfg.inference)
            library = class_library(cfg)
            if library is not None:  # as symlit.evaluate does, e.g. for an older checkpoint
                self.module.adopt_classes(library, inference.verification)
            self.sample_config = dataclasses.replace(
                self.sample_config,
                whole_label_classes=self.module.whole_label_classes(inference.verification),
            )
            trainer = prediction_trainer(cfg.device, cfg.precision, cfg.progress)
            self._network = NetworkPredictor(self.module, inference, trainer, cfg.seed)
        elif cfg.method == "registration":
            library = class_library(cfg)
            if library is None:
                raise InputError(
                    "method=registration needs the class models: data.root with classes.txt, "
                    "symmetries.txt and models/"
                )
            self._registration = registration_predictor(
                instantiate(cfg.inference), library, cfg.seed
            )
        else:
            self.baseline = instantiate(cfg.baseline)

    @classmethod
    def from_checkpoint(
        cls, path: str | Path = SHIPPED, *, device: str = "auto", overrides: Sequence[str] = ()
    ) -> Detector:
        """The network of a checkpoint of ``symlit.train`` (``default``: the shipped
        model) with the default inference; ``overrides`` as on the command line, e.g.
        ``["inference=paper"]`` or ``["data.root=../shared/ycb"]`` (its class models)."""
        settings = [f"ckpt_path={path}", f"device={device}", "progress=false"]
        return cls(predict_config([*settings, *overrides]))

    @classmethod
    def geometric(cls, overrides: Sequence[str] = ()) -> Detector:
        """The geometric baseline (Ecins et al.), ``conf/baseline/geometric.yaml``."""
        return cls(predict_config(["method=geometric", "progress=false", *overrides]))

    @property
    def num_classes(self) -> int | None:
        """The classes the network knows (ids 1..num_classes); None for the baseline."""
        return None if self.module is None else self.module.net.num_classes

    @property
    def class_names(self) -> list[str] | None:
        """The network's class names by id - 1, where its checkpoint stores them."""
        return None if self.module is None else self.module.class_names

    def instances(self, frame_ids: Sequence[str], read: FrameReader) -> FrameInstanceDataset:
        """The instances of the frames to detect on, checked before any long work."""
        dataset = FrameInstanceDataset(
            frame_ids, read, self.sample_config, self.cfg.seed, self.skip_bad_frames
        )
        known = self.num_classes
        largest = max((ref.class_id for ref in dataset.instances), default=0)
        if known is not None and largest > known:
            raise InputError(
                f"class_ids: {largest} is not a class of the model (expected 1..{known})"
            )
        unknown = any(ref.class_id == 0 for ref in dataset.instances)
        if self._registration is not None and unknown:
            raise InputError(
                "class_ids: missing, and method=registration registers each instance's class "
                "model: give class_ids=[...] (the class id of each mask value, in order)"
            )
        if self.module is not None and self.module.net.needs_class_ids and unknown:
            raise InputError(
                f"class_ids: missing, and the network of ckpt_path={self.cfg.ckpt_path} "
                "takes each instance's class (per-class heads or a class embedding): give "
                "class_ids=[...] (the class id of each mask value, in order)"
            )
        frames = self.cfg.get("frames")
        where = f"frames={frames}" if frames else "mask"
        try:
            require_instances(
                len(dataset),
                frame_ids,
                dataset.skipped,
                where,
                self.sample_config.min_valid_pixels,
                "detect",
            )
        except DatasetError as error:
            raise InputError(str(error)) from None
        return dataset

    def detect_instances(self, dataset: FrameInstanceDataset) -> Iterator[Detections]:
        """One :class:`Detections` per batch of ``dataset``, in its order."""
        loader = DataLoader(
            dataset,
            batch_size=self.batch_size,
            num_workers=self.num_workers if len({r.frame for r in dataset.instances}) > 1 else 0,
            collate_fn=collate_samples,
        )
        if self._network is not None:
            yield from self._network.detect(loader)
        elif self._registration is not None:
            yield from self._registration.detect(loader)
        else:
            yield from GeometricPredictor(self.baseline, self.cfg.seed, dataset.frame).detect(
                loader
            )

    def detect_frame(self, frame: Frame) -> FrameResult:
        """The planes and axes of one frame already read (e.g. :func:`rgbd_frame`)."""
        dataset = self.instances([frame.frame_id], lambda frame_id, load_color: frame)
        label = frame.meta.label_value
        class_ids, planes, axes = {}, {}, {}
        for detections in self.detect_instances(dataset):
            for b, instance in enumerate(detections.instance):
                value = label(instance)
                class_ids[value] = int(detections.class_id[b])
                planes[value] = _entries(detections.planes, b)
                axes[value] = [] if detections.axes is None else _entries(detections.axes, b)
        skipped = {
            label(instance): why for _, instance, why in dataset.skipped if instance is not None
        }
        return FrameResult(frame.frame_id, class_ids, planes, axes, skipped)

    def detect(
        self,
        color: np.ndarray | torch.Tensor,
        depth: np.ndarray | torch.Tensor,
        mask: np.ndarray | torch.Tensor,
        intrinsics: Sequence[float] | np.ndarray | torch.Tensor,
        depth_scale: float | None = 1000.0,
        class_ids: Sequence[int] | None = None,
        frame_id: str = "frame",
    ) -> FrameResult:
        """The planes and axes of each instance of one RGB-D frame.

        Args:
            color: (H, W, 3) uint8 RGB.
            depth: (H, W) uint16 in ``depth_scale`` units per metre (1000: millimetres),
                or float metres; 0 or non-finite: no reading.
            mask: (H, W) integer instance mask from any segmenter, value k = instance k,
                0 = background.
            intrinsics: ``[fx, fy, cx, cy]`` or the (3, 3) camera matrix, pixels.
            depth_scale: units per metre of a 16-bit depth.
            class_ids: the class id of mask value k at position k - 1 (the shipped model
                takes the class, by a class embedding: YCB-Video's ids, ``classes.txt``).
            frame_id: the frame's name in the result.

        Raises:
            ValueError: naming the argument, the value and what was expected.
        """
        arrays = [
            value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else value
            for value in (color, depth, mask, intrinsics)
        ]
        frame = rgbd_frame(*arrays, depth_scale, class_ids, frame_id)
        return self.detect_frame(frame)

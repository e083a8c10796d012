"""`SymmetryModule`: the two-stage training of the network (DESIGN.md section 3)."""

from __future__ import annotations

import logging
import math
import shutil
from collections.abc import Callable
from typing import Any

import lightning as L
import torch
from torch import Tensor
from torchmetrics import CatMetric, MetricCollection
from torchmetrics.classification import BinaryPrecision, BinaryRecall

from symlit.data.collate import point_grey, unnormalised
from symlit.detections import Detections, FusedAxes, FusedPlanes
from symlit.errors import is_number, require
from symlit.geometry import Templates, normal_angle_deg
from symlit.losses import (
    axis_loss,
    normal_loss,
    onplane_loss,
    onplane_targets,
    plane_distances,
    plane_set_loss,
    slab_loss,
)
from symlit.metrics import AxisPR, BinnedAUROC, SymmetryPR, occlusion_keys
from symlit.model.network import SymmetryNet
from symlit.network_planes import (
    InferenceConfig,
    class_axis_prior,
    class_plane_limits,
    detect_network,
)
from symlit.verification import VerificationConfig

log = logging.getLogger(__name__)

#: The layout of the checkpoints this version writes (``symlit_format``); a reader refuses
#: newer ones. Checkpoints without the key are format 1.
CHECKPOINT_FORMAT = 1


def compile_in_place(net: torch.nn.Module) -> bool:
    """``net.compile()`` (inductor; the parameters' names stay those of the plain module,
    so checkpoints load either way) where a C++ compiler is present for its CPU kernels;
    else a warning, and ``net`` stays eager. Returns whether it was compiled."""
    if not any(shutil.which(name) for name in ("c++", "g++", "clang++")):
        log.warning("model.compile_network: no C++ compiler on PATH; training stays eager")
        return False
    net.compile()
    return True


class SymmetryModule(L.LightningModule):
    """Trains :class:`SymmetryNet`: ``L = L_op`` in stage one, ``L_op + lambda L_nv`` in two;
    a network with plane proposals adds ``proposal_weight * L_pl`` in both, one with the axis
    head ``axis_weight * L_ax``.

    The stage (``self.stage``) is set by the :class:`symlit.callbacks.StageSwitch` callback
    and saved in checkpoints.

    Args:
        net: the network.
        optimizer: a partial optimiser, called with the parameters.
        scheduler: an optional partial learning-rate scheduler, called with the optimiser
            and ``total_steps`` (the run's optimiser steps) and stepped every step, e.g.
            :func:`symlit.model.schedule.warmup_cosine` or ``torch.optim.lr_scheduler.OneCycleLR``.
        eps1: on-plane distance of the labels, metres.
        eps2: looser distance of the normal loss, metres.
        confidence_threshold: P_th, the normal loss gate on ``P(p)``.
        normal_weight: lambda.
        proposal_weight: weight of the plane proposals' set loss
            (:func:`symlit.losses.plane_set_loss`; networks with plane proposals only).
        proposal_offset_scale: its offset scale, metres.
        pos_weight: BCE weight of on-plane points; None balances each batch.
        focal_gamma: the focal exponent of the on-plane loss (0: plain cross-entropy).
        slab_weight: weight of ``L_sl`` (:func:`symlit.losses.slab_loss`; 0: none).
        slab_bandwidth: its slab width, metres.
        slab_separation: its distance from a GT plane beyond which a slab is a rival, metres.
        slab_vote_distance: its normals' agreement scale (sign-free L1).
        image_log_points: points of the cloud drawn to TensorBoard each validation.
        pr_metric: plane-level evaluation run at every validation (the Table-1 figures of
            the planes detected with ``inference``), or None.
        inference: how planes are detected from the outputs (``conf/inference/``),
            needed with ``pr_metric``.
        pr_batches: the plane-level evaluation covers the first this many validation
            batches of each validation (None: all of them).
        compile_network: compile the network with ``torch.compile`` (inductor) when
            fitting starts; without a C++ compiler it warns and stays eager.
        axes: the network has the axis head: train ``L_ax``
            (:func:`symlit.losses.axis_loss`), score and detect axes. (What these meant
            in checkpoints written before them: :data:`symlit.checkpoints.LEGACY_MODEL_DEFAULTS`.)
        axis_weight: weight of ``L_ax``.
        axis_offset_scale: its foot-offset scale, metres.
    """

    def __init__(
        self,
        net: SymmetryNet,
        optimizer: Callable[..., torch.optim.Optimizer],
        eps1: float,
        eps2: float,
        confidence_threshold: float,
        normal_weight: float,
        proposal_weight: float,
        proposal_offset_scale: float,
        pos_weight: float | None,
        focal_gamma: float,
        slab_weight: float,
        slab_bandwidth: float,
        slab_separation: float,
        slab_vote_distance: float,
        scheduler: Callable[..., Any] | None,
        image_log_points: int,
        pr_batches: int | None,
        compile_network: bool,
        axes: bool,
        axis_weight: float,
        axis_offset_scale: float,
        pr_metric: SymmetryPR | None = None,
        inference: InferenceConfig | None = None,
    ) -> None:
        super().__init__()
        if axes != (net.axis_head is not None):
            raise ValueError(
                f"model.axes={axes} but model.net.axes={net.axis_head is not None}: set both alike"
            )
        for key, value in (
            ("eps1", eps1),
            ("eps2", eps2),
            ("proposal_offset_scale", proposal_offset_scale),
            ("axis_offset_scale", axis_offset_scale),
            ("slab_bandwidth", slab_bandwidth),
            ("slab_separation", slab_separation),
            ("slab_vote_distance", slab_vote_distance),
        ):
            require(is_number(value) and value > 0, f"model.{key}", value, "metres > 0")
        require(
            is_number(confidence_threshold) and 0 <= confidence_threshold < 1,
            "model.confidence_threshold",
            confidence_threshold,
            "a probability in [0, 1)",
        )
        for key, value in (
            ("normal_weight", normal_weight),
            ("proposal_weight", proposal_weight),
            ("axis_weight", axis_weight),
            ("slab_weight", slab_weight),
        ):
            require(is_number(value) and value >= 0, f"model.{key}", value, "a weight >= 0")
        require(
            is_number(focal_gamma) and focal_gamma >= 0,
            "model.focal_gamma",
            focal_gamma,
            "an exponent >= 0",
        )
        # Plain values only: checkpoints stay loadable with torch.load(weights_only=True).
        self.save_hyperparameters(
            ignore=["net", "optimizer", "scheduler", "pr_metric", "inference"]
        )
        if pr_metric is not None and inference is None:
            raise ValueError("SymmetryModule: a pr_metric needs an inference config")
        self.inference = inference
        self.pr_batches = pr_batches
        self.compile_network = compile_network
        self.net = net
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.eps1 = eps1
        self.eps2 = eps2
        self.confidence_threshold = confidence_threshold
        self.normal_weight = normal_weight
        self.pos_weight = pos_weight
        self.focal_gamma = focal_gamma
        self.slab_weight = slab_weight
        self.slab_bandwidth = slab_bandwidth
        self.slab_separation = slab_separation
        self.slab_vote_distance = slab_vote_distance
        self.proposal_weight = proposal_weight
        self.proposal_offset_scale = proposal_offset_scale
        self.axes = axes
        self.axis_weight = axis_weight
        self.axis_offset_scale = axis_offset_scale
        self.image_log_points = image_log_points
        self.stage = 1
        #: The Hydra config that builds this module, stored in checkpoints (set by train).
        self.model_config: dict[str, Any] | None = None
        #: The sample settings the network was trained on (num_points, crop_size).
        self.input_config: dict[str, Any] | None = None
        #: The classes left out of its training data (``data.holdout_classes``; set by train).
        self.holdout_classes: list[str | int] = []
        #: The class priors of the verification, from the class library of the training
        #: data when fitting starts (:meth:`use_classes`), stored in checkpoints: the class
        #: names, the annotated reflective planes per class (index 0: class 1) and the
        #: class models as registration templates (row c: class id c; where the
        #: verification uses them).
        self.class_names: list[str] | None = None
        self.planes_per_class: list[int] | None = None
        self.class_templates: Templates | None = None
        metrics = MetricCollection(
            {
                "onplane_auroc": BinnedAUROC(thresholds=200),
                "onplane_precision": BinaryPrecision(threshold=confidence_threshold),
                "onplane_recall": BinaryRecall(threshold=confidence_threshold),
            }
        )
        self.train_metrics = metrics.clone(prefix="train/")
        self.val_metrics = metrics.clone(prefix="val/")
        self.val_angles = CatMetric()
        self.pr_metric = pr_metric
        self.axis_metric = (
            AxisPR(
                pr_metric.distance_thresholds,
                pr_metric.angle_threshold,
                pr_metric.occlusion_edges,
                pr_metric.num_thresholds,
            )
            if axes and pr_metric is not None
            else None
        )
        self.val_axis_angles = CatMetric()
        #: Seeds the fusion's draws over a ``trainer.predict`` run (batches in order).
        self.prediction_seed = 0
        self._prediction_generator: torch.Generator | None = None
        self._registration_generator: torch.Generator | None = None
        self._axis_generator: torch.Generator | None = None

    def forward(self, batch: dict[str, Any]) -> dict[str, Tensor]:
        return self.net(batch["points"], batch["rgb"], batch["choose"], batch["class_id"])

    def _step(self, batch: dict[str, Any]) -> dict[str, Tensor]:
        outputs = self(batch)
        distances = plane_distances(
            batch["points"], batch["plane_normals"], batch["plane_points"], batch["plane_mask"]
        )
        labels, nearest = onplane_targets(distances, self.eps1)
        confidence = torch.sigmoid(outputs["onplane_logits"])
        loss_op = onplane_loss(outputs["onplane_logits"], labels, self.pos_weight, self.focal_gamma)
        loss_nv, gate = normal_loss(
            outputs["normals"],
            confidence,
            distances,
            batch["plane_normals"],
            self.eps2,
            self.confidence_threshold,
        )
        loss = loss_op + (self.normal_weight * loss_nv if self.stage >= 2 else 0.0)
        if self.slab_weight > 0:
            loss_sl = slab_loss(
                confidence,
                outputs["normals"],
                batch["points"],
                batch["plane_normals"],
                batch["plane_points"],
                batch["plane_mask"],
                self.slab_bandwidth,
                self.slab_separation,
                self.slab_vote_distance,
            )
            loss = loss + self.slab_weight * loss_sl
        else:
            loss_sl = loss.new_zeros(())
        if "proposal_normals" in outputs:
            loss_pl = plane_set_loss(
                outputs["proposal_normals"],
                outputs["proposal_points"],
                batch["plane_normals"],
                batch["plane_points"],
                batch["plane_mask"],
                batch["points"].mean(dim=1),
                self.proposal_offset_scale,
            )
            loss = loss + self.proposal_weight * loss_pl
        else:
            loss_pl = loss.new_zeros(())
        if "axis_logits" in outputs:
            loss_ax = axis_loss(
                outputs["axis_logits"],
                outputs["axis_directions"],
                outputs["axis_feet"],
                batch["points"],
                batch["axis"],
                batch["axis_point"],
                batch["has_axis"],
                self.axis_offset_scale,
            )["loss"]
            loss = loss + self.axis_weight * loss_ax
        else:
            loss_ax = loss.new_zeros(())
        return {
            "loss": loss,
            "loss_op": loss_op,
            "loss_nv": loss_nv,
            "loss_pl": loss_pl,
            "loss_sl": loss_sl,
            "loss_ax": loss_ax,
            "gate": gate,
            "labels": labels,
            "nearest": nearest,
            "confidence": confidence,
            "normals": outputs["normals"],
            "outputs": outputs,
        }

    def training_step(self, batch: dict[str, Any] | None, batch_idx: int):
        if batch is None:  # every sample of the batch was unreadable
            return None
        result = self._step(batch)
        size = len(batch["class_id"])
        self.log_dict(
            {
                "train/loss": result["loss"],
                "train/loss_op": result["loss_op"],
                "train/loss_nv": result["loss_nv"],
                "train/loss_pl": result["loss_pl"],
                **({"train/loss_sl": result["loss_sl"]} if self.slab_weight > 0 else {}),
                **({"train/loss_ax": result["loss_ax"]} if self.axes else {}),
                "stage": float(self.stage),
                "train/gate_open": result["gate"].float().mean(),
            },
            batch_size=size,
            prog_bar=False,
        )
        self.train_metrics.update(result["confidence"].flatten(), result["labels"].flatten())
        return result["loss"]

    def on_train_epoch_end(self) -> None:
        self.log_dict(self.train_metrics.compute())
        self.train_metrics.reset()

    def validation_step(self, batch: dict[str, Any] | None, batch_idx: int) -> None:
        if batch is None:
            return
        result = self._step(batch)
        size = len(batch["class_id"])
        self.log_dict(
            {
                "val/loss_op": result["loss_op"],
                "val/loss_nv": result["loss_nv"],
                "val/loss_pl": result["loss_pl"],
                **({"val/loss_sl": result["loss_sl"]} if self.slab_weight > 0 else {}),
                **({"val/loss_ax": result["loss_ax"]} if self.axes else {}),
            },
            batch_size=size,
            sync_dist=True,
        )
        self.val_metrics.update(result["confidence"].flatten(), result["labels"].flatten())
        labels = result["labels"]
        if labels.any():
            target = torch.gather(
                batch["plane_normals"], 1, result["nearest"][..., None].expand(-1, -1, 3)
            )
            self.val_angles.update(normal_angle_deg(result["normals"][labels], target[labels]))
        if self.pr_metric is not None and (self.pr_batches is None or batch_idx < self.pr_batches):
            generator = torch.Generator(device=self.device).manual_seed(batch_idx)
            planes, axes = self.detect(batch, result["outputs"], self.inference, generator)
            # The fusion measures millimetres: float32 even under mixed precision.
            with torch.autocast(self.device.type, enabled=False):
                self.pr_metric.update(
                    batch["plane_normals"],
                    batch["plane_points"],
                    batch["plane_mask"],
                    batch["occlusion"],
                    batch["visible_circumference"],
                    planes=planes,
                )
                if self.axis_metric is not None and axes is not None:
                    self._update_axes(batch, axes)
        if batch_idx == 0:
            self._log_images(batch, result)

    def _update_axes(self, batch: dict[str, Any], axes: FusedAxes) -> None:
        """The axis metric, and the angle of each found axis to its GT axis."""
        self.axis_metric.update(
            batch["axis"],
            batch["axis_point"],
            batch["has_axis"],
            batch["points"],
            batch["occlusion"],
            axes=axes,
        )
        scored = batch["has_axis"] & axes.mask[:, 0]
        if scored.any():
            self.val_axis_angles.update(
                normal_angle_deg(axes.directions[scored, 0], batch["axis"][scored])
            )

    def on_validation_epoch_end(self) -> None:
        metrics = self.val_metrics.compute()
        self.val_metrics.reset()
        angles = self.val_angles.compute() if self.val_angles.update_count else torch.tensor([])
        self.val_angles.reset()
        median = angles.median() if angles.numel() else torch.tensor(90.0)
        metrics["val/normal_angle_median_deg"] = median
        # One number for checkpoint selection: both heads must be good.
        metrics["val/quality"] = metrics["val/onplane_auroc"] * (1 - median / 90)
        self.log_dict({key: value.float() for key, value in metrics.items()})
        if self.pr_metric is not None and self.pr_metric.update_count:
            self._log_planes()
        if self.axis_metric is not None and self.axis_metric.update_count:
            self._log_axes()

    def _log_axes(self) -> None:
        """The axis metric's figures at the first d_th and the found axes' median angle
        error as scalars, its PR curves as a figure."""
        table = self.axis_metric.compute()
        first = f"{self.axis_metric.distance_thresholds[0]:.2f}"
        scalars = {
            f"val_axes/{key}/{name}@{first}": table[key][first][name]
            for key in self.axis_metric.bin_keys
            for name in ("precision", "recall", "pxr", "ap")
        }
        if self.val_axis_angles.update_count:
            scalars["val_axes/angle_median_deg"] = float(self.val_axis_angles.compute().median())
        self.val_axis_angles.reset()
        self.log_dict(scalars)
        writer = getattr(self.logger, "experiment", None)
        if writer is not None and hasattr(writer, "add_figure") and self.trainer.is_global_zero:
            writer.add_figure("val_axes/pr_curves", self.axis_metric.plot(table), self.global_step)
        self.axis_metric.reset()

    def _log_planes(self) -> None:
        """Table-1 figures at the first d_th as scalars, the PR curves as a figure."""
        table = self.pr_metric.compute()
        first = f"{self.pr_metric.distance_thresholds[0]:.2f}"
        scalars = {}
        for key in occlusion_keys(self.pr_metric.occlusion_edges):
            for name in ("precision", "recall", "pxr", "ap"):
                scalars[f"val_planes/{key}/{name}@{first}"] = table[key][first][name]
        self.log_dict(scalars)
        writer = getattr(self.logger, "experiment", None)
        if writer is not None and hasattr(writer, "add_figure") and self.trainer.is_global_zero:
            writer.add_figure("val_planes/pr_curves", self.pr_metric.plot(table), self.global_step)
        self.pr_metric.reset()

    def _log_images(self, batch: dict[str, Any], result: dict[str, Tensor]) -> None:
        writer = getattr(self.logger, "experiment", None)
        if writer is None or not hasattr(writer, "add_mesh"):
            return
        height, width = (int(v) for v in batch["crop_size"][0])
        rgb = unnormalised(batch["rgb"][:1, :, :height, :width].detach().cpu())[0]
        writer.add_image("val/rgb_crop", rgb, self.global_step)
        points = batch["points"][:1, : self.image_log_points].detach().cpu()
        shown = {"val/onplane_confidence": result["confidence"]}
        if "axis_logits" in result["outputs"]:
            shown["val/axis_probability"] = torch.sigmoid(result["outputs"]["axis_logits"])
        for tag, values in shown.items():
            value = values[:1, : self.image_log_points].detach().float().cpu()
            colours = torch.stack([value * 255, 40 + 0 * value, (1 - value) * 255], dim=-1)
            writer.add_mesh(
                tag, vertices=points, colors=colours.to(torch.uint8), global_step=self.global_step
            )

    def on_predict_start(self) -> None:
        if self.inference is None:
            raise ValueError("SymmetryModule.predict_step needs an inference config")
        self._prediction_generator = torch.Generator(device=self.device)
        self._prediction_generator.manual_seed(self.prediction_seed)
        # The class model's registration draws from a stream of its own: its poses are
        # those of method=registration with the same seed, whatever the network outputs.
        self._registration_generator = torch.Generator(device=self.device)
        self._registration_generator.manual_seed(self.prediction_seed)
        # So does the search of axes in the frame: the planes stay as they are without it.
        self._axis_generator = torch.Generator(device=self.device)
        self._axis_generator.manual_seed(self.prediction_seed)

    def predict_step(self, batch: dict[str, Any] | None, batch_idx: int) -> Detections | None:
        """The planes of a batch of instances (``self.inference``), or None for a batch
        whose samples were all unreadable."""
        if batch is None:
            return None
        outputs = self(batch)
        planes, axes = self.detect(
            batch,
            outputs,
            self.inference,
            self._prediction_generator,
            self._registration_generator,
            self._axis_generator,
        )
        return Detections.of_batch(batch, planes, axes)

    def detect(
        self,
        batch: dict[str, Any],
        outputs: dict[str, Tensor],
        inference: InferenceConfig,
        generator: torch.Generator,
        registration_generator: torch.Generator | None = None,
        axis_generator: torch.Generator | None = None,
    ) -> tuple[FusedPlanes, FusedAxes | None]:
        """The planes and axes of a batch from the network's ``outputs`` by ``inference``
        (:func:`symlit.network_planes.detect_network`), with this module's class priors
        (plane counts and templates of the batch's classes)."""
        # The fusion measures millimetres: float32 even under mixed precision.
        with torch.autocast(self.device.type, enabled=False):
            templates = self.templates_of(batch["class_id"], inference.verification)
            # Only the class templates' registration weighs the colours.
            colours = None if templates is None else point_grey(batch["rgb"], batch["choose"])
            return detect_network(
                batch["points"],
                outputs,
                batch["depth_window"],
                batch["window_intrinsics"],
                inference,
                generator,
                plane_limits=class_plane_limits(self.planes_per_class, batch["class_id"]),
                templates=templates,
                registration_generator=registration_generator,
                colours=colours,
                axis_generator=axis_generator,
                axis_prior=class_axis_prior(
                    None if self.class_templates is None else self.class_templates.axis_mask,
                    batch["class_id"],
                ),
            )

    def templates_of(
        self, class_ids: Tensor, verification: VerificationConfig | None
    ) -> Templates | None:
        """Each object's class template (:attr:`class_templates` rows) with the grid of
        ``verification``'s registration, or None where it uses no templates or there are
        none; a class id the templates do not cover gets row 0 (unknown: no planes)."""
        if self.class_templates is None or verification is None or verification.templates is None:
            return None
        registration = verification.templates.registration
        # Built once per grid size, for every class: the batches only pick rows.
        self.class_templates = self.class_templates.with_grid(
            registration.grid_cells, registration.grid_neighbours
        )
        known = (class_ids >= 0) & (class_ids < len(self.class_templates.points))
        return self.class_templates.rows(torch.where(known, class_ids, 0))

    def whole_label_classes(self, verification: VerificationConfig | None) -> frozenset[int]:
        """The class ids whose samples keep every labelled pixel under ``verification``:
        those whose template it registers (:attr:`class_templates` rows 1..), where its
        templates ask for whole labels; none otherwise."""
        templates = None if verification is None else verification.templates
        if self.class_templates is None or templates is None or not templates.whole_labels:
            return frozenset()
        return frozenset(range(1, len(self.class_templates.points)))

    def use_classes(self, objects: Any, verification: VerificationConfig | None) -> None:
        """Take the class priors from a class library
        (:class:`symlit.data.objects.ObjectLibrary`): its names, plane counts and, where
        ``verification`` uses them, its templates."""
        self.class_names = list(objects.names)
        self.planes_per_class = objects.planes_per_class()
        self.class_templates = None
        if verification is not None and verification.templates is not None:
            self.class_templates = objects.templates(
                verification.templates.points, verification.neighbours
            ).to(self.device)

    def adopt_classes(self, objects: Any, verification: VerificationConfig | None) -> bool:
        """:meth:`use_classes` where the priors held are not those of ``objects`` (other
        class names, or a checkpoint written before they were stored) or lack the
        templates ``verification`` uses (none, another number of model points, no axes
        where the library has them: a checkpoint written before they were stored, or no
        colours where the library has meshes and ``verification`` uses the colour);
        returns whether they were replaced."""
        templates = None if verification is None else verification.templates
        held = self.class_templates
        if self.class_names == list(objects.names) and (
            templates is None
            or (
                held is not None
                and held.points.shape[1] == templates.points
                and held.axis_mask is not None
                and held.axis_mask[1:].tolist() == objects.axis_per_class()
                and (
                    held.colours is not None
                    or templates.colour_margin is None
                    or not objects.has_meshes
                )
            )
        ):
            return False
        log.info("class priors (plane counts, templates) from the data's class library")
        self.use_classes(objects, verification)
        return True

    def on_fit_start(self) -> None:
        objects = getattr(self.trainer.datamodule, "objects", None)
        if objects is not None:
            verification = None if self.inference is None else self.inference.verification
            self.use_classes(objects, verification)
        if self.compile_network:
            compile_in_place(self.net)

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["symlit_format"] = CHECKPOINT_FORMAT
        checkpoint["stage"] = self.stage
        checkpoint["model_config"] = self.model_config
        checkpoint["input_config"] = self.input_config
        checkpoint["holdout_classes"] = self.holdout_classes
        checkpoint["class_names"] = self.class_names
        checkpoint["planes_per_class"] = self.planes_per_class
        if self.class_templates is not None:
            checkpoint["class_templates"] = {
                name: value.cpu() for name, value in self.class_templates.state().items()
            }

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self.stage = checkpoint.get("stage", 1)
        self.model_config = checkpoint.get("model_config", self.model_config)
        self.input_config = checkpoint.get("input_config", self.input_config)
        self.holdout_classes = list(checkpoint.get("holdout_classes") or [])
        self.class_names = checkpoint.get("class_names")
        self.planes_per_class = checkpoint.get("planes_per_class")
        templates = checkpoint.get("class_templates")
        held = self.class_templates
        # The best checkpoint validated at the end of a run holds the templates the run
        # used: they keep the grid built for them (a second or so for 20 classes).
        if templates is None:
            self.class_templates = None
        elif held is None or not held.holds(templates):
            self.class_templates = Templates.from_state(templates)

    def configure_optimizers(self):
        optimizer = self.optimizer_factory(params=self.parameters())
        if self.scheduler_factory is None:
            return optimizer
        estimated = self.trainer.estimated_stepping_batches
        if not math.isfinite(estimated):
            raise ValueError(
                "model.scheduler needs a finite run (trainer.max_epochs or trainer.max_steps)"
            )
        total_steps = int(estimated)
        scheduler = self.scheduler_factory(optimizer, total_steps=total_steps)
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": "step"},
        }

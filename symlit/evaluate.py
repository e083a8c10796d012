"""Evaluate plane detection by the paper's protocol: Table 1 and the PR curves.

    python -m symlit.evaluate [ckpt_path=CKPT] [data=ycb data.root=DIR] [out=DIR]
    python -m symlit.evaluate method=geometric [data=ycb data.root=DIR] [out=DIR]
    python -m symlit.evaluate predictions=FILE data=ycb data.root=DIR [out=DIR]

Writes ``predictions.jsonl`` (network and geometric runs), ``metrics.json``,
``pr_<bin>.png`` (one line per d_th) and ``planes_<k>.png`` (a few instances' points with
their predicted and GT planes) into ``out``, and prints P, R and PxR per occlusion bin
at the first d_th beside the paper's numbers. The planes come from the predictors of
``symlit.predict`` (:mod:`symlit.predictors`); every method is scored by one loop against
the ground truth of the same samples.
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Collection, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import hydra
import matplotlib.pyplot as plt
import numpy as np
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from rich.console import Console
from rich.table import Table
from torch import Tensor

from symlit.checkpoints import SHIPPED, checkpoint_path, load_module
from symlit.data.datamodule import SymmetryDataModule
from symlit.data.dataset import SymmetryDataset, skipped_report
from symlit.data.samples import observed_points
from symlit.detections import Detections
from symlit.detector import require_method
from symlit.errors import exit_on_bad_input, instantiate, is_integer, is_number, require
from symlit.metrics import AxisPR, SymmetryPR, occlusion_labels, precision_at
from symlit.paths import CONFIG_PATH
from symlit.plane_errors import (
    ANGLE_LIMITS,
    PlaneErrors,
    ReflectionPR,
    ShrecScores,
    SymmetryDistance,
)
from symlit.predictions import check_rows_known, prediction_rows, read_predictions
from symlit.predictors import (
    FilePredictor,
    GeometricPredictor,
    NetworkPredictor,
    PlanePredictor,
    accelerator,
    prediction_trainer,
    registration_predictor,
)
from symlit.visualize import draw_instance_planes

log = logging.getLogger(__name__)


#: The sections of ``metrics.json`` that ``metrics=[...]`` chooses from (Table 1, the
#: bin keys, is always there).
SECTIONS = ("fscore", "errors", "symmetrynet", "shrec", "sde", "axis_planes", "axes")


class Scoring:
    """Table 1 and the chosen :data:`SECTIONS` of a split (the one-to-one F1, the matched
    planes' errors, SymmetryNet's protocol, SHREC's MAP and PHC, the symmetry distance
    error), overall and, with ``per_class``, Table 1 per class and bin, its median angle
    error and the precision of its confident planes (the first ``d_th``; overall, per bin
    and ``d_th``).

    Args:
        sections: which of :data:`SECTIONS` to score.
        metric: Table 1's metric; the other figures take its settings (``axis_planes``:
            a copy of it that counts planes through a GT rotation axis as correct;
            ``axes``: :class:`AxisPR` with its thresholds and occlusion bins, scored where
            the method detects axes).
        reflection: SymmetryNet's protocol.
        shrec: the SHREC / Symmetria scores.
        sde: the symmetry distance errors.
        diagonals: (num_classes + 1,) each class's bounding-box diagonal, metres
            (:meth:`symlit.data.objects.ObjectLibrary.diagonals`).
        models: (num_classes + 1, M, 3) each class's model points, model frame
            (:meth:`symlit.data.objects.ObjectLibrary.sampled_points`).
        per_class: also score each class on its own.
        confident: the precision of the planes at least this confident (each bin's and
            each class's ``confident_precision``).
    """

    def __init__(
        self,
        sections: Collection[str],
        metric: SymmetryPR,
        reflection: ReflectionPR,
        shrec: ShrecScores,
        sde: SymmetryDistance,
        diagonals: Tensor,
        models: Tensor,
        per_class: bool,
        confident: float,
    ) -> None:
        self.sections = set(sections)
        self.metric = metric
        self.axis_metric = metric.clone()
        self.axis_metric.axis_planes = True
        self.axes = AxisPR(
            metric.distance_thresholds,
            metric.angle_threshold,
            metric.occlusion_edges,
            metric.num_thresholds,
        )
        self.errors = PlaneErrors.like(metric)
        self.reflection = reflection
        self.shrec = shrec
        self.sde = sde
        self.diagonals = diagonals
        self.models = models
        self.per_class = per_class
        self.confident = confident
        self.classes: dict[int, tuple[SymmetryPR, PlaneErrors, AxisPR]] = {}

    def _update(self, metrics: tuple[SymmetryPR, PlaneErrors], batch: Detections) -> None:
        pr, errors = metrics
        targets = batch.targets
        pr.update(
            targets["plane_normals"],
            targets["plane_points"],
            targets["plane_mask"],
            targets["occlusion"],
            targets["visible_circumference"],
            planes=batch.planes,
        )
        errors.update(
            targets["plane_normals"],
            targets["plane_points"],
            targets["plane_mask"],
            targets["occlusion"],
            planes=batch.planes,
        )

    def update(self, batch: Detections) -> None:
        """Score a batch against the ground truth its own samples carry."""
        self._update((self.metric, self.errors), batch)
        if "symmetrynet" in self.sections:
            self._update_reflection(batch)
        if "shrec" in self.sections:
            self._update_shrec(batch)
        if "sde" in self.sections:
            self._update_sde(batch)
        if "axes" in self.sections:
            _update_axes(self.axes, batch)
        if "axis_planes" in self.sections:
            targets = batch.targets
            self.axis_metric.update(
                targets["plane_normals"],
                targets["plane_points"],
                targets["plane_mask"],
                targets["occlusion"],
                targets["visible_circumference"],
                planes=batch.planes,
                axis=(targets["axis"], targets["axis_point"], targets["has_axis"]),
            )
        if not self.per_class:
            return
        for class_id in batch.class_id.unique().tolist():
            if class_id not in self.classes:
                pr, axes = self.metric.clone(), self.axes.clone()
                pr.reset()
                axes.reset()
                self.classes[class_id] = (pr, PlaneErrors.like(self.metric), axes)
            pr, errors, axes = self.classes[class_id]
            chosen = batch.select(batch.class_id == class_id)
            self._update((pr, errors), chosen)
            _update_axes(axes, chosen)

    def _update_reflection(self, batch: Detections) -> None:
        targets = batch.targets
        self.reflection.update(
            targets["points"],
            targets["plane_normals"],
            targets["plane_points"],
            targets["plane_mask"],
            targets["occlusion"],
            planes=batch.planes,
        )

    def _update_shrec(self, batch: Detections) -> None:
        targets = batch.targets
        self.shrec.update(
            targets["plane_normals"],
            targets["plane_points"],
            targets["plane_mask"],
            targets["occlusion"],
            self.diagonals[batch.class_id],
            planes=batch.planes,
        )

    def _update_sde(self, batch: Detections) -> None:
        targets = batch.targets
        self.sde.update(
            self.models[batch.class_id],
            targets["model_pose"],
            targets["plane_normals"],
            targets["plane_points"],
            targets["plane_mask"],
            targets["occlusion"],
            planes=batch.planes,
        )

    def _table(self, bin_keys: Sequence[str], result: dict[str, Any]) -> dict[str, Any]:
        """Table 1 per bin and ``d_th`` of a :meth:`SymmetryPR.compute` ``result``, each
        row with how often a confident plane is right (``confident_precision``)."""
        table = {key: result[key] for key in bin_keys}
        for bin_index, key in enumerate(bin_keys):
            for d_index, row in enumerate(table[key].values()):
                row["confident_precision"] = precision_at(
                    result["curves"], bin_index, d_index, self.confident
                )
        return table

    def compute(self, names: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
        """The sections of ``metrics.json`` (``per_class`` keyed by class id, with
        ``names[id - 1]``; ``axes`` only where the method detected axes), and Table 1's full
        result with its curves (for the plots)."""
        result = self.metric.compute()
        metrics: dict[str, Any] = self._table(self.metric.bin_keys, result)
        errors = self.errors.compute()
        sections = {
            "fscore": lambda: errors["fscore"],
            "errors": lambda: errors["errors"],
            "symmetrynet": self.reflection.compute,
            "shrec": self.shrec.compute,
            "sde": self.sde.compute,
            "axis_planes": lambda: self._table(self.metric.bin_keys, self.axis_metric.compute()),
            "axes": lambda: {
                key: value for key, value in self.axes.compute().items() if key != "curves"
            },
        }
        chosen = self.sections - (set() if self.axes.update_count else {"axes"})
        metrics.update({name: sections[name]() for name in SECTIONS if name in chosen})
        if self.per_class:
            first = f"{self.metric.distance_thresholds[0]:.2f}"
            metrics["per_class"] = {}
            figures = ("precision", "recall", "pxr", "ap", "num_gt")
            for class_id in sorted(self.classes):
                pr, errors, axes = self.classes[class_id]
                table = pr.compute()
                confident = precision_at(
                    table["curves"], pr.bin_keys.index("all"), 0, self.confident
                )
                metrics["per_class"][str(class_id)] = {
                    "name": names[class_id - 1],
                    **{key: table["all"][first][key] for key in figures},
                    "median_angle_deg": errors.compute()["errors"]["all"]["median_angle_deg"],
                    "confident_precision": confident,
                    "bins": {
                        key: {name: table[key][first][name] for name in figures}
                        for key in pr.bin_keys
                    },
                }
                if axes.update_count and axes.num_gt.sum() > 0:
                    found = axes.compute()["all"][first]
                    metrics["per_class"][str(class_id)]["axes"] = {
                        name: found[name] for name in figures
                    }
        return metrics, result


def _update_axes(metric: AxisPR, batch: Detections) -> None:
    """Score a batch's detected axes (none where the method detects none)."""
    if batch.axes is None:
        return
    targets = batch.targets
    metric.update(
        targets["axis"],
        targets["axis_point"],
        targets["has_axis"],
        targets["points"],
        targets["occlusion"],
        axes=batch.axes,
    )


def score(detections: Iterable[Detections], scoring: Scoring) -> Iterator[dict[str, Any]]:
    """Score every batch of detections; yields predictions-file rows, one per instance."""
    for batch in detections:
        scoring.update(batch)
        yield from prediction_rows(batch)


def draw_examples(
    dataset: SymmetryDataset, rows: list[dict[str, Any]], count: int, out: Path
) -> None:
    """``planes_<k>.png``: points with predicted and GT planes (and axes) of ``count``
    instances spread evenly over the split."""
    if count <= 0 or len(dataset) == 0:
        return
    table = {(row["frame"], row["instance"]): row for row in rows}
    picks = np.unique(np.linspace(0, len(dataset) - 1, count).round().astype(int))
    for number, (ref, frame, gt) in enumerate(dataset.observations(picks.tolist())):
        row = table.get((ref.frame, ref.instance), {})
        figure = draw_instance_planes(
            observed_points(frame, ref.instance),
            row.get("planes", []),
            gt.plane_normals,
            gt.plane_points,
            f"{ref.frame} class {ref.class_id}, occlusion {gt.occlusion:.0%}",
            predicted_axes=row.get("axes", []),
            gt_axis=None if gt.axis is None else (gt.axis, gt.axis_point),
        )
        figure.savefig(out / f"planes_{number}.png", dpi=100)
        plt.close(figure)


def print_table(
    metrics: dict[str, Any],
    reference: DictConfig | None,
    d_th: str,
    labels: dict[str, str],
    console,
    variant: str = "",
    items: str = "planes",
) -> None:
    """Table 1: P, R, PxR (and AP) per occlusion bin (``labels``:
    :func:`symlit.metrics.occlusion_labels`) at ``d_th``, the paper's in brackets (where
    ``reference`` gives it); of planes, or with ``items="axes"`` of axes."""
    if reference is not None and not set(reference) & set(labels):
        reference = None  # other bins than the paper's
    paper = "; the paper's on YCB-Video in brackets" if reference is not None else ""
    heading = "Table 1" if items == "planes" else "Rotation axes (Table 1's bins)"
    table = Table(
        title=f"{heading} at d_th = {d_th} m, 20 deg (P, R at the threshold "
        f"maximising P x R){variant}{paper}"
    )
    confident = items == "planes"
    columns = ("occlusion", "P", "R", "PxR", "AP", *(("confident P",) if confident else ()))
    for column in (*columns, f"GT {items}"):
        table.add_column(column, justify="right")
    # Table 1's order: the occlusion bins, then all.
    for key in (*list(labels)[1:], "all"):
        label = labels[key]
        row = metrics[key][d_th]
        paper = None if reference is None else reference.get(key)
        cells = []
        for name in ("precision", "recall", "pxr"):
            cell = f"{row[name]:.3f}"
            if paper is not None:
                cell += f" [{paper[name]:.3f}]"
            cells.append(cell)
        cells.append(f"{row['ap']:.3f}")
        if confident:
            value = row.get("confident_precision")
            cells.append("-" if value is None else f"{value:.3f}")
        table.add_row(label, *cells, str(row["num_gt"]))
    console.print(table)


def print_errors(metrics: dict[str, Any], d_th: str, labels: dict[str, str], console) -> None:
    """The one-to-one F1 and the matched planes' errors per occlusion bin."""
    table = Table(
        title=f"One-to-one F1 (Hungarian) and errors of the matched planes, d_th = {d_th} m"
    )
    for column in ("occlusion", "F1", "P", "R", "matched", "angle", "offset", "<= 5/10/15 deg"):
        table.add_column(column, justify="right")
    for key, label in labels.items():
        f1, error = metrics["fscore"][key], metrics["errors"][key]
        if error["matched"]:
            shares = "/".join(f"{error[f'within_{k:g}_deg']:.2f}" for k in ANGLE_LIMITS)
            angle = f"{error['median_angle_deg']:.1f} deg"
            offset = f"{error['median_offset_mm']:.1f} mm"
        else:
            shares = angle = offset = "-"
        table.add_row(
            label,
            f"{f1['f1']:.3f}",
            f"{f1['precision']:.3f}",
            f"{f1['recall']:.3f}",
            str(error["matched"]),
            angle,
            offset,
            shares,
        )
    console.print(table)


def print_symmetrynet(
    section: dict[str, Any], error_angle: float, labels: dict[str, str], console
) -> None:
    """SymmetryNet's protocol per occlusion bin."""
    table = Table(
        title=f"SymmetryNet's dense reflective error <= tan({error_angle:g} deg): "
        "P, R at the best P x R; F1 at its best"
    )
    for column in ("occlusion", "P", "R", "PxR", "F1", "AP", "GT planes"):
        table.add_column(column, justify="right")
    for key, label in labels.items():
        row = section[key]
        figures = [f"{row[name]:.3f}" for name in ("precision", "recall", "pxr", "f1", "ap")]
        table.add_row(label, *figures, str(row["num_gt"]))
    console.print(table)


def print_shrec(
    section: dict[str, Any], settings: DictConfig, labels: dict[str, str], console
) -> None:
    """SHREC / Symmetria MAP and PHC per occlusion bin."""
    table = Table(
        title=f"SHREC / Symmetria: 1 - |n . n_gt| <= {settings.theta:g}, offset <= "
        f"{settings.epsilon:g} x the bounding-box diagonal"
    )
    for column in ("occlusion", "MAP", "PHC", "instances"):
        table.add_column(column, justify="right")
    for key, label in labels.items():
        row = section[key]
        cells = ["-" if row[name] is None else f"{row[name]:.3f}" for name in ("map", "phc")]
        table.add_row(label, *cells, str(row["instances"]))
    console.print(table)


def print_sde(section: dict[str, Any], d_th: str, labels: dict[str, str], console) -> None:
    """The symmetry distance error of matched predictions and of the GT planes."""
    table = Table(
        title=f"Symmetry distance error on the posed model (mm): matched predictions "
        f"(d_th = {d_th} m, 20 deg) and the GT planes"
    )
    for column in ("occlusion", "matched", "median", "mean", "GT median", "GT mean"):
        table.add_column(column, justify="right")

    def mm(value: float | None) -> str:
        return "-" if value is None else f"{value:.1f}"

    for key, label in labels.items():
        predicted, truth = section[key]["predicted"], section[key]["gt"]
        table.add_row(
            label,
            str(predicted["count"]),
            mm(predicted["median_mm"]),
            mm(predicted["mean_mm"]),
            mm(truth["median_mm"]),
            mm(truth["mean_mm"]),
        )
    console.print(table)


def print_classes(per_class: dict[str, Any], d_th: str, console) -> None:
    """P, R, PxR, AP, the median angle error and the confident planes' precision per class
    (all bins)."""
    table = Table(title=f"Per class at d_th = {d_th} m, 20 deg")
    for column in ("class", "P", "R", "PxR", "AP", "angle", "confident P", "GT planes"):
        table.add_column(column, justify="right")
    for class_id, row in per_class.items():
        angle, confident = row["median_angle_deg"], row["confident_precision"]
        table.add_row(
            f"{class_id} {row['name']}",
            *(f"{row[key]:.3f}" for key in ("precision", "recall", "pxr", "ap")),
            "-" if angle is None else f"{angle:.1f} deg",
            "-" if confident is None else f"{confident:.3f}",
            str(row["num_gt"]),
        )
    console.print(table)


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Run the evaluation described by ``cfg`` and write its outputs; returns the metrics."""
    if not cfg.predictions:
        require_method(cfg.method)
        if cfg.method == "network" and not cfg.ckpt_path:
            raise ValueError("method=network needs ckpt_path=CKPT (or predictions=FILE)")
    accelerator(cfg.device)  # checked before any work
    angle = cfg.symmetrynet.error_angle
    theta, epsilon = cfg.shrec.theta, cfg.shrec.epsilon
    count = cfg.sde.model_points
    require(is_integer(count) and count >= 1, "sde.model_points", count, "an integer >= 1")
    require(is_number(theta) and 0 < theta < 1, "shrec.theta", theta, "a number in (0, 1)")
    require(is_number(epsilon) and epsilon > 0, "shrec.epsilon", epsilon, "a fraction > 0")
    require(
        is_number(angle) and 0 < angle < 90, "symmetrynet.error_angle", angle, "degrees in (0, 90)"
    )
    chosen = list(cfg.metrics)
    unknown = [name for name in chosen if name not in SECTIONS]
    require(not unknown, "metrics", unknown, f"names among {list(SECTIONS)}")
    splits = {"test": "all", "validate": "all", "seen": "seen", "holdout": "holdout"}
    require(cfg.split in splits, "split", cfg.split, "test, validate, seen or holdout")
    module, overrides = None, {}
    network = not cfg.predictions and cfg.method == "network"
    if network:
        module, overrides = load_module(cfg.ckpt_path)
        if str(cfg.ckpt_path) == SHIPPED:
            print(f"ckpt_path=default: the shipped model, {checkpoint_path(SHIPPED)}")
        # Feed the network samples like those it was trained on.
        log.info("sample settings from the checkpoint: %s", overrides)
    # seen / holdout: the test frames' instances of the classes kept / held out in training
    # (data.holdout_classes, else the checkpoint's).
    overrides["test_classes"] = splits[cfg.split]
    if module is not None and module.holdout_classes and not cfg.data.get("holdout_classes"):
        overrides["holdout_classes"] = module.holdout_classes
    datamodule: SymmetryDataModule = instantiate(cfg.data, **overrides)
    datamodule.prepare_data()
    inference = None
    if network:
        inference = instantiate(cfg.inference)
        # The objects scored are the data's classes: their models and annotation.
        module.adopt_classes(datamodule.library(), inference.verification)
        datamodule.keep_whole_labels(module.whole_label_classes(inference.verification))
    split = "validate" if cfg.split == "validate" else "test"
    datamodule.setup(split)
    dataset = datamodule.datasets[split]
    loader = datamodule.test_dataloader() if split == "test" else datamodule.val_dataloader()
    metric: SymmetryPR = instantiate(cfg.metric)
    predictor: PlanePredictor
    if cfg.predictions:
        source = Path(cfg.predictions)
        table = read_predictions(source)
        check_rows_known(
            table,
            [(ref.frame, ref.class_id, ref.instance) for ref in dataset.instances],
            source,
            {frame for frame, instance, _ in dataset.skipped if instance is None},
        )
        predictor = FilePredictor(table, source)
    elif network:
        trainer = prediction_trainer(cfg.device, cfg.precision)
        predictor = NetworkPredictor(module, inference, trainer, cfg.seed)
    elif cfg.method == "registration":
        predictor = registration_predictor(instantiate(cfg.inference), dataset.objects, cfg.seed)
    else:
        predictor = GeometricPredictor(instantiate(cfg.baseline), cfg.seed, dataset.frame)
    # Made only once every input has been checked: a bad input leaves no run folder behind.
    out = Path(cfg.out) if cfg.out else Path(HydraConfig.get().runtime.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    reflection = ReflectionPR(
        cfg.symmetrynet.error_angle, metric.occlusion_edges, metric.num_thresholds
    )
    shrec = ShrecScores(cfg.shrec.theta, cfg.shrec.epsilon, metric.occlusion_edges)
    sde = SymmetryDistance(
        metric.distance_thresholds[0], metric.angle_threshold, metric.occlusion_edges
    )
    objects = dataset.objects
    scoring = Scoring(
        chosen,
        metric,
        reflection,
        shrec,
        sde,
        objects.diagonals(),
        objects.sampled_points(cfg.sde.model_points),
        cfg.per_class,
        cfg.confident,
    )
    rows = score(predictor.detect(loader), scoring)
    written = []
    if cfg.predictions:
        written = list(rows)
        log.info("scored %d instances from %s", len(written), cfg.predictions)
    else:
        with (out / "predictions.jsonl").open("w") as stream:
            for row in rows:
                stream.write(json.dumps(row) + "\n")
                written.append(row)
    metrics, result = scoring.compute(dataset.objects.names)
    metrics["skipped"] = [
        {"frame": frame, "instance": instance, "reason": why}
        for frame, instance, why in dataset.skipped
    ]
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    for key in metric.bin_keys:
        figure = metric.plot(result, bins=[key])
        figure.savefig(out / f"pr_{key}.png", dpi=110)
        plt.close(figure)
    draw_examples(dataset, written, cfg.figures, out)
    first = f"{metric.distance_thresholds[0]:.2f}"
    console = Console(width=120)
    labels = occlusion_labels(metric.occlusion_edges)
    print_table(metrics, cfg.paper_table1, first, labels, console)
    if "fscore" in metrics and "errors" in metrics:
        print_errors(metrics, first, labels, console)
    if "symmetrynet" in metrics:
        print_symmetrynet(metrics["symmetrynet"], cfg.symmetrynet.error_angle, labels, console)
    if "shrec" in metrics:
        print_shrec(metrics["shrec"], cfg.shrec, labels, console)
    if "sde" in metrics:
        print_sde(metrics["sde"], first, labels, console)
    if "axis_planes" in metrics:
        variant = "; with planes through a GT rotation axis counted correct"
        print_table(metrics["axis_planes"], cfg.paper_table1, first, labels, console, variant)
    if "axes" in metrics:
        variant = "; the lines' distance measured over the object's extent"
        print_table(metrics["axes"], None, first, labels, console, variant, items="axes")
    elif "axes" in chosen:
        print("axes: none detected (a network without the axis head, or a predictions file)")
    if cfg.per_class:
        print_classes(metrics["per_class"], first, console)
    print(f"wrote {out / 'metrics.json'}")
    for line in skipped_report(dataset.skipped):
        print(line, file=sys.stderr)
    return metrics


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="evaluate")
def main(cfg: DictConfig) -> None:
    exit_on_bad_input(lambda: evaluate(cfg))


if __name__ == "__main__":
    main()

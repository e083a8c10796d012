"""Evaluate plane detection by the paper's protocol: Table 1 and the PR curves.

    python -m symlit.evaluate ckpt_path=CKPT [data=ycb data.root=DIR] [out=DIR]
    python -m symlit.evaluate method=geometric [data=ycb data.root=DIR] [out=DIR]
    python -m symlit.evaluate predictions=FILE data=ycb data.root=DIR [out=DIR]

Writes ``predictions.jsonl`` (network and geometric runs), ``metrics.json``,
``pr_<bin>.png`` (one line per d_th) and ``planes_<k>.png`` (a few instances' points with
their predicted and GT planes) into ``out``, and prints P, R and PxR per occlusion bin
at the first d_th beside the paper's numbers.
"""

from __future__ import annotations

import json
import logging
import sys
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import hydra
import matplotlib.pyplot as plt
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.progress import track
from rich.table import Table

from symlit.baselines.geometric import GeometricConfig, detect_planes
from symlit.data.datamodule import SymmetryDataModule
from symlit.data.dataset import InstanceRef, SymmetryDataset
from symlit.data.samples import InstanceAnnotation, observed_points, pad_planes, plane_mask
from symlit.data.ycb import DatasetError, Frame, normalise_frame_id
from symlit.inference import FusedPlanes
from symlit.metrics import BIN_KEYS, SymmetryPR
from symlit.model.module import SymmetryModule
from symlit.paths import CONFIG_DIR
from symlit.verification import InferenceConfig, class_plane_limits, detect_network_planes
from symlit.visualize import draw_instance_planes

log = logging.getLogger(__name__)


def load_module(
    ckpt_path: str | Path, device: torch.device
) -> tuple[SymmetryModule, dict[str, Any]]:
    """Rebuild a trained module from a checkpoint written by ``symlit.train``.

    Returns:
        the module (eval mode, on ``device``) and the sample settings it was trained with
        (``num_points``, ``crop_size``; empty for older checkpoints).
    """
    path = Path(ckpt_path)
    if not path.is_file():
        raise DatasetError(f"{path}: checkpoint not found")
    checkpoint = torch.load(path, map_location=device, weights_only=True)
    config = checkpoint.get("model_config")
    if config is None:
        raise DatasetError(f"{path}: no 'model_config' (expected a checkpoint of symlit.train)")
    module: SymmetryModule = hydra.utils.instantiate(config)
    module.load_state_dict(checkpoint["state_dict"])
    module.stage = checkpoint.get("stage", 1)
    module.planes_per_class = checkpoint.get("planes_per_class")
    if module.planes_per_class is None:
        log.info("%s holds no planes_per_class: the verification runs without a class prior", path)
    return module.to(device).eval(), checkpoint.get("input_config") or {}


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


def planes_from_json(rows: list[list[dict[str, Any]]], source: Path) -> FusedPlanes:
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


def _gt_tensors(annotations: list) -> dict[str, torch.Tensor]:
    """A batch of instance annotations, planes padded as in training batches."""
    return {
        "normals": torch.stack([pad_planes(gt.plane_normals) for gt in annotations]),
        "points": torch.stack([pad_planes(gt.plane_points) for gt in annotations]),
        "mask": torch.stack([plane_mask(gt.plane_normals.shape[0]) for gt in annotations]),
        "circumference": torch.stack([pad_planes(gt.visible_circumference) for gt in annotations]),
        "occlusion": torch.tensor([gt.occlusion for gt in annotations]),
    }


#: Plane detector of the file- and geometry-based methods: an instance and its frame to
#: predictions-file plane entries.
Predictor = Callable[[InstanceRef, Frame], list[dict[str, Any]]]


def score_instances(
    dataset: SymmetryDataset,
    predict: Predictor,
    metric: SymmetryPR,
    source: str,
    description: str,
    batch_size: int = 64,
) -> Iterator[dict[str, Any]]:
    """Predict planes for every instance of a dataset and score them against its GT.

    Args:
        dataset: the split.
        predict: planes of one instance.
        metric: updated in batches of ``batch_size`` instances.
        source: where the predictions come from (named in errors about them).
        description: progress-bar label.

    Yields:
        predictions-file rows, one per instance.
    """
    pending_rows: list[dict[str, Any]] = []
    pending_gt: list[InstanceAnnotation] = []

    def flush() -> None:
        gt = _gt_tensors(pending_gt)
        metric.update(
            gt["normals"],
            gt["points"],
            gt["mask"],
            gt["occlusion"],
            gt["circumference"],
            planes=planes_from_json([row["planes"] for row in pending_rows], source),
        )
        pending_rows.clear()
        pending_gt.clear()

    for ref, frame, gt in track(
        dataset.observations(), total=len(dataset), description=description, transient=True
    ):
        row = {
            "frame": ref.frame,
            "class_id": ref.class_id,
            "instance": ref.instance,
            "planes": predict(ref, frame),
        }
        pending_rows.append(row)
        pending_gt.append(gt)
        if len(pending_rows) == batch_size:
            flush()
        yield row
    if pending_rows:
        flush()


def file_predictor(table: dict[tuple[str, int], list[dict[str, Any]]]) -> Predictor:
    """Planes read from a predictions file; instances missing from it have none."""
    return lambda ref, frame: table.get((ref.frame, ref.class_id), [])


def geometric_predictor(config: GeometricConfig, seed: int) -> Predictor:
    """The geometric baseline on each instance's pixels, with the frame's depth image.

    Each instance draws its random numbers from a seed of its own (``seed``, frame, index),
    so its planes do not depend on which other instances are evaluated.
    """

    def predict(ref: InstanceRef, frame: Frame) -> list[dict[str, Any]]:
        key = zlib.crc32(f"{ref.frame}/{ref.instance}".encode())
        generator = torch.Generator().manual_seed(seed * 2**32 + key)
        planes = detect_planes(
            observed_points(frame, ref.class_id),
            config,
            depth=torch.from_numpy(frame.depth),
            intrinsics=torch.as_tensor(frame.meta.intrinsics, dtype=torch.float32),
            generator=generator,
        )
        return planes_to_json(planes, 0)

    return predict


def run_network(
    module: SymmetryModule,
    datamodule: SymmetryDataModule,
    split: str,
    metric: SymmetryPR,
    inference: InferenceConfig,
    device: torch.device,
    seed: int,
) -> Iterator[dict[str, Any]]:
    """Predict, detect planes and score every instance of a split; yields
    predictions-file rows."""
    loader = datamodule.test_dataloader() if split == "test" else datamodule.val_dataloader()
    generator = torch.Generator(device=device).manual_seed(seed)
    for batch in track(loader, description="Evaluating", transient=True):
        if batch is None:
            continue
        tensors = {k: v.to(device) for k, v in batch.items() if isinstance(v, torch.Tensor)}
        with torch.no_grad():
            outputs = module(tensors)
            planes = detect_network_planes(
                tensors["points"],
                outputs,
                tensors["depth_window"],
                tensors["window_intrinsics"],
                inference,
                generator,
                plane_limits=class_plane_limits(module.planes_per_class, tensors["class_id"]),
            )
        metric.update(
            tensors["plane_normals"],
            tensors["plane_points"],
            tensors["plane_mask"],
            tensors["occlusion"],
            tensors["visible_circumference"],
            planes=planes,
        )
        for b, (frame, instance) in enumerate(zip(batch["frame"], batch["instance"], strict=True)):
            yield {
                "frame": frame,
                "class_id": int(batch["class_id"][b]),
                "instance": int(instance),
                "planes": planes_to_json(planes, b),
            }


def draw_examples(
    dataset: SymmetryDataset, rows: list[dict[str, Any]], count: int, out: Path
) -> None:
    """``planes_<k>.png``: points with predicted and GT planes of ``count`` instances spread
    evenly over the split."""
    if count <= 0 or len(dataset) == 0:
        return
    table = {(row["frame"], row["instance"]): row["planes"] for row in rows}
    picks = np.unique(np.linspace(0, len(dataset) - 1, count).round().astype(int))
    for number, (ref, frame, gt) in enumerate(dataset.observations(picks.tolist())):
        figure = draw_instance_planes(
            observed_points(frame, ref.class_id),
            table.get((ref.frame, ref.instance), []),
            gt.plane_normals,
            gt.plane_points,
            f"{ref.frame} class {ref.class_id}, occlusion {gt.occlusion:.0%}",
        )
        figure.savefig(out / f"planes_{number}.png", dpi=100)
        plt.close(figure)


def print_table(metrics: dict[str, Any], reference: DictConfig, d_th: str, console) -> None:
    """Table 1: P, R, PxR (and AP) per occlusion bin at ``d_th``, the paper's in brackets."""
    table = Table(
        title=f"Table 1 at d_th = {d_th} m, 20 deg (P, R at the threshold "
        "maximising P x R); the paper's on YCB-Video in brackets"
    )
    for column in ("occlusion", "P", "R", "PxR", "AP", "GT planes"):
        table.add_column(column, justify="right")
    labels = {"occ_lt60": "< 60 %", "occ_60_80": "60-80 %", "occ_ge80": ">= 80 %", "all": "all"}
    for key, label in labels.items():
        row, paper = metrics[key][d_th], reference.get(key)
        cells = []
        for name in ("precision", "recall", "pxr"):
            cell = f"{row[name]:.3f}"
            if paper is not None:
                cell += f" [{paper[name]:.3f}]"
            cells.append(cell)
        table.add_row(label, *cells, f"{row['ap']:.3f}", str(row["num_gt"]))
    console.print(table)


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Run the evaluation described by ``cfg`` and write its outputs; returns the metrics."""
    if not cfg.predictions:
        if cfg.method not in ("network", "geometric"):
            raise ValueError(
                f"method={cfg.method!r} is not available (expected network or geometric)"
            )
        if cfg.method == "network" and not cfg.ckpt_path:
            raise ValueError("method=network needs ckpt_path=CKPT (or predictions=FILE)")
    out = Path(cfg.out) if cfg.out else Path(HydraConfig.get().runtime.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    module, overrides = None, {}
    network = not cfg.predictions and cfg.method == "network"
    if network:
        device = torch.device(
            ("cuda" if torch.cuda.is_available() else "cpu") if cfg.device == "auto" else cfg.device
        )
        module, overrides = load_module(cfg.ckpt_path, device)
        # Feed the network samples like those it was trained on.
        log.info("sample settings from the checkpoint: %s", overrides)
    datamodule: SymmetryDataModule = hydra.utils.instantiate(cfg.data, **overrides)
    datamodule.prepare_data()
    datamodule.setup("test" if cfg.split == "test" else "validate")
    metric: SymmetryPR = hydra.utils.instantiate(cfg.metric)
    split = "test" if cfg.split == "test" else "validate"
    if cfg.predictions:
        source = Path(cfg.predictions)
        rows = score_instances(
            datamodule.datasets[split],
            file_predictor(read_predictions(source)),
            metric,
            str(source),
            "Scoring predictions",
        )
        written = list(rows)
        log.info("scored %d instances from %s", len(written), source)
    else:
        if network:
            inference = InferenceConfig.from_mapping(OmegaConf.to_container(cfg.inference))
            rows = run_network(module, datamodule, split, metric, inference, device, cfg.seed)
        else:
            rows = score_instances(
                datamodule.datasets[split],
                geometric_predictor(GeometricConfig(**cfg.baseline), cfg.seed),
                metric,
                "the geometric baseline",
                "Geometric baseline",
            )
        written = []
        with (out / "predictions.jsonl").open("w") as stream:
            for row in rows:
                stream.write(json.dumps(row) + "\n")
                written.append(row)
    result = metric.compute()
    metrics = {key: result[key] for key in BIN_KEYS}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    for key in BIN_KEYS:
        figure = metric.plot(result, bins=[key])
        figure.savefig(out / f"pr_{key}.png", dpi=110)
        plt.close(figure)
    draw_examples(datamodule.datasets[split], written, cfg.figures, out)
    first = f"{metric.distance_thresholds[0]:.2f}"
    print_table(metrics, cfg.paper_table1, first, Console(width=120))
    print(f"wrote {out / 'metrics.json'}")
    return metrics


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="evaluate")
def main(cfg: DictConfig) -> None:
    try:
        evaluate(cfg)
    except (DatasetError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()

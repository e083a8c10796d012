"""Detect the symmetry planes of new frames: no ground truth needed.

    python -m symlit.predict ckpt_path=CKPT frames=LIST data.root=DIR [out=DIR]
    python -m symlit.predict ckpt_path=CKPT color=PNG depth=PNG mask=PNG \\
        intrinsics=[fx,fy,cx,cy] depth_scale=S [class_ids=[c1,c2,...]]
    python -m symlit.predict method=geometric ...   (the baseline: no checkpoint)

Frames in the YCB-Video layout take their instances from the label image and the camera
from ``-meta.mat``; a plain frame takes them from an instance mask of any segmenter and
the given intrinsics (:mod:`symlit.data.rgbd`). Writes into ``out``:
``predictions.jsonl`` (the format ``symlit.evaluate predictions=`` scores), per frame
``overlay_<frame>.png`` (the planes drawn on the colour image), and with ``views=[image,3d]``
``planes_<frame>_<k>.png`` (each instance's points and planes in 3-D).
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import hydra
import matplotlib.pyplot as plt
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import DataLoader

from symlit.checkpoints import load_module
from symlit.data.collate import collate_samples
from symlit.data.dataset import FrameInstanceDataset, FrameReader, skipped_report
from symlit.data.objects import ObjectLibrary
from symlit.data.rgbd import read_rgbd_frame
from symlit.data.samples import SampleConfig, observed_points, valid_pixel_mask
from symlit.data.ycb import (
    Frame,
    normalise_frame_id,
    read_classes,
    read_frame,
    read_frame_list,
    resolve_list,
)
from symlit.errors import exit_on_bad_input, instantiate
from symlit.paths import CONFIG_PATH
from symlit.predictions import prediction_rows
from symlit.predictors import (
    GeometricPredictor,
    NetworkPredictor,
    PlanePredictor,
    accelerator,
    prediction_trainer,
)
from symlit.visualize import InstanceDrawing, draw_frame_planes, draw_instance_planes

log = logging.getLogger(__name__)

PLAIN_KEYS = ("color", "depth", "mask")
VIEWS = ("image", "3d")


def open_frames(cfg: DictConfig, num_classes: int | None) -> tuple[list[str], FrameReader]:
    """The frame ids of ``cfg`` and a reader of them; the plain frame is read here, so
    that its errors come before any long work."""
    plain = [key for key in PLAIN_KEYS if cfg[key] is not None]
    if plain and cfg.frames is not None:
        raise ValueError("give frames=LIST (YCB-Video layout) or color=, depth=, mask=, not both")
    if plain:
        missing = [key for key in PLAIN_KEYS if cfg[key] is None]
        if missing:
            raise ValueError(
                f"a plain frame needs color=, depth= and mask=; missing: {', '.join(missing)}"
            )
        class_ids = None if cfg.class_ids is None else list(cfg.class_ids)
        frame = read_rgbd_frame(
            cfg.color, cfg.depth, cfg.mask, cfg.intrinsics, cfg.depth_scale, class_ids
        )
        if num_classes is not None and frame.meta.class_ids.max() > num_classes:
            raise ValueError(
                f"class_ids: {frame.meta.class_ids.max()} is not a class of the model "
                f"(expected 1..{num_classes})"
            )
        return [frame.frame_id], lambda frame_id, load_color: frame
    if cfg.frames is None:
        raise ValueError(
            "nothing to predict on: give frames=LIST data.root=DIR, or color=PNG depth=PNG "
            "mask=PNG intrinsics=[fx,fy,cx,cy] depth_scale=S"
        )
    if cfg.data.root is None:
        raise ValueError("frames=LIST needs data.root=DIR, the root of the YCB-Video layout")
    root = Path(cfg.data.root).expanduser()
    if isinstance(cfg.frames, str):
        frame_ids = read_frame_list(resolve_list(root, cfg.frames))
    else:
        frame_ids = [normalise_frame_id(str(entry)) for entry in cfg.frames]
    if not frame_ids:
        raise ValueError(f"frames={cfg.frames}: no frames listed")

    def read(frame_id: str, load_color: bool) -> Frame:
        return read_frame(root, frame_id, num_classes, load_color, annotated=False)

    return frame_ids, read


def class_library(cfg: DictConfig) -> ObjectLibrary | None:
    """The class models and annotation under ``data.root`` (``data.classes``,
    ``data.symmetries``, ``data.models_root``) where it has all three, else None."""
    if cfg.data.root is None:
        return None
    files = [Path(cfg.data[key]).expanduser() for key in ("classes", "symmetries", "models_root")]
    missing = [str(path) for path in files if not path.exists()]
    if missing:
        log.info("no class library (missing %s): the checkpoint's class priors", ", ".join(missing))
        return None
    return ObjectLibrary(*files, cfg.data.circumference_band)


def instance_labels(cfg: DictConfig) -> dict[int, str]:
    """Class names by id, from ``data.classes`` where that file exists."""
    if cfg.frames is None or cfg.data.root is None:
        return {}
    path = Path(str(cfg.data.classes)).expanduser()
    return dict(enumerate(read_classes(path), start=1)) if path.is_file() else {}


def frame_name(frame_id: str) -> str:
    """A file-name form of a frame id: ``data/0001/000001`` -> ``0001_000001``."""
    return frame_id.removeprefix("data/").replace("/", "_")


def frames_of(rows: Iterator[dict[str, Any]]) -> Iterator[tuple[str, list[dict[str, Any]]]]:
    """Consecutive rows grouped by frame."""
    current: list[dict[str, Any]] = []
    for row in rows:
        if current and current[0]["frame"] != row["frame"]:
            yield current[0]["frame"], current
            current = []
        current.append(row)
    if current:
        yield current[0]["frame"], current


def draw_frame(
    frame: Frame, rows: list[dict[str, Any]], names: dict[int, str], cfg: DictConfig, out: Path
) -> None:
    """``overlay_<frame>.png`` (``views`` image) and ``planes_<frame>_<k>.png`` (3d)."""
    drawings = []
    for row in rows:
        instance = row["instance"]
        pixel_rows, pixel_cols = np.nonzero(valid_pixel_mask(frame, instance))
        class_id = row["class_id"]
        if class_id in names:
            label = names[class_id]
        else:
            label = f"instance {frame.meta.label_value(instance)}"
            label += f", class {class_id}" if class_id else ""
        drawings.append(
            InstanceDrawing(
                label,
                pixel_rows,
                pixel_cols,
                observed_points(frame, instance),
                row["planes"],
                row.get("axes", []),
            )
        )
    if "image" in cfg.views:
        figure = draw_frame_planes(
            frame.color,
            drawings,
            cfg.overlay.min_confidence,
            cfg.overlay.faint,
            cfg.overlay.band,
            torch.as_tensor(frame.meta.intrinsics, dtype=torch.float64),
        )
        figure.savefig(out / f"overlay_{frame_name(frame.frame_id)}.png", dpi=figure.dpi)
        plt.close(figure)
    if "3d" in cfg.views:
        for drawing, row in zip(drawings, rows, strict=True):
            figure = draw_instance_planes(
                drawing.points,
                row["planes"],
                None,
                None,
                f"{frame.frame_id}, {drawing.label}",
                predicted_axes=drawing.axes,
            )
            figure.savefig(out / f"planes_{frame_name(frame.frame_id)}_{row['instance']}.png")
            plt.close(figure)


def predict(cfg: DictConfig) -> list[dict[str, Any]]:
    """Detect the planes of the frames of ``cfg`` and write its outputs; returns the
    predictions-file rows."""
    if cfg.method not in ("network", "geometric"):
        raise ValueError(f"method={cfg.method!r} is not available (expected network or geometric)")
    if cfg.method == "network" and not cfg.ckpt_path:
        raise ValueError("method=network needs ckpt_path=CKPT (method=geometric needs none)")
    unknown = sorted(set(cfg.views) - set(VIEWS))
    if unknown:
        raise ValueError(f"views: {unknown} not available (expected some of {list(VIEWS)})")
    accelerator(cfg.device)  # checked before any work
    module, sample_settings = None, {}
    if cfg.method == "network":
        module, sample_settings = load_module(cfg.ckpt_path)
    num_classes = None if module is None else module.net.num_classes
    frame_ids, read = open_frames(cfg, num_classes)
    data = {**OmegaConf.to_container(cfg.data, resolve=True), **sample_settings}
    config = SampleConfig(
        num_points=data["num_points"],
        min_valid_pixels=data["min_valid_pixels"],
        visibility_tolerance=data["visibility_tolerance"],
        depth_window=data["depth_window"],
        depth_window_scale=data["depth_window_scale"],
        crop_size=data["crop_size"],
    )
    dataset = FrameInstanceDataset(frame_ids, read, config, cfg.seed, data["skip_bad_frames"])
    unknown = any(ref.class_id == 0 for ref in dataset.instances)
    if module is not None and module.net.needs_class_ids and unknown:
        raise ValueError(
            f"{cfg.ckpt_path}: the network's heads are per class: give class_ids=[...] "
            "(the class id of each mask value, in order)"
        )
    if len(dataset) == 0:
        raise ValueError(
            f"no instance with at least data.min_valid_pixels = {config.min_valid_pixels} "
            f"pixels with depth in {len(frame_ids)} frame(s)"
        )
    out = Path(cfg.out) if cfg.out else Path(HydraConfig.get().runtime.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    loader = DataLoader(
        dataset,
        batch_size=data["batch_size"],
        num_workers=data["num_workers"] if len(frame_ids) > 1 else 0,
        collate_fn=collate_samples,
    )
    predictor: PlanePredictor
    if module is not None:
        inference = instantiate(cfg.inference)
        trainer = prediction_trainer(cfg.device, cfg.precision)
        library = class_library(cfg)
        if library is not None:  # as symlit.evaluate does, e.g. for an older checkpoint
            module.adopt_classes(library, inference.verification)
        predictor = NetworkPredictor(module, inference, trainer, cfg.seed)
    else:
        predictor = GeometricPredictor(instantiate(cfg.baseline), cfg.seed, dataset.frame)
    names = instance_labels(cfg)
    rows = (row for detections in predictor.detect(loader) for row in prediction_rows(detections))
    written: list[dict[str, Any]] = []
    with (out / "predictions.jsonl").open("w") as stream:
        for frame_id, frame_rows in frames_of(rows):
            for row in frame_rows:
                stream.write(json.dumps(row) + "\n")
            stream.flush()
            if cfg.views:
                draw_frame(dataset.frame(frame_id), frame_rows, names, cfg, out)
            written.extend(frame_rows)
    planes = sum(len(row["planes"]) for row in written)
    frames = len({row["frame"] for row in written})
    print(f"{planes} plane(s) on {len(written)} instance(s) of {frames} frame(s); wrote {out}")
    for line in skipped_report(dataset.skipped):
        print(line, file=sys.stderr)
    return written


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="predict")
def main(cfg: DictConfig) -> None:
    exit_on_bad_input(lambda: predict(cfg))


if __name__ == "__main__":
    main()

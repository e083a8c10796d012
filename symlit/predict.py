"""Detect the symmetry planes of new frames: no ground truth needed.

    python -m symlit.predict frames=LIST data.root=DIR [ckpt_path=CKPT] [out=DIR]
    python -m symlit.predict color=PNG depth=PNG mask=PNG \\
        intrinsics=[fx,fy,cx,cy] depth_scale=S [class_ids=[c1,c2,...]]
    python -m symlit.predict method=geometric ...   (the baseline: no checkpoint)
    python -m symlit.predict method=registration data.root=DIR ...   (the class models alone)

Without ``ckpt_path`` (``ckpt_path=default``) the model shipped with symlit detects
(docs/model_card.md). The work is :class:`symlit.detector.Detector`'s, as from Python.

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
from omegaconf import DictConfig

from symlit.checkpoints import SHIPPED
from symlit.data.dataset import FrameReader, skipped_report
from symlit.data.rgbd import read_rgbd_frame
from symlit.data.samples import observed_points, valid_pixel_mask
from symlit.data.ycb import (
    Frame,
    read_classes,
    read_frame,
    read_frame_list,
    resolve_list,
)
from symlit.detector import Detector
from symlit.errors import exit_on_bad_input
from symlit.frame_ids import normalise_frame_id
from symlit.paths import CONFIG_PATH
from symlit.predictions import prediction_rows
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
    unknown = sorted(set(cfg.views) - set(VIEWS))
    if unknown:
        raise ValueError(f"views: {unknown} not available (expected some of {list(VIEWS)})")
    detector = Detector(cfg)
    if detector.module is not None and str(cfg.ckpt_path) == SHIPPED:
        print(f"ckpt_path=default: the shipped model, {detector.checkpoint}")
    frame_ids, read = open_frames(cfg, detector.num_classes)
    dataset = detector.instances(frame_ids, read)
    out = Path(cfg.out) if cfg.out else Path(HydraConfig.get().runtime.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = instance_labels(cfg)
    rows = (
        row
        for detections in detector.detect_instances(dataset)
        for row in prediction_rows(detections)
    )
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

"""Can the colour tell apart the poses the shape cannot? Each real frame against the
renders of its own objects in their annotated poses and turned end over end.

    python benchmarks/colour_flips.py [--root ../shared/ycb] [--frames image_sets/real_val.txt] \
        [--meshes-root ROOT/meshes]

Renders each frame's objects with their textured meshes in the annotated poses (the
frame's digital twin, ``symlit.synth.twin``) and three times more with every object turned
by 180 degrees about one principal axis of its model through the middle of the model's
extent along the axes, a turn that lands a box or a can on itself. On each instance's
pixels labelled in the real frame and in both renders it compares the real grey levels
with the rendered ones by their correlation (blind to gain and offset, so to the light's
strength and the camera's exposure) and prints per class the median correlation in the
annotated pose, in the turned poses, the (instance, turn) pairs whose turn
lands on the shape (its rendered depth a median 1 cm or less from the annotated pose's)
and the share of those where the annotated pose's correlation is higher by 0.1 or more:
where the colour could decide what the shape cannot.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections import defaultdict

import cv2
import hydra
import numpy as np
import torch
from hydra import compose, initialize_config_dir

from symlit.data.ycb import Frame, read_frame, read_frame_list, resolve_list
from symlit.geometry.planes import principal_frame
from symlit.paths import CONFIG_DIR
from symlit.progress import with_progress
from symlit.synth.generate import model_classes, render_meshes_of
from symlit.synth.twin import render_twin

MIN_PIXELS = 200  # pixels an instance needs in both renders to be compared
SAME_SHAPE = 0.01  # m: a turn lands on the shape where the depths agree this closely (d_th)
MARGIN = 0.1  # correlation by which the annotated pose must win to decide


def turned(pose: np.ndarray, points: np.ndarray, axis: int) -> np.ndarray:
    """``pose`` (3, 4) with its model turned by 180 degrees about principal axis ``axis``
    of ``points`` (T, 3, model frame) through the middle of their extent."""
    centred = points - points.mean(0)
    frame = principal_frame(torch.as_tensor(centred)[None])[0].numpy()  # (3, 3) columns
    along = centred @ frame
    middle = points.mean(0) + frame @ ((along.min(0) + along.max(0)) / 2)
    direction = frame[:, axis]
    flip = 2 * np.outer(direction, direction) - np.eye(3)
    rotation = pose[:, :3] @ flip
    translation = pose[:, :3] @ (middle - flip @ middle) + pose[:, 3]
    return np.concatenate([rotation, translation[:, None]], 1)


def render_posed(classes, meshes, frame: Frame, poses: np.ndarray, scene, seed: list[int]):
    """The twin of ``frame`` with its objects in ``poses`` (N, 3, 4), drawn from ``seed``."""
    moved = dataclasses.replace(frame, meta=dataclasses.replace(frame.meta, poses=poses))
    return render_twin(classes, meshes, moved, scene, np.random.default_rng(seed))


def grey(color: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(color, cv2.COLOR_BGR2GRAY).astype(np.float64)


def correlation(first: np.ndarray, second: np.ndarray) -> float:
    first, second = first - first.mean(), second - second.mean()
    scale = np.sqrt((first**2).sum() * (second**2).sum())
    return float((first * second).sum() / scale) if scale > 0 else 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="../shared/ycb")
    parser.add_argument("--frames", default="image_sets/real_val.txt")
    parser.add_argument("--meshes-root", help="the textured meshes (default: ROOT/meshes)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    overrides = [f"root={args.root}", f"frames={args.frames}", "out=."]
    if args.meshes_root:
        overrides.append(f"meshes_root={args.meshes_root}")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("twin", overrides=overrides)
    scene = hydra.utils.instantiate(cfg.scene)
    classes = model_classes(cfg.models_root, cfg.symmetries, cfg.classes, cfg.meshes_root)
    meshes = render_meshes_of(classes)
    frame_ids = read_frame_list(resolve_list(args.root, args.frames))
    rows: dict[str, list[tuple[float, float, bool]]] = defaultdict(list)
    skipped: dict[str, int] = defaultdict(int)
    for number, frame_id in enumerate(with_progress(frame_ids, "Rendering")):
        frame = read_frame(args.root, frame_id, num_classes=len(classes))
        meta = frame.meta
        light = [args.seed, number]  # the same backdrop and light for every render
        annotated = render_posed(classes, meshes, frame, meta.poses, scene, light)
        real = grey(frame.color)
        for axis in range(3):
            poses = np.stack(
                [
                    turned(pose, classes[int(c) - 1].model_points, axis)
                    for pose, c in zip(meta.poses, meta.class_ids, strict=True)
                ]
            )
            flipped = render_posed(classes, meshes, frame, poses, scene, light)
            ids, counts = np.unique(meta.class_ids.astype(int), return_counts=True)
            for c, count in zip(ids.tolist(), counts.tolist(), strict=True):
                pixels = (frame.label == c) & (annotated.label == c) & (flipped.label == c)
                if count > 1 or pixels.sum() < MIN_PIXELS:  # a label that cannot tell them apart
                    skipped[classes[c - 1].name] += count
                    continue
                near = np.abs(annotated.depth[pixels].astype(float) - flipped.depth[pixels])
                same = np.median(near) / meta.depth_factor < SAME_SHAPE
                true_score = correlation(real[pixels], grey(annotated.color)[pixels])
                turn_score = correlation(real[pixels], grey(flipped.color)[pixels])
                rows[classes[c - 1].name].append((true_score, turn_score, same))
    print(f"{'class':24s} pairs  annotated  turned  shape-alike  of those decided by colour")
    for name in sorted(rows):
        values = np.array(rows[name], dtype=float)
        alike = values[:, 2] > 0
        decided = (values[alike, 0] >= values[alike, 1] + MARGIN).mean() if alike.any() else np.nan
        print(
            f"{name:24s} {len(values):5d}  {np.median(values[:, 0]):9.2f}  "
            f"{np.median(values[:, 1]):6.2f}  {int(alike.sum()):11d}  {decided:.2f}"
        )
    if skipped:
        print(
            f"skipped (instance, turn) pairs, fewer than {MIN_PIXELS} pixels seen in all three "
            "or a class twice in a frame: "
            + ", ".join(f"{name} {count}" for name, count in sorted(skipped.items()))
        )


if __name__ == "__main__":
    main()

"""Is a handle in view where the detector gets a handled object's plane wrong? Each
instance of one class in a YCB-layout split: the share of its handle the camera sees in
the annotated pose, beside the error of the top plane of an evaluation's predictions.

    python benchmarks/handle_view.py --root CACHE/synth/HASH --frames image_sets/test.txt \
        --predictions RUN/predictions.jsonl [--class-name 025_mug]

The class's axis is the direction in its one annotated plane about which its model
points' distance varies least (a mug's body is a surface of revolution); its handle is the
model points on the plane's side of the axis that most points stick out to, farther from
the axis than the body's radius (the median distance) by ``--reach`` (8 mm). A handle
point is seen where it projects into the frame onto a pixel labelled with the class whose
depth lies within 1 cm of the point's. The predictions are ``python -m symlit.evaluate``'s
``predictions.jsonl`` of the same split; a plane is wrong where its top-confidence plane
is off the annotated plane by more than Table 1's angle or first d_th (``conf/metric``: 20
degrees, 1 cm; :func:`symlit.geometry.plane_match_errors`). Prints each instance and
how many of the wrong ones show at least ``--seen`` (a quarter) of their handle: about
half of a handle faces away from the camera in any view, so 0.25 is half its visible side.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from symlit.data.ycb import (
    read_classes,
    read_frame,
    read_frame_list,
    read_model_points,
    read_symmetries,
    resolve_list,
)
from symlit.geometry import plane_match_errors
from symlit.paths import CONFIG_DIR

SAME_DEPTH = 0.01  # m: a projected handle point is the pixel's surface within this


def _single(vector) -> torch.Tensor:
    """(1, 1, 3) float64: one object's one plane vector, as plane_match_errors takes it."""
    return torch.as_tensor(vector, dtype=torch.float64).view(1, 1, 3)


def revolution_axis(points: np.ndarray, normal: np.ndarray, steps: int = 180) -> np.ndarray:
    """(3,) the unit direction in the plane of ``normal`` about which the distance of
    ``points`` (T, 3, centred) varies least."""
    first = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    first /= np.linalg.norm(first)
    second = np.cross(normal, first)
    best, best_spread = first, math.inf
    for angle in np.linspace(0.0, math.pi, steps, endpoint=False):
        axis = math.cos(angle) * first + math.sin(angle) * second
        radial = np.linalg.norm(points - np.outer(points @ axis, axis), axis=1)
        spread = float(np.std(radial))
        if spread < best_spread:
            best, best_spread = axis, spread
    return best


def handle_points(points: np.ndarray, center: np.ndarray, normal: np.ndarray, reach: float):
    """(T,) bool: the model points of the handle (see the module docstring)."""
    centred = points - center
    axis = revolution_axis(centred, normal)
    outward = np.cross(axis, normal)
    radial = centred - np.outer(centred @ axis, axis)
    distance = np.linalg.norm(radial, axis=1)
    side = radial @ outward
    body = float(np.median(distance))
    if side[distance > body + reach].mean() < 0:
        side = -side
    return side > body + reach


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", required=True, help="a YCB-layout root (e.g. the renders' cache)")
    parser.add_argument("--frames", default="image_sets/test.txt")
    parser.add_argument("--predictions", required=True, help="an evaluation's predictions.jsonl")
    parser.add_argument("--class-name", default="025_mug")
    parser.add_argument("--reach", type=float, default=0.008, help="m beyond the body's radius")
    parser.add_argument("--seen", type=float, default=0.25, help="share of the handle seen")
    args = parser.parse_args()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        metric = compose("evaluate").metric
    angle_limit, d_th = float(metric.angle_threshold), float(metric.distance_thresholds[0])

    root = Path(args.root)
    classes = read_classes(root / "classes.txt")
    if args.class_name not in classes:
        raise SystemExit(f"--class-name {args.class_name}: not in {root / 'classes.txt'}")
    class_id = classes.index(args.class_name) + 1
    annotation = read_symmetries(root / "symmetries.txt", len(classes))[class_id - 1]
    if len(annotation.normals) != 1:
        raise SystemExit(
            f"{args.class_name}: {len(annotation.normals)} annotated planes, expected one "
            "(a handled object's plane through its handle)"
        )
    model = read_model_points(root / "models" / args.class_name / "points.xyz")
    handle = handle_points(model, annotation.center, annotation.normals[0], args.reach)
    if not handle.any():
        raise SystemExit(f"{args.class_name}: no model point {args.reach} m beyond its body")
    predicted: dict[str, list[dict]] = {}
    for line in Path(args.predictions).read_text().splitlines():
        record = json.loads(line)
        if record["class_id"] == class_id:
            predicted[record["frame"]] = record["planes"]
    print(f"{args.class_name}: {int(handle.sum())} of {len(model)} model points are its handle")

    rows = []
    for frame_id in read_frame_list(resolve_list(root, args.frames)):
        frame = read_frame(root, frame_id, len(classes), load_color=False)
        instances = np.nonzero(frame.meta.class_ids == class_id)[0]
        if len(instances) == 0:
            continue
        if frame_id not in predicted:
            print(f"{frame_id}: skipped, no prediction for {args.class_name} (too few points)")
            continue
        pose = frame.meta.poses[instances[0]]
        camera = model[handle] @ pose[:, :3].T + pose[:, 3]
        pixels = camera @ frame.meta.intrinsics.T
        u = np.round(pixels[:, 0] / pixels[:, 2]).astype(int)
        v = np.round(pixels[:, 1] / pixels[:, 2]).astype(int)
        height, width = frame.depth.shape
        inside = (u >= 0) & (u < width) & (v >= 0) & (v < height) & (camera[:, 2] > 0)
        seen = np.zeros(len(camera), dtype=bool)
        depth = frame.depth[v[inside], u[inside]]
        labelled = frame.label[v[inside], u[inside]] == class_id
        seen[inside] = labelled & (np.abs(depth - camera[inside, 2]) < SAME_DEPTH)
        normal = pose[:, :3] @ annotation.normals[0]
        point = pose[:, :3] @ annotation.center + pose[:, 3]
        planes = predicted[frame_id]
        if planes:
            top = max(planes, key=lambda plane: plane["confidence"])

            angles, offsets = plane_match_errors(
                _single(top["normal"]), _single(top["point"]), _single(normal), _single(point)
            )
            angle, offset = float(angles), float(offsets)
            wrong = angle > angle_limit or offset > d_th
            error = f"{angle:5.1f} deg {offset * 1000:5.1f} mm conf {top['confidence']:.2f}"
        else:
            wrong, error = True, "no plane"
        rows.append((frame_id, float(seen.mean()), wrong))
        verdict = " WRONG" if wrong else ""
        print(f"{frame_id}: handle seen {seen.mean():.2f}, top plane {error}{verdict}")

    wrong = [row for row in rows if row[2]]
    in_view = [row for row in wrong if row[1] >= args.seen]
    print(
        f"{len(rows)} instances, {len(wrong)} with the top plane wrong; of those, "
        f"{len(in_view)} show at least {args.seen:.2f} of their handle"
    )
    right_in_view = [row for row in rows if not row[2] and row[1] >= args.seen]
    print(f"the right ones: {len(rows) - len(wrong)}, {len(right_in_view)} with the handle in view")


if __name__ == "__main__":
    main()

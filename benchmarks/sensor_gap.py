"""How real RGB-D frames differ from renders: depth holes, noise, quantisation, colour, edges.

    python benchmarks/sensor_gap.py --real ../shared/ycb --real-list image_sets/real_val.txt \
        --synth <cache_dir>/synth/<hash> [--synth-list image_sets/val.txt] [--frames 40] \
        [--real-twins DIR]

Per instance (label pixels, at least 50), over the frames of each list:

- ``holes``: share of the instance's label pixels without a depth reading;
- ``noise``: mean |second difference| / 2 of the depth along rows and columns between
  valid pixels, mm, differences over 1 cm left out as edges (zero on any plane: sensor
  noise, quantisation and surface roughness);
- ``step``: the smallest non-zero difference between the instance's depth values, mm
  (quantisation);
- ``edge``: share of the label's boundary pixels whose depth lies more than 2 cm from the
  instance's median depth (label edges that do not follow depth edges);
- ``colour std`` and ``saturation``: spread of the instance's colours (8-bit levels, mean
  over channels) and its mean HSV saturation;
- ``off twin`` (real frames, with ``--real-twins``: their digital twins from
  ``python -m symlit.synth twin``, which draw each object at its annotated pose): share of
  the instance's label pixels with depth in both whose depth lies more than 1 cm from the
  twin's. The twin's depth is where the annotated pose puts the object, so this is how far
  the labels (drawn from those poses) bleed off what the sensor saw; the renders' own
  figure is ``benchmarks/label_bleed.py``'s.

Prints the median of each over the instances of both sources.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import cv2
import numpy as np

from symlit.data.ycb import read_frame, read_frame_list


def instance_statistics(color: np.ndarray, depth: np.ndarray, mask: np.ndarray) -> dict:
    """The statistics of one instance (see the module docstring)."""
    valid = mask & (depth > 0)
    values = np.sort(np.unique(depth[valid]))
    steps = np.diff(values)
    # Local plane residual on 3 x 3 neighbourhoods of valid pixels, in depth units (a
    # second difference along rows and columns is zero on any plane).
    padded = np.where(valid, depth, np.nan)
    laplace_rows = padded[2:, 1:-1] - 2 * padded[1:-1, 1:-1] + padded[:-2, 1:-1]
    laplace_cols = padded[1:-1, 2:] - 2 * padded[1:-1, 1:-1] + padded[1:-1, :-2]
    residual = np.abs(np.concatenate([laplace_rows.ravel(), laplace_cols.ravel()])) / 2
    residual = residual[np.isfinite(residual) & (residual < 0.01)]
    boundary = mask & ~cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    median_depth = float(np.median(depth[valid])) if valid.any() else 0.0
    off = boundary & ((depth == 0) | (np.abs(depth - median_depth) > 0.02))
    hsv = cv2.cvtColor(color, cv2.COLOR_BGR2HSV)
    return {
        "holes": 1.0 - valid.sum() / mask.sum(),
        "noise": 1000 * float(residual.mean()) if residual.size else float("nan"),
        "step": 1000 * float(steps[steps > 0].min()) if (steps > 0).any() else float("nan"),
        "edge": off.sum() / max(boundary.sum(), 1),
        "colour std": float(color[mask].std(axis=0).mean()),
        "saturation": float(hsv[..., 1][mask].mean()),
    }


def source_statistics(
    root: Path, frame_list: str, frames: int, twins: Path | None = None
) -> dict[str, list[float]]:
    """Every instance's statistics over the first ``frames`` frames of a list."""
    classes = len((root / "classes.txt").read_text().split())
    table: dict[str, list[float]] = {}
    for frame_id in read_frame_list(root / frame_list)[:frames]:
        frame = read_frame(root, frame_id, classes)
        twin = None if twins is None else read_frame(twins, frame_id, classes, load_color=False)
        for class_id in frame.meta.class_ids.tolist():
            mask = frame.label == class_id
            if mask.sum() < 50:
                continue
            statistics_ = instance_statistics(frame.color, frame.depth, mask)
            if twin is not None:
                both = mask & (frame.depth > 0) & (twin.depth > 0)
                off = both & (np.abs(frame.depth - twin.depth) > 0.01)
                statistics_["off twin"] = off.sum() / max(both.sum(), 1)
            for key, value in statistics_.items():
                table.setdefault(key, []).append(float(value))
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, default=Path("../shared/ycb"))
    parser.add_argument("--real-list", default="image_sets/real_val.txt")
    parser.add_argument("--synth", type=Path, required=True)
    parser.add_argument("--synth-list", default="image_sets/val.txt")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--real-twins", type=Path, default=None)
    args = parser.parse_args()
    real = source_statistics(args.real, args.real_list, args.frames, args.real_twins)
    synth = source_statistics(args.synth, args.synth_list, args.frames)
    print(f"instances: real {len(real['holes'])}, renders {len(synth['holes'])} (medians)")
    print(f"{'':12s} {'real':>8s} {'renders':>8s}")
    for key in real:
        finite_real = [v for v in real[key] if np.isfinite(v)]
        finite_synth = [v for v in synth.get(key, [np.nan]) if np.isfinite(v)] or [np.nan]
        print(
            f"{key:12s} {statistics.median(finite_real):8.3f} "
            f"{statistics.median(finite_synth):8.3f}"
        )


if __name__ == "__main__":
    main()

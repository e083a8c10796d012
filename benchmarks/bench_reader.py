"""Time reading and sampling one instance, and drawing one from a prepared instance.

    python benchmarks/bench_reader.py [--root ../shared/ycb] [--repeats 50]

Each measurement of the first kind reads a frame from disk (colour, depth, label, meta; no
cache) and builds one instance's sample: DenseFusion crop resized to ``data.crop_size``,
1000 points, posed planes, occlusion degree and visible circumferences (what an epoch costs with
``data.prepare_instances=false``). The second kind draws a sample from the instance's
prepared fixed part (``symlit.data.samples.draw_sample``: what an epoch costs by default).
Training-time augmentation is on in both, as in a training epoch.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import OmegaConf

from symlit.data import ObjectLibrary, SampleConfig, build_sample, read_frame
from symlit.data.samples import draw_sample, prepare_instance
from symlit.data.ycb import read_frame_list
from symlit.paths import CONFIG_DIR


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).parents[1] / "../shared/ycb")
    parser.add_argument("--frames", default="image_sets/sample.txt")
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (a worker's view)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    root = args.root.resolve()
    objects = ObjectLibrary(root / "classes.txt", root / "symmetries.txt", root / "models", 0.004)
    data = OmegaConf.load(CONFIG_DIR / "data" / "base.yaml")
    config = SampleConfig(
        num_points=data.num_points,
        min_valid_pixels=data.min_valid_pixels,
        visibility_tolerance=data.visibility_tolerance,
        depth_window=data.depth_window,
        depth_window_scale=data.depth_window_scale,
        crop_size=data.crop_size,
    )
    augmentation = hydra.utils.instantiate(data.augmentation)
    rng = np.random.default_rng(0)
    frame_ids = read_frame_list(root / args.frames)
    # Warm the class models (loaded once per worker in a real run).
    first = read_frame(root, frame_ids[0], objects.num_classes)
    for class_id in first.meta.class_ids:
        objects[int(class_id)]
    timings, drawn = [], []
    for _ in range(args.repeats):
        for frame_id in frame_ids:
            for instance in range(len(first.meta.class_ids)):
                start = time.perf_counter()
                frame = read_frame(root, frame_id, objects.num_classes)
                model = objects[int(frame.meta.class_ids[instance])]
                build_sample(frame, instance, model, config, rng, augmentation)
                timings.append(time.perf_counter() - start)
                prepared = prepare_instance(frame, instance, model, config)
                start = time.perf_counter()
                draw_sample(prepared, config.num_points, rng, augmentation)
                drawn.append(time.perf_counter() - start)
    for what, values in (("read + sample", timings), ("draw from the prepared", drawn)):
        ms = np.array(values) * 1e3
        print(f"{what} one instance, {len(ms)} runs, {args.threads} torch thread(s):")
        print(
            f"  median {statistics.median(ms):.2f} ms, mean {ms.mean():.2f} ms, "
            f"p90 {np.percentile(ms, 90):.2f} ms, max {ms.max():.2f} ms"
        )


if __name__ == "__main__":
    main()

"""Time the geometric baseline per object (issue: at most 100 ms on a 2-core CPU).

    python benchmarks/bench_geometric.py [--instances 200] [--threads 2] [OVERRIDES...]

OVERRIDES are those of ``python -m symlit.evaluate`` (default: the default synthetic test
split, rendered once into the cache if needed), e.g. ``data=ycb data.root=DIR`` or
``data.models_root=../shared/ycb/models data.symmetries=../shared/ycb/symmetries.txt``.
Each measurement is what ``method=geometric`` does per instance once its frame is read:
lift its pixels, then normals, hypotheses, symmetric fitting, scoring against the depth
image, merging. Reading the frame is not included.
"""

from __future__ import annotations

import argparse
import statistics
import time

import hydra
import numpy as np
import torch
from hydra import compose, initialize_config_dir

from symlit.paths import CONFIG_DIR
from symlit.predictors import GeometricPredictor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=200)
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=args.overrides)
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup("test")
    config = hydra.utils.instantiate(cfg.baseline)
    dataset = datamodule.datasets["test"]
    predictor = GeometricPredictor(config, cfg.seed, dataset.frame)
    timings, sizes = [], []
    for ref, frame, _ in dataset.observations():
        start = time.perf_counter()
        predictor.detect_instance(frame, ref.instance)
        timings.append(time.perf_counter() - start)
        sizes.append(int(ref.valid_pixels))
        if len(timings) == args.instances + 1:
            break
    ms = np.array(timings[1:]) * 1e3  # the first call warms up torch and SciPy
    print(
        f"geometric baseline, {len(ms)} objects ({int(np.median(sizes))} pixels median, "
        f"{config.num_points} points used), {args.threads} torch thread(s):"
    )
    print(
        f"  median {statistics.median(ms):.1f} ms, mean {ms.mean():.1f} ms, "
        f"p90 {np.percentile(ms, 90):.1f} ms, max {ms.max():.1f} ms per object"
    )


if __name__ == "__main__":
    main()

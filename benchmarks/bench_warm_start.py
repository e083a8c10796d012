"""Warm start of a cached dataset with and without the checks of symlit's own cache files,
in one run.

    python benchmarks/bench_warm_start.py [--repeats 5] [overrides of conf/config.yaml, e.g.
        experiment=ycb data.cache_dir=DIR]

A warm start is what a run does with its data before the first step when everything is
cached: the datamodule built, ``prepare_data`` (the render's manifest checked) and
``setup("fit")`` (the instance index and the prepared instances opened and checked). The
run alternates starts with the checks and starts with them replaced by no-ops (the file
checks of the render and of the prepared stores), after one start that warms the caches
(and records a manifest for a render made before manifests existed); it reports the
median of each and the checks' share.
"""

from __future__ import annotations

import argparse
import statistics
import time
from contextlib import contextmanager

from hydra import compose, initialize_config_dir

import symlit.data.prepared as prepared
import symlit.synth.datamodule as synth_datamodule
from symlit.errors import instantiate
from symlit.paths import CONFIG_DIR


@contextmanager
def checks_off():
    """The cache-file checks replaced by no-ops."""
    saved = prepared.check_file, synth_datamodule.failed_files
    prepared.check_file = lambda path, record: None
    synth_datamodule.failed_files = lambda root, records: {}
    try:
        yield
    finally:
        prepared.check_file, synth_datamodule.failed_files = saved


def warm_start(cfg) -> float:
    start = time.perf_counter()
    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup("fit")
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args, overrides = parser.parse_known_args()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["data.num_workers=0", *overrides])
    first = warm_start(cfg)
    times: dict[str, list[float]] = {"with checks": [], "without": []}
    for _ in range(args.repeats):
        times["with checks"].append(warm_start(cfg))
        with checks_off():
            times["without"].append(warm_start(cfg))
    datamodule = instantiate(cfg.data)
    frames = len(list(datamodule.root.rglob("*-color.png")))
    checked, bare = (statistics.median(times[k]) for k in ("with checks", "without"))
    print(f"{datamodule.root}: {frames} rendered frames; first start {first:.2f} s")
    for name, values in times.items():
        each = ", ".join(f"{v:.3f}" for v in values)
        print(f"  {name}: median {statistics.median(values):.3f} s ({each})")
    print(f"  the checks add {checked - bare:+.3f} s, {100 * (checked - bare) / bare:+.1f} %")


if __name__ == "__main__":
    main()

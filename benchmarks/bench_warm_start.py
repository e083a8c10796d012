"""Warm start of a cached dataset with and without the checks of symlit's own cache files,
in one run.

    python benchmarks/bench_warm_start.py [--repeats 5] [overrides of conf/config.yaml, e.g.
        experiment=ycb data.cache_dir=DIR]

Two warm starts, everything cached, alternating starts with the checks and starts with
them replaced by no-ops (the file checks of the render and of the prepared stores), after
one start that warms the caches (and records a manifest for a render made before
manifests existed); the median of each and the checks' share:

- the data's: the datamodule built, ``prepare_data`` (the render's manifest checked) and
  ``setup("fit")`` (the instance index and the prepared instances opened and checked);
- a run's, in a process of its own: from the interpreter's start to the first training
  batch (imports, the config, the model, the trainer, the data, the batch).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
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


RUN_START = """
import sys
from hydra import compose, initialize_config_dir
import symlit.train  # what the command imports
from symlit.errors import instantiate
from symlit.paths import CONFIG_DIR
sys.path.insert(0, "benchmarks")
from bench_warm_start import checks_off
with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
    cfg = compose("config", overrides=["data.num_workers=0", *sys.argv[2:]])
datamodule = instantiate(cfg.data)
parts = {"pr_metric": instantiate(cfg.metric), "inference": instantiate(cfg.inference)}
model = instantiate(cfg.model, **parts)
trainer = instantiate(cfg.trainer, logger=False, default_root_dir="/tmp/bench_warm_start")
if sys.argv[1] == "off":
    with checks_off():
        datamodule.prepare_data()
        datamodule.setup("fit")
else:
    datamodule.prepare_data()
    datamodule.setup("fit")
next(iter(datamodule.train_dataloader()))
"""


def run_start(mode: str, overrides: list[str]) -> float:
    """Seconds from starting a process to its first training batch."""
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", RUN_START, mode, *overrides], check=True, capture_output=True
    )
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
    runs: dict[str, list[float]] = {"on": [], "off": []}
    for _ in range(args.repeats):
        for mode in runs:
            runs[mode].append(run_start(mode, overrides))
    on, off = (statistics.median(runs[mode]) for mode in ("on", "off"))
    print(f"  a run's start to its first batch: {on:.2f} s with the checks, {off:.2f} s without")
    print(f"  the checks add {on - off:+.3f} s, {100 * (on - off) / off:+.1f} %")


if __name__ == "__main__":
    main()

"""Table 1 of one checkpoint over several seeds: each bin's PxR at 1 cm and their mean.

    python benchmarks/seeds.py --ckpt CKPT [--seeds 0,1,2] [--start-seeds] \
        [evaluate overrides, e.g. data=ycb data.root=../shared/ycb \
         data.test_list=image_sets/real_val.txt inference.verification.templates=null]

Runs ``python -m symlit.evaluate ckpt_path=CKPT seed=S [overrides]`` per seed (with
``--start-seeds`` also ``inference.verification.templates.start_seed=S``, the nine-run
protocol's diagonal) and prints P / R / PxR / AP per bin and the PxR means, and the same
of the rotation axes where the method detects them (``-``: a bin without GT axes).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

BINS = ("occ_lt60", "occ_60_80", "occ_ge80", "all")


def seed_list(text: str) -> list[int]:
    """``"0,1,2"`` as [0, 1, 2]."""
    return [int(part) for part in text.split(",") if part.strip()]


Table = dict[str, dict[str, float]]


def evaluate(ckpt: Path, overrides: list[str], out: Path) -> tuple[Table, Table | None]:
    """``symlit.evaluate``'s Table 1 at 1 cm (per bin: precision, recall, pxr, ap) for
    ``ckpt`` with ``overrides``, written into ``out``, and the same of its axes (None where
    it detects none); skipped frames are printed."""
    command = [
        sys.executable,
        "-m",
        "symlit.evaluate",
        f"ckpt_path={ckpt}",
        f"out={out}",
        "figures=0",
        *overrides,
    ]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    metrics = json.loads((out / "metrics.json").read_text())
    if metrics.get("skipped"):
        print(f"  skipped frames: {metrics['skipped']}")
    axes = metrics.get("axes")
    return (
        {b: metrics[b]["0.01"] for b in BINS},
        None if axes is None else {b: axes[b]["0.01"] for b in BINS},
    )


def cells(table: Table) -> str:
    """Each bin's P / R / PxR / AP, ``-`` for a bin without GT."""
    return "  ".join(
        f"{b} {t['precision']:.3f}/{t['recall']:.3f}/{t['pxr']:.3f}/{t['ap']:.3f}"
        if t["num_gt"]
        else f"{b} -"
        for b, t in table.items()
    )


def mean_line(name: str, runs: list[Table], seeds: list[int]) -> str:
    """The PxR mean of each bin over ``runs`` (``-`` where no run has GT there)."""
    means = []
    for b in BINS:
        scored = [run[b]["pxr"] for run in runs if run[b]["num_gt"]]
        means.append(f"{np.mean(scored):.3f}" if scored else "-")
    bins = "< 60 / 60-80 / >= 80 % / all"
    return f"{name} PxR mean over seeds {seeds} ({bins}): " + " / ".join(means)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", type=Path, required=True)
    parser.add_argument("--seeds", type=seed_list, default=[0, 1, 2], help="e.g. 0,1,2")
    parser.add_argument("--start-seeds", action="store_true")
    parser.add_argument("--out", type=Path, default=None, help="keep each run's folder here")
    args, overrides = parser.parse_known_args()
    runs, axis_runs = [], []
    with tempfile.TemporaryDirectory() as scratch:
        for seed in args.seeds:
            extra = [f"seed={seed}"]
            if args.start_seeds:
                extra.append(f"inference.verification.templates.start_seed={seed}")
            out = (args.out or Path(scratch)) / f"seed{seed}"
            table, axes = evaluate(args.ckpt, [*overrides, *extra], out)
            runs.append(table)
            print(f"seed {seed} (P/R/PxR/AP): {cells(table)}", flush=True)
            if axes is not None:
                axis_runs.append(axes)
                print(f"seed {seed} axes (P/R/PxR/AP): {cells(axes)}", flush=True)
    print(mean_line("planes", runs, args.seeds))
    if len(axis_runs) == len(runs):
        print(mean_line("axes", axis_runs, args.seeds))


if __name__ == "__main__":
    main()

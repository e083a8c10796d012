"""Table 1 of one checkpoint over several seeds: each bin's PxR at 1 cm and their mean.

    python benchmarks/seeds.py --ckpt CKPT [--seeds 0,1,2] [--start-seeds] \
        [evaluate overrides, e.g. data=ycb data.root=../shared/ycb \
         data.test_list=image_sets/real_val.txt inference.verification.templates=null]

Runs ``python -m symlit.evaluate ckpt_path=CKPT seed=S [overrides]`` per seed (with
``--start-seeds`` also ``inference.verification.templates.start_seed=S``, the nine-run
protocol's diagonal) and prints P / R / PxR / AP per bin and the PxR means.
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


def evaluate(ckpt: Path, overrides: list[str], out: Path) -> dict[str, dict[str, float]]:
    """``symlit.evaluate``'s Table 1 at 1 cm (per bin: precision, recall, pxr, ap) for
    ``ckpt`` with ``overrides``, written into ``out``; skipped frames are printed."""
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
    return {b: metrics[b]["0.01"] for b in BINS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", type=Path, required=True)
    parser.add_argument("--seeds", type=seed_list, default=[0, 1, 2], help="e.g. 0,1,2")
    parser.add_argument("--start-seeds", action="store_true")
    parser.add_argument("--out", type=Path, default=None, help="keep each run's folder here")
    args, overrides = parser.parse_known_args()
    runs = []
    with tempfile.TemporaryDirectory() as scratch:
        for seed in args.seeds:
            extra = [f"seed={seed}"]
            if args.start_seeds:
                extra.append(f"inference.verification.templates.start_seed={seed}")
            out = (args.out or Path(scratch)) / f"seed{seed}"
            table = evaluate(args.ckpt, [*overrides, *extra], out)
            runs.append(table)
            cells = [
                f"{b} {t['precision']:.3f}/{t['recall']:.3f}/{t['pxr']:.3f}/{t['ap']:.3f}"
                for b, t in table.items()
            ]
            print(f"seed {seed} (P/R/PxR/AP): " + "  ".join(cells), flush=True)
    means = [np.mean([run[b]["pxr"] for run in runs]) for b in BINS]
    print(
        f"PxR mean over seeds {args.seeds} (< 60 / 60-80 / >= 80 % / all): "
        + " / ".join(f"{m:.3f}" for m in means)
    )


if __name__ == "__main__":
    main()

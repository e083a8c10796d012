"""Table 1 per class (all occlusion bins) for the verified default, the network alone and
the class model registered alone, side by side.

    python benchmarks/per_class.py [--ckpt default] [--seed 0] [evaluate overrides, e.g.
        data=ycb data.root=../shared/ycb data.test_list=image_sets/real_val.txt]

Runs ``python -m symlit.evaluate per_class=true seed=S`` once per method (the verified
default, ``inference.verification.templates=null`` and ``method=registration``) and prints
one markdown row per class: its GT planes and each method's P / R / PxR / AP at 1 cm.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

METHODS = {
    "verified default": [],
    "network alone": ["inference.verification.templates=null"],
    "registration alone": ["method=registration"],
}


def per_class(ckpt: str, seed: int, overrides: list[str], out: Path) -> dict[str, dict]:
    command = [
        sys.executable,
        "-m",
        "symlit.evaluate",
        f"ckpt_path={ckpt}",
        f"seed={seed}",
        f"inference.verification.templates.start_seed={seed}",
        "per_class=true",
        "metrics=[]",
        f"out={out}",
        *overrides,
    ]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} failed:\n{done.stderr[-2000:]}")
    return json.loads((out / "metrics.json").read_text())["per_class"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", default="default")
    parser.add_argument("--seed", type=int, default=0)
    args, overrides = parser.parse_known_args()
    tables = {}
    with tempfile.TemporaryDirectory() as folder:
        for name, extra in METHODS.items():
            out = Path(folder) / name.replace(" ", "_")
            tables[name] = per_class(args.ckpt, args.seed, [*overrides, *extra], out)
    print(
        "| class | GT planes | " + " | ".join(f"{name} P / R / PxR / AP" for name in METHODS) + " |"
    )
    print("| --- | --- |" + " --- |" * len(METHODS))
    for class_id in sorted(tables["verified default"], key=int):
        first = tables["verified default"][class_id]
        cells = []
        for name in METHODS:
            row = tables[name].get(class_id)
            if row is None or not row["num_gt"]:
                cells.append("-")
                continue
            values = (row["precision"], row["recall"], row["pxr"], row["ap"])
            cells.append(" / ".join(f"{v:.2f}" for v in values))
        print(f"| {class_id} {first['name']} | {first['num_gt']} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

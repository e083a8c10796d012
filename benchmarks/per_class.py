"""Table 1 per class (all occlusion bins) for the verified default, the network alone and
the class model registered alone, side by side.

    python benchmarks/per_class.py [--ckpt default] [--seed 0] [evaluate overrides, e.g.
        data=ycb data.root=../shared/ycb data.test_list=image_sets/real_val.txt]

Runs ``python -m symlit.evaluate per_class=true seed=S`` once per method (the verified
default, ``inference.verification.templates=null`` and ``method=registration``) and prints
two markdown tables, one row per class: its GT planes and each method's P / R / PxR / AP at
1 cm over all bins with the precision of its planes of confidence >= 0.5 (``confident``:
how often a confident plane is right), then each method's PxR per occlusion bin, then the
rotation axes of the classes that have one (where the method detects axes).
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
    print_tables(tables)


def cell(row: dict | None, values) -> str:
    """One method's cell: the figures ``values(row)`` or ``-`` where the class has no GT
    plane (or the figure is undefined)."""
    if row is None or not row["num_gt"]:
        return "-"
    return " / ".join("-" if v is None else f"{v:.2f}" for v in values(row))


def summary(row: dict) -> tuple:
    """All bins: P, R, PxR, AP and the confident planes' precision."""
    return (row["precision"], row["recall"], row["pxr"], row["ap"], row["confident_precision"])


def axis_summary(row: dict) -> tuple:
    """The axes over all bins: P, R, PxR, AP."""
    return (row["precision"], row["recall"], row["pxr"], row["ap"])


def occlusion_pxr(row: dict) -> list:
    """PxR per occlusion bin (None where the bin has no GT plane of the class)."""
    bins = [key for key in row["bins"] if key.startswith("occ_")]
    return [row["bins"][key]["pxr"] if row["bins"][key]["num_gt"] else None for key in bins]


def print_tables(tables: dict[str, dict]) -> None:
    """All bins (P / R / PxR / AP and the confident planes' precision), then PxR per
    occlusion bin."""
    names = list(tables)
    first = tables[names[0]]
    classes = sorted(first, key=int)
    header = " | ".join(f"{name} P / R / PxR / AP / conf. P" for name in names)
    print(f"| class | GT planes | {header} |")
    print("| --- | --- |" + " --- |" * len(names))
    for c in classes:
        cells = " | ".join(cell(tables[name].get(c), summary) for name in names)
        print(f"| {c} {first[c]['name']} | {first[c]['num_gt']} | {cells} |")
    print()
    header = " | ".join(f"{name} PxR < 60 / 60-80 / >= 80 %" for name in names)
    print(f"| class | {header} |")
    print("| --- |" + " --- |" * len(names))
    for c in classes:
        cells = " | ".join(cell(tables[name].get(c), occlusion_pxr) for name in names)
        print(f"| {c} {first[c]['name']} | {cells} |")
    axial = [c for c in classes if any("axes" in tables[name].get(c, {}) for name in names)]
    if not axial:
        return
    print()
    header = " | ".join(f"{name} axes P / R / PxR / AP" for name in names)
    print(f"| class | GT axes | {header} |")
    print("| --- | --- |" + " --- |" * len(names))
    for c in axial:
        rows = [tables[name].get(c, {}).get("axes") for name in names]
        cells = " | ".join(cell(row, axis_summary) for row in rows)
        count = next(row["num_gt"] for row in rows if row is not None)
        print(f"| {c} {first[c]['name']} | {count} | {cells} |")


if __name__ == "__main__":
    main()

"""Count a dataset's instances and GT planes per evaluation bin, for every split.

    python -m symlit.data.stats                       # the default synthetic dataset
    python -m symlit.data.stats data=ycb data.root=DIR

Occlusion bins count instances; circumference bins count GT planes (by visible
circumference), as the evaluation does (DESIGN.md section 4).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import hydra
import numpy as np
from omegaconf import DictConfig
from rich.console import Console
from rich.table import Table

from symlit.data.datamodule import SymmetryDataModule
from symlit.paths import CONFIG_PATH


def bin_labels(edges: Sequence[float], unit: float, suffix: str) -> list[str]:
    """Names of the bins split at ``edges``: ``< a``, ``a-b``, ``>= b``."""
    values = [f"{edge * unit:g}" for edge in edges]
    middle = [f"{a}-{b}{suffix}" for a, b in pairwise(values)]
    return [f"< {values[0]}{suffix}", *middle, f">= {values[-1]}{suffix}"]


def split_statistics(datamodule: SymmetryDataModule, split: str) -> dict[str, np.ndarray]:
    """Occlusion of every instance and visible circumference of every GT plane of a split."""
    occlusion, circumference = [], []
    for _, gt in datamodule.datasets[split].annotations():
        occlusion.append(gt.occlusion)
        circumference.extend(gt.visible_circumference.tolist())
    return {"occlusion": np.array(occlusion), "circumference": np.array(circumference)}


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="stats")
def main(cfg: DictConfig) -> None:
    datamodule: SymmetryDataModule = hydra.utils.instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup()
    occlusion_names = bin_labels(cfg.bins.occlusion, 100, " %")
    circumference_names = bin_labels(cfg.bins.circumference, 100, " cm")
    table = Table(
        title=f"instances per occlusion bin, GT planes per visible circumference "
        f"bin ({datamodule.root})"
    )
    table.add_column("split")
    table.add_column("instances", justify="right")
    for name in occlusion_names:
        table.add_column(f"occ {name}", justify="right")
    table.add_column("planes", justify="right")
    for name in circumference_names:
        table.add_column(f"circ {name}", justify="right")
    for split in cfg.splits:
        if split not in datamodule.datasets:
            continue
        stats = split_statistics(datamodule, split)
        cells = [split, str(len(stats["occlusion"]))]
        for key in ("occlusion", "circumference"):
            values = stats[key]
            counts = np.bincount(np.digitize(values, cfg.bins[key]), minlength=3)
            if key == "circumference":
                cells.append(str(len(values)))
            cells += [f"{c} ({c / max(len(values), 1):.0%})" for c in counts]
        table.add_row(*cells)
    Console(width=200).print(table)


if __name__ == "__main__":
    main()

"""Render a synthetic dataset in the YCB-Video layout.

    python -m symlit.synth out=DIR scenes=N frames_per_scene=K seed=S \
        [models_root=DIR symmetries=FILE [meshes_root=DIR]] [scene.noise=false] [workers=2]
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from symlit.data.ycb import DatasetError
from symlit.paths import CONFIG_PATH
from symlit.synth import generate_dataset


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="synth")
def main(cfg: DictConfig) -> None:
    try:
        stats = generate_dataset(
            cfg.out,
            cfg.scenes,
            cfg.frames_per_scene,
            cfg.seed,
            hydra.utils.instantiate(cfg.scene),
            models_root=cfg.models_root,
            symmetries=cfg.symmetries,
            classes_file=cfg.classes,
            meshes_root=cfg.meshes_root,
            workers=cfg.workers,
            png_compression=cfg.png_compression,
        )
    except (DatasetError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(1)
    print(f"wrote {cfg.scenes * cfg.frames_per_scene} frames, {len(stats)} instances to {cfg.out}")


if __name__ == "__main__":
    main()

"""Render a synthetic dataset in the YCB-Video layout, or digital twins of real frames.

    python -m symlit.synth out=DIR scenes=N frames_per_scene=K seed=S \
        [models_root=DIR symmetries=FILE [meshes_root=DIR]] [scene.noise=false] [workers=2]
    python -m symlit.synth twin root=DIR frames=LIST out=DIR [meshes_root=DIR] [seed=S]
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from symlit.data.ycb import DatasetError
from symlit.paths import CONFIG_PATH
from symlit.synth import generate_dataset


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="synth")
def render(cfg: DictConfig) -> None:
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


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="twin")
def twin(cfg: DictConfig) -> None:
    from symlit.synth.twin import render_twins

    try:
        frames = render_twins(
            cfg.root,
            cfg.frames,
            cfg.out,
            hydra.utils.instantiate(cfg.scene),
            models_root=cfg.models_root,
            symmetries=cfg.symmetries,
            classes_file=cfg.classes,
            meshes_root=cfg.meshes_root,
            seed=cfg.seed,
        )
    except (DatasetError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(1)
    print(f"wrote the twins of {len(frames)} frames to {cfg.out}")


def main(cfg: DictConfig | None = None) -> None:
    """``twin`` as the first argument renders twins; anything else a synthetic dataset
    (a composed ``cfg`` is rendered as it is)."""
    if cfg is not None:
        render(cfg)
    elif len(sys.argv) > 1 and sys.argv[1] == "twin":
        del sys.argv[1]
        twin()
    else:
        render()


if __name__ == "__main__":
    main()

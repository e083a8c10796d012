"""Rendering speed of the synthetic generator (issue: >= 5 frames/s, never under 2).

    python benchmarks/bench_render.py [--frames 40] [--models-root ../shared/ycb/models]

One process, 640 x 480, exactly 5 objects per scene, sensor noise on. Reports frames per
second for rendering alone and for rendering plus writing the four YCB-Video files.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra import compose, initialize_config_dir

from symlit.paths import CONFIG_DIR
from symlit.synth.generate import SceneJob, model_classes, procedural_classes, render_scene
from symlit.synth.scene import render_frame, sample_camera, sample_layout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--models-root", type=Path, default=None)
    parser.add_argument("--threads", type=int, default=1, help="torch threads per process")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("synth", overrides=["out=unused", "scene.objects_per_scene=[5,5]"])
    config = hydra.utils.instantiate(cfg.scene)
    if args.models_root is not None:
        root = args.models_root.resolve()
        classes = model_classes(root, root.parent / "symmetries.txt")
    else:
        classes = procedural_classes(config.render_spacing)
    rng = np.random.default_rng(0)
    render_times, objects = [], []
    for _ in range(args.frames + 3):
        layout = sample_layout(classes, config, rng)
        camera = sample_camera(layout, config, rng)
        intrinsics = np.array(config.cameras[0])
        start = time.perf_counter()
        render_frame(classes, layout, *camera, intrinsics, config, rng)
        render_times.append(time.perf_counter() - start)
        objects.append(len(layout.classes))
    render_times = render_times[3:]  # warm-up
    with tempfile.TemporaryDirectory() as out:
        frames = max(1, args.frames // 4)
        start = time.perf_counter()
        render_scene(SceneJob(Path(out), 0, frames, 0, cfg.png_compression), classes, config)
        write_fps = frames / (time.perf_counter() - start)
    fps = 1.0 / np.array(render_times)
    print(
        f"{len(fps)} frames, 640x480, {np.mean(objects[3:]):.1f} objects each, "
        f"{args.threads} thread(s), {'real models' if args.models_root else 'procedural'}:"
    )
    print(
        f"  render only: median {statistics.median(fps):.1f} fps, slowest frame {fps.min():.1f} fps"
    )
    print(f"  render + write PNGs and meta: {write_fps:.1f} fps")


if __name__ == "__main__":
    main()

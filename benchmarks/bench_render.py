"""Rendering speed of the synthetic generator: surfels and textured meshes, one run.

    python benchmarks/bench_render.py [--frames 40] [--models-root ../shared/ycb/models \
        [--meshes-root ../shared/ycb/meshes]]

One process, 640 x 480, exactly 5 objects per scene, sensor noise on, the same layouts
and cameras for each renderer. Reports frames per second for rendering alone and for
rendering plus writing the four YCB-Video files; with ``--meshes-root`` the textured-mesh
renderer (``scene=textured``'s sensor) beside the surfels of the same models, alternating
frame by frame so that both see the same machine state.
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
from symlit.synth.generate import (
    SceneJob,
    model_classes,
    procedural_classes,
    render_meshes_of,
    render_scene,
)
from symlit.synth.mesh_frame import render_mesh_frame, sample_backdrop
from symlit.synth.scene import render_frame, sample_camera, sample_layout


def _report(name: str, times: list[float], write_fps: float) -> float:
    fps = 1.0 / np.array(times)
    print(
        f"  {name}: render only median {statistics.median(fps):.1f} fps, slowest frame "
        f"{fps.min():.1f} fps; render + write PNGs and meta {write_fps:.1f} fps"
    )
    return statistics.median(fps)


def _write_rate(classes, config, png_compression: int, frames: int, meshes=None) -> float:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        render_scene(SceneJob(Path(out), 0, frames, 0, png_compression), classes, config, meshes)
        return frames / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--models-root", type=Path, default=None)
    parser.add_argument("--meshes-root", type=Path, default=None)
    parser.add_argument("--threads", type=int, default=1, help="torch threads per process")
    args = parser.parse_args()
    if args.meshes_root is not None and args.models_root is None:
        parser.error("--meshes-root needs --models-root (the models' points and planes)")
    torch.set_num_threads(args.threads)
    overrides = ["out=unused", "scene.objects_per_scene=[5,5]"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("synth", overrides=overrides)
        textured_cfg = compose("synth", overrides=[*overrides, "scene=textured"])
    config = hydra.utils.instantiate(cfg.scene)
    textured = hydra.utils.instantiate(textured_cfg.scene)
    if args.models_root is not None:
        root = args.models_root.resolve()
        classes = model_classes(root, root.parent / "symmetries.txt", meshes_root=args.meshes_root)
    else:
        classes = procedural_classes(config.render_spacing)
    meshes = None if args.meshes_root is None else render_meshes_of(classes)
    rng = np.random.default_rng(0)
    surfel_times, mesh_times, objects = [], [], []
    for _ in range(args.frames + 3):
        layout = sample_layout(classes, config, rng)
        camera = sample_camera(layout, config, rng)
        intrinsics = np.array(config.cameras[0])
        start = time.perf_counter()
        render_frame(classes, layout, *camera, intrinsics, config, rng)
        surfel_times.append(time.perf_counter() - start)
        if meshes is not None:
            backdrop = sample_backdrop(rng)
            start = time.perf_counter()
            render_mesh_frame(classes, meshes, layout, *camera, intrinsics, textured, rng, backdrop)
            mesh_times.append(time.perf_counter() - start)
        objects.append(len(layout.classes))
    frames = max(1, args.frames // 4)
    print(
        f"{args.frames} frames, 640x480, {np.mean(objects[3:]):.1f} objects each, "
        f"{args.threads} thread(s), {'real models' if args.models_root else 'procedural'}:"
    )
    surfel_rate = _report(
        "surfels", surfel_times[3:], _write_rate(classes, config, cfg.png_compression, frames)
    )
    if meshes is not None:
        write = _write_rate(classes, textured, cfg.png_compression, frames, meshes)
        mesh_rate = _report("textured meshes", mesh_times[3:], write)
        print(f"  meshes / surfels (render only, medians): {mesh_rate / surfel_rate:.2f}")


if __name__ == "__main__":
    main()

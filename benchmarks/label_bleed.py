"""How far labels drawn from annotated poses bleed off the objects, real and rendered.

    python benchmarks/label_bleed.py [--root ../shared/ycb --list image_sets/real_val.txt \
        --twins DIR] [--frames 15] [scene overrides, e.g. scene.label_translation=0.002]

Per instance, the share of its label pixels whose depth lies more than 1 cm from the
object's surface at its annotated pose, the median over instances:

- real frames: their labels and depth against their digital twins' depth (``--twins``,
  ``python -m symlit.synth twin``: every object drawn at its annotated pose), where both
  have depth;
- renders (``scene=textured`` and the overrides, the shared YCB meshes, layouts and
  cameras of the generator): the objects drawn at their true poses (the render's depth)
  against the same objects at the annotated poses the labels are drawn from
  (``label_translation``, ``label_rotation_deg``), the table included.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import hydra
import numpy as np
from hydra import compose, initialize_config_dir

from symlit.data.ycb import read_frame, read_frame_list
from symlit.paths import CONFIG_DIR
from symlit.synth.generate import model_classes, render_meshes_of
from symlit.synth.mesh_frame import TexturedPlane, annotated_poses, posed_scene
from symlit.synth.raycast import pixel_rays
from symlit.synth.scene import sample_camera, sample_layout


def real_bleed(root: Path, listing: str, twins: Path, frames: int) -> list[float]:
    shares = []
    for frame_id in read_frame_list(root / listing)[:frames]:
        real = read_frame(root, frame_id, load_color=False)
        twin = read_frame(twins, frame_id, load_color=False)
        for class_id in real.meta.class_ids:
            mask = real.label == class_id
            both = mask & (real.depth > 0) & (twin.depth > 0)
            if mask.sum() < 50 or not both.any():
                continue
            shares.append(float((np.abs(real.depth - twin.depth)[both] > 0.01).mean()))
    return shares


def render_bleed(root: Path, overrides: list[str], frames: int) -> list[float]:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("synth", overrides=["out=unused", "scene=textured", *overrides])
    config = hydra.utils.instantiate(cfg.scene)
    classes = model_classes(root / "models", root / "symmetries.txt", meshes_root=root / "meshes")
    meshes = render_meshes_of(classes)
    rng = np.random.default_rng(0)
    shares = []
    for _ in range(frames):
        layout = sample_layout(classes, config, rng)
        world_to_camera, translation = sample_camera(layout, config, rng)
        intrinsics = np.array(config.cameras[0])
        rotations = world_to_camera @ layout.rotations
        translations = layout.translations @ world_to_camera.T + translation
        poses = np.concatenate([rotations, translations[:, :, None]], 2)
        table = TexturedPlane(
            translation, world_to_camera[:, 0], world_to_camera[:, 1], 5.0, None, 1.0
        )
        size = (config.height, config.width)
        table_depth = table.intersect(np.zeros(3), pixel_rays(intrinsics, *size).reshape(-1, 3))
        table_depth = table_depth.reshape(size)
        objects = [meshes[c] for c in layout.classes]
        true, annotated = (
            posed_scene(objects, posed).cast_pixels(intrinsics, *size)
            for posed in (
                poses,
                annotated_poses(poses, config.label_translation, config.label_rotation_deg, rng),
            )
        )
        for number in range(len(objects)):
            label = (annotated.mesh == number) & (annotated.depth < table_depth)
            if label.sum() >= 50:
                seen = np.minimum(true.depth, table_depth)
                off = np.abs(seen - annotated.depth)[label] > 0.01
                shares.append(float(off.mean()))
    return shares


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("../shared/ycb"))
    parser.add_argument("--list", default="image_sets/real_val.txt")
    parser.add_argument("--twins", type=Path, default=None)
    parser.add_argument("--frames", type=int, default=15)
    args, overrides = parser.parse_known_args()
    if args.twins is not None:
        real = real_bleed(args.root, args.list, args.twins, args.frames)
        print(
            f"real ({len(real)} instances): median {statistics.median(real):.3f}, "
            f"mean {np.mean(real):.3f} of the label pixels more than 1 cm off"
        )
    rendered = render_bleed(args.root, overrides, args.frames)
    print(
        f"renders ({len(rendered)} instances, {' '.join(overrides) or 'scene=textured'}): "
        f"median {statistics.median(rendered):.3f}, mean {np.mean(rendered):.3f}"
    )


if __name__ == "__main__":
    main()

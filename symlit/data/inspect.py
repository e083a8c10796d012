"""Print the ground truth of every instance of a frame list as JSON.

    python -m symlit.data.inspect root=DIR frames=LISTFILE

One entry per instance with at least `data.min_valid_pixels` valid pixels: `frame`,
`class_id`, `class_name`, `instance`, `valid_points`, `occlusion`, `planes`, each with
`normal`, `point` (camera frame, metres), `circumference` and `visible_circumference`
(metres), and `axis`, the rotation axis's `direction` and a `point` on it (camera frame),
or null; frames converted from the BOP format add BOP's `bop_visib_fract` beside
`occlusion`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from symlit.data.dataset import Skipped, SymmetryDataset, require_instances, skipped_report
from symlit.data.objects import ObjectLibrary
from symlit.data.samples import SampleConfig
from symlit.data.ycb import read_frame_list, resolve_list
from symlit.errors import exit_on_bad_input
from symlit.paths import CONFIG_PATH


def _round(values, digits: int = 6) -> list[float]:
    return [round(float(v), digits) for v in values]


def inspect_frames(cfg: DictConfig) -> tuple[list[dict[str, Any]], list[Skipped]]:
    """The JSON-ready ground truth of every indexed instance of ``cfg.frames``, and what
    was left out."""
    root = Path(cfg.data.root).expanduser()
    objects = ObjectLibrary(
        cfg.data.classes, cfg.data.symmetries, cfg.data.models_root, cfg.data.circumference_band
    )
    frames = read_frame_list(resolve_list(root, cfg.frames))
    config = SampleConfig(
        num_points=cfg.data.num_points,
        min_valid_pixels=cfg.data.min_valid_pixels,
        visibility_tolerance=cfg.data.visibility_tolerance,
        depth_window=cfg.data.depth_window,
        depth_window_scale=cfg.data.depth_window_scale,
        depth_gap=cfg.data.depth_gap,
    )
    dataset = SymmetryDataset(
        root, frames, objects, config, skip_bad_frames=cfg.data.skip_bad_frames
    )
    where = f"frames={cfg.frames} (under {root})"
    require_instances(
        len(dataset), frames, dataset.skipped, where, config.min_valid_pixels, "inspect"
    )
    entries = []
    for ref, frame, gt in dataset.observations():
        model = objects[ref.class_id]
        planes = [
            {
                "normal": _round(gt.plane_normals[k]),
                "point": _round(gt.plane_points[k]),
                "circumference": round(float(gt.circumference[k]), 6),
                "visible_circumference": round(float(gt.visible_circumference[k]), 6),
            }
            for k in range(model.num_planes)
        ]
        entries.append(
            {
                "frame": ref.frame,
                "class_id": ref.class_id,
                "class_name": model.name,
                "instance": ref.instance,
                "valid_points": gt.valid_pixels,
                "occlusion": round(gt.occlusion, 6),
                "planes": planes,
                "axis": None
                if gt.axis is None
                else {"direction": _round(gt.axis), "point": _round(gt.axis_point)},
            }
        )
        if frame.meta.visib_fract is not None:  # converted from BOP: its own measure too
            entries[-1]["bop_visib_fract"] = round(float(frame.meta.visib_fract[ref.instance]), 6)
    require_instances(
        len(entries), frames, dataset.skipped, where, config.min_valid_pixels, "inspect"
    )
    return entries, dataset.skipped


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="inspect")
def main(cfg: DictConfig) -> None:
    entries, skipped = exit_on_bad_input(lambda: inspect_frames(cfg))
    json.dump(entries, sys.stdout, indent=cfg.indent)
    sys.stdout.write("\n")
    # This command's logging is off (stdout is the JSON): what was left out goes to stderr.
    for line in skipped_report(skipped):
        print(line, file=sys.stderr)


if __name__ == "__main__":
    main()

"""How often a view cannot decide a class's planes, and how right the registration is
when it can and when it cannot.

    python benchmarks/view_ambiguity.py [--seed 0] [--colour] [evaluate overrides, e.g.
        data=ycb data.root=../shared/ycb data.test_list=image_sets/real_val.txt]

Registers each test instance's class model to its view (``method=registration``'s
registration, with the alternative poses of ``inference.verification.templates``) and
prints, per class, its planes of the best pose, the share of them whose consensus is at
most 0.5 (no majority of the view's explanations poses them: the view cannot decide them;
:func:`symlit.class_prior.pose_consensus`), and the
share of the decided and of the undecided planes that match a GT plane by Table 1's rule
(20 degrees, the first ``d_th``). No network is involved. By the shape alone, or with
``--colour`` with the views' colours as well (the registration's colour decision,
``inference.verification.templates.colour_margin``).
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import hydra
import torch
from hydra import compose, initialize_config_dir

from symlit.class_prior import template_candidates
from symlit.data.collate import point_grey
from symlit.metrics import match_planes
from symlit.paths import CONFIG_DIR
from symlit.predictors import best_pose_planes
from symlit.progress import with_progress


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--colour", action="store_true", help="the views' colours decide too")
    args, overrides = parser.parse_known_args()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=["data.num_workers=0", *overrides])
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup("test")
    verification = hydra.utils.instantiate(cfg.inference).verification
    config = verification.templates
    objects = datamodule.objects
    templates = objects.templates(config.points, verification.neighbours)
    generator = torch.Generator().manual_seed(args.seed)
    counts: dict[int, list[int]] = defaultdict(
        lambda: [0, 0, 0, 0]
    )  # decided, right, undecided, right
    for batch in with_progress(datamodule.test_dataloader(), "Registering"):
        if batch is None:
            continue
        rows = templates.rows(batch["class_id"])
        scene = (batch["depth_window"], batch["window_intrinsics"])
        colours = point_grey(batch["rgb"], batch["choose"]) if args.colour else None
        found = template_candidates(batch["points"], rows, *scene, config, generator, colours)
        planes = best_pose_planes(batch["points"], found)
        _, matched = match_planes(
            planes.normals,
            planes.points,
            planes.mask,
            batch["plane_normals"],
            batch["plane_points"],
            batch["plane_mask"],
            float(cfg.metric.angle_threshold),
            torch.tensor([float(cfg.metric.distance_thresholds[0])]),
        )
        consensus = found.consensus[:, : found.planes_per_pose]
        usable = planes.mask & batch["plane_mask"].any(1, keepdim=True)
        for row, plane in usable.nonzero().tolist():
            tally = counts[int(batch["class_id"][row])]
            undecided = 2 * int(float(consensus[row, plane]) <= 0.5)
            tally[undecided] += 1
            tally[undecided + 1] += int(matched[row, plane, 0])
    names = objects.names
    print("| class | planes | undecided (consensus <= 0.5) | right, decided | right, undecided |")
    print("| --- | --- | --- | --- | --- |")
    for class_id in sorted(counts):
        decided, right, undecided, right_undecided = counts[class_id]
        total = decided + undecided
        share = lambda hits, of: "-" if not of else f"{hits / of:.2f} ({of})"  # noqa: E731
        print(
            f"| {class_id} {names[class_id - 1]} | {total} | {undecided / total:.2f} | "
            f"{share(right, decided)} | {share(right_undecided, undecided)} |"
        )


if __name__ == "__main__":
    main()

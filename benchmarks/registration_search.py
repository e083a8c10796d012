"""How often the class-template registration poses every annotated plane right.

    python benchmarks/registration_search.py [--ckpt CKPT] [--start-seeds 0 1 2] \
        [--synthetic] [hydra overrides of conf/evaluate.yaml, after the real validation
        frames' data settings (--synthetic: without them), e.g.
        inference.verification.templates.starts=256]

On every instance of the evaluation split (by default the shared real validation frames;
``--synthetic``: the test split of the configured renders) with a known pose and a class
template, the template is registered to a random subset of the observed points as the
verified default does it (``inference.verification.templates``: ``observed_points``
points drawn by `symlit.geometry.sampling.random_subset`, the start rotations of each start
seed), once per start seed.
Per occlusion bin (``conf/bins``): the objects whose every GT plane is matched by an
annotated plane of the best pose (Table 1's rule: 1 cm, 20 degrees) and, of the others,
those whose GT pose the registration's own ranking (:func:`symlit.geometry.score_poses`)
puts above the pose found: there the search lost the object, not the ranking. Also the
milliseconds per object of the registration. With ``--ckpt`` the samples are cut as for
that checkpoint (its number of points).
"""

from __future__ import annotations

import argparse
import time

import hydra
import torch
from hydra import compose, initialize_config_dir

from symlit.checkpoints import load_module
from symlit.data.stats import bin_labels
from symlit.geometry import (
    fit_template,
    plane_match_errors,
    pose_planes,
    score_poses,
    uniform_rotations,
)
from symlit.geometry.sampling import random_subset
from symlit.paths import CONFIG_DIR

REAL_VAL = [
    "data=ycb",
    "data.root=../shared/ycb",
    "data.test_list=image_sets/real_val.txt",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", default=None)
    parser.add_argument("--start-seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--synthetic",
        action="store_true",
        help="the test split of conf/evaluate.yaml's data (with the overrides given), not "
        "the real validation frames",
    )
    args, overrides = parser.parse_known_args()
    torch.set_num_threads(args.threads)
    data = [] if args.synthetic else REAL_VAL
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=[*data, "data.num_workers=0", *overrides])
    inference = hydra.utils.instantiate(cfg.inference)
    if inference.verification is None or inference.verification.templates is None:
        raise SystemExit("inference.verification.templates: null, nothing to register")
    config = inference.verification.templates
    sample_settings = {}
    if args.ckpt is not None:
        sample_settings = load_module(args.ckpt, torch.device("cpu"))[1]
    datamodule = hydra.utils.instantiate(cfg.data, **sample_settings)
    datamodule.prepare_data()
    if config.whole_labels:  # registered to the whole labels, as the verified default does
        datamodule.keep_whole_labels(frozenset(range(1, datamodule.library().num_classes + 1)))
    datamodule.setup("test")
    registration = config.registration
    library = datamodule.objects.templates(config.points, inference.verification.neighbours)
    library = library.with_grid(registration.grid_cells, registration.grid_neighbours)
    batches = [batch for batch in datamodule.test_dataloader() if batch is not None]
    edges = torch.tensor(list(cfg.bins.occlusion))
    labels = bin_labels(list(cfg.bins.occlusion), 100, " %")
    for start_seed in args.start_seeds:
        starts = uniform_rotations(registration.starts, torch.Generator().manual_seed(start_seed))
        generator = torch.Generator().manual_seed(cfg.seed)
        posed = torch.zeros(len(labels), dtype=torch.long)
        objects = torch.zeros_like(posed)
        search_lost = torch.zeros_like(posed)
        seconds = 0.0
        for batch in batches:
            pose = batch["model_pose"]
            class_ids = batch["class_id"]
            usable = (
                torch.isfinite(pose).flatten(1).all(1)
                & batch["plane_mask"].any(1)
                & (class_ids < len(library.points))
            )
            if not bool(usable.any()):
                continue
            templates = library.rows(torch.where(usable, class_ids, 0)[usable])
            points = batch["points"][usable]
            observed, _ = random_subset(points, config.observed_points, generator)
            scene = (batch["depth_window"][usable], batch["window_intrinsics"][usable])
            start = time.perf_counter()
            with torch.no_grad():
                fit = fit_template(observed, templates, starts, *scene, registration)
            seconds += time.perf_counter() - start
            normals, centres = pose_planes(
                templates.plane_normals,
                templates.plane_points,
                fit.rotations[:, 0],
                fit.translations[:, 0],
            )
            gt_mask = batch["plane_mask"][usable]
            angles, offsets = plane_match_errors(
                normals, centres, batch["plane_normals"][usable], batch["plane_points"][usable]
            )
            matched = (angles <= 20.0) & (offsets <= 0.01) & templates.plane_mask[:, :, None]
            every_plane = (matched.any(1) | ~gt_mask).all(1)
            truth = pose[usable]
            with torch.no_grad():
                gt_ranking = score_poses(
                    observed,
                    templates,
                    truth[:, None, :, :3],
                    truth[:, None, :, 3],
                    *scene,
                    registration,
                )[2][:, 0]
            found = fit.inliers[:, 0] - registration.violation_weight * fit.violation[:, 0]
            bins = torch.bucketize(batch["occlusion"][usable], edges, right=True)
            for index in range(len(labels)):
                here = bins == index
                objects[index] += int(here.sum())
                posed[index] += int((here & every_plane).sum())
                search_lost[index] += int((here & ~every_plane & (gt_ranking > found)).sum())
        total = int(objects.sum())
        print(
            f"start seed {start_seed}: every GT plane posed by the best pose in "
            f"{int(posed.sum())} of {total} objects ({1000 * seconds / max(total, 1):.1f} ms "
            "per object); per bin, posed / objects (GT pose ranked above the pose found "
            "among the others): "
            + ", ".join(
                f"{label} {int(p)} / {int(o)} ({int(s)})"
                for label, p, o, s in zip(labels, posed, objects, search_lost, strict=True)
            )
        )


if __name__ == "__main__":
    main()

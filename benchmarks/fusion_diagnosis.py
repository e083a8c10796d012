"""Why the paper's fusion of the network's votes finds the planes it finds.

    python benchmarks/fusion_diagnosis.py --ckpt CKPT [--seed 0] [evaluate overrides, e.g.
        data=ycb data.root=../shared/ycb data.test_list=image_sets/real_val.txt]

Runs the network on every test instance and the paper's fusion (``conf/ransac/paper.yaml``)
on its votes, and prints per class and pooled:

- the votes: step 1's candidate points per object (median), the share of them within the
  fusion's inlier distance of a GT plane, the same share of all points, and the on-plane
  AUROC of ``P`` (points within that distance of a GT plane against the others);
- the fused planes: the share within the angle of Table 1 of the GT plane of closest
  normal, the share of those more than ``d_th`` off it, and the share of those that lie at
  the cloud's end along their normal (within 5 mm of its first or last point there: a face
  parallel to the symmetry plane, whose points all lie on the plane and vote for it).
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import hydra
import numpy as np
import torch
from hydra import compose, initialize_config_dir
from torchmetrics.functional.classification import binary_auroc

from symlit.checkpoints import load_module
from symlit.geometry import plane_match_errors
from symlit.inference import candidate_points, fuse_planes
from symlit.losses import onplane_targets, plane_distances
from symlit.paths import CONFIG_DIR
from symlit.progress import with_progress

FACE_DISTANCE = 0.005  # m: a plane this close to the cloud's end along its normal lies at a face


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", required=True)
    parser.add_argument("--seed", type=int, default=0)
    args, overrides = parser.parse_known_args()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=["data.num_workers=0", "inference=paper", *overrides])
    module, settings = load_module(args.ckpt, torch.device("cpu"))
    module.eval()
    datamodule = hydra.utils.instantiate(cfg.data, **settings)
    datamodule.prepare_data()
    datamodule.setup("test")
    names = datamodule.objects.names
    ransac = hydra.utils.instantiate(cfg.inference.ransac)
    angle_limit = float(cfg.metric.angle_threshold)
    d_th = float(cfg.metric.distance_thresholds[0])
    generator = torch.Generator().manual_seed(args.seed)
    votes: dict[str, list[tuple[int, float, float, float]]] = defaultdict(list)
    planes: dict[str, list[tuple[bool, bool, bool]]] = defaultdict(list)
    for batch in with_progress(datamodule.test_dataloader(), "Fusing"):
        if batch is None:
            continue
        with torch.no_grad():
            outputs = module(batch)
        points = batch["points"]
        confidence = torch.sigmoid(outputs["onplane_logits"].float())
        normals = outputs["normals"].float()
        candidates = candidate_points(confidence, ransac)
        fused = fuse_planes(points, confidence, normals, ransac, generator=generator)
        gt = batch["plane_mask"]
        gt_normals, gt_points = batch["plane_normals"], batch["plane_points"]
        distances = plane_distances(points, gt_normals, gt_points, gt)
        on_plane, _ = onplane_targets(distances, ransac.inlier_distance)
        angles, offsets = plane_match_errors(fused.normals, fused.points, gt_normals, gt_points)
        angles = torch.where(gt[:, None], angles, torch.full_like(angles, torch.inf))
        closest = angles.argmin(-1, keepdim=True)  # (B, P, 1): the GT plane of closest normal
        angle, offset = angles.gather(-1, closest)[..., 0], offsets.gather(-1, closest)[..., 0]
        along = points @ fused.normals.transpose(1, 2)  # (B, N, P)
        height = (fused.points * fused.normals).sum(-1)  # (B, P)
        end = torch.minimum(along.amax(1) - height, height - along.amin(1))
        for b in torch.nonzero(gt.any(1)).flatten().tolist():
            name = names[int(batch["class_id"][b]) - 1]
            chosen, labels = candidates[b], on_plane[b]
            votes[name].append(
                (
                    int(chosen.sum()),
                    float(labels[chosen].float().mean()) if chosen.any() else float("nan"),
                    float(labels.float().mean()),
                    float(binary_auroc(confidence[b], labels.long()))
                    if labels.any() and not labels.all()
                    else float("nan"),
                )
            )
            for k in torch.nonzero(fused.mask[b]).flatten().tolist():
                planes[name].append(
                    (
                        float(angle[b, k]) <= angle_limit,
                        float(offset[b, k]) > d_th,
                        float(end[b, k]) < FACE_DISTANCE,
                    )
                )
    print(
        f"{'class':24} {'objects':>7} {'cand.':>6} {'cand. on':>8} {'all on':>6} {'AUROC':>6}"
        f" {'planes':>6} {'angle ok':>8} {'off':>5} {'at face':>7}"
    )
    rows = [*sorted(votes), "all"]
    votes["all"] = [row for name in rows[:-1] for row in votes[name]]
    planes["all"] = [row for name in rows[:-1] for row in planes[name]]
    for name in rows:
        v = np.array(votes[name], dtype=float)
        f = np.array(planes[name], dtype=bool).reshape(-1, 3)
        right = f[f[:, 0]]
        wrong_offset = right[right[:, 1]]
        print(
            f"{name:24} {len(v):7d} {np.median(v[:, 0]):6.0f} {np.nanmedian(v[:, 1]):8.3f}"
            f" {np.median(v[:, 2]):6.3f} {np.nanmedian(v[:, 3]):6.3f} {len(f):6d}"
            f" {f[:, 0].mean() if len(f) else float('nan'):8.2f}"
            f" {right[:, 1].mean() if len(right) else float('nan'):5.2f}"
            f" {wrong_offset[:, 2].mean() if len(wrong_offset) else float('nan'):7.2f}"
        )
    print(
        "cand.: step 1's candidate points per object (median); cand. on / all on: the share "
        f"within {ransac.inlier_distance * 1000:.0f} mm of a GT plane; angle ok: fused planes "
        f"within {angle_limit:.0f} deg; off: of those, more than {d_th * 100:.0f} cm off; "
        f"at face: of those, within {FACE_DISTANCE * 1000:.0f} mm of the cloud's end"
    )


if __name__ == "__main__":
    main()

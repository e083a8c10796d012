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
from rich.progress import track

from symlit.checkpoints import load_module
from symlit.geometry import normal_angle_deg
from symlit.inference import candidate_points, fuse_planes
from symlit.paths import CONFIG_DIR

FACE_DISTANCE = 0.005  # m: a plane this close to the cloud's end along its normal lies at a face


def auroc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(a positive scores above a negative), ties counted half."""
    if not len(positive) or not len(negative):
        return float("nan")
    ranks = np.argsort(np.argsort(np.concatenate([positive, negative]), kind="stable")) + 1
    return float(
        (ranks[: len(positive)].sum() - len(positive) * (len(positive) + 1) / 2)
        / (len(positive) * len(negative))
    )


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
    for batch in track(datamodule.test_dataloader(), description="Fusing"):
        if batch is None:
            continue
        with torch.no_grad():
            outputs = module(batch)
        points = batch["points"]
        confidence = torch.sigmoid(outputs["onplane_logits"].float())
        normals = outputs["normals"].float()
        candidates = candidate_points(confidence, ransac)
        fused = fuse_planes(points, confidence, normals, ransac, generator=generator)
        for b in range(len(points)):
            gt = batch["plane_mask"][b]
            if not gt.any():
                continue
            name = names[int(batch["class_id"][b]) - 1]
            gt_normals, gt_points = batch["plane_normals"][b][gt], batch["plane_points"][b][gt]
            distance = ((points[b][:, None] - gt_points[None]) * gt_normals[None]).sum(-1)
            on_plane = (distance.abs().min(1).values < ransac.inlier_distance).numpy()
            chosen, p = candidates[b].numpy(), confidence[b].numpy()
            votes[name].append(
                (
                    int(chosen.sum()),
                    float(on_plane[chosen].mean()) if chosen.any() else float("nan"),
                    float(on_plane.mean()),
                    auroc(p[on_plane], p[~on_plane]),
                )
            )
            for k in torch.nonzero(fused.mask[b]).flatten().tolist():
                normal, point = fused.normals[b, k], fused.points[b, k]
                angles = normal_angle_deg(gt_normals, normal.expand_as(gt_normals))
                closest = int(angles.argmin())
                offset = float(((point - gt_points[closest]) * gt_normals[closest]).sum().abs())
                along = points[b] @ normal
                end = float(
                    torch.minimum(along.max() - point @ normal, point @ normal - along.min())
                )
                planes[name].append(
                    (float(angles[closest]) <= angle_limit, offset > d_th, end < FACE_DISTANCE)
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

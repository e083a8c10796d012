"""How well planes must be located for the on-plane targets, and how well a model does it.

    python benchmarks/plane_localisation.py [--ckpt CKPT] [--batches 11] [overrides ...]

A diagnostic for issue 4, on the validation split of the configured dataset (any Hydra
override of `conf/config.yaml` can follow):

- how far the GT planes lie from the centroid of the visible points (what a network that
  centres the cloud has to regress);
- the on-plane AUROC of an oracle score ``exp(-d / 3 mm)``, ``d`` the distance to the GT
  planes after shifting each plane along its normal by Gaussian noise of the given size:
  the AUROC a point-wise predictor reaches with perfect normals and that plane offset error;
- with ``--ckpt``: the median angle and offset error of the checkpoint's plane proposals
  (for each GT plane, the proposal closest in angle), and its on-plane AUROC per occlusion
  bin of the evaluation protocol (``conf/bins``): where the points' labels are learnable.
"""

from __future__ import annotations

import argparse
import itertools

import hydra
import torch
from hydra import compose, initialize_config_dir
from torch.utils.data import DataLoader
from torchmetrics.classification import BinaryAUROC

from symlit.data.collate import collate_samples
from symlit.data.stats import bin_labels
from symlit.geometry import normal_angle_deg, plane_from_normal_point, signed_distance
from symlit.losses import onplane_targets, plane_distances, plane_pair_errors
from symlit.metrics import bin_membership
from symlit.paths import CONFIG_DIR

OFFSET_NOISE_MM = (0.0, 1.0, 2.0, 3.0, 5.0, 10.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", default=None, help="a checkpoint with plane proposals")
    parser.add_argument("--batches", type=int, default=11, help="validation batches of 32")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of conf/config.yaml")
    args = parser.parse_args()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["data.num_workers=0", *args.overrides])
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup("fit")
    loader = DataLoader(datamodule.datasets["validate"], batch_size=32, collate_fn=collate_samples)
    batches = list(itertools.islice(loader, args.batches))
    eps1 = float(cfg.model.eps1)

    centroid_offsets = []
    for batch in batches:
        centroid = batch["points"].mean(dim=1)[:, None, None]  # (B, 1, 1, 3)
        planes = plane_from_normal_point(batch["plane_normals"], batch["plane_points"])
        offsets = signed_distance(centroid, planes)[..., 0]  # (B, K)
        centroid_offsets.append(offsets.abs()[batch["plane_mask"]])
    mm = torch.cat(centroid_offsets) * 1000
    print(
        f"GT planes from the visible centroid: median {mm.median():.1f} mm, "
        f"p90 {mm.quantile(0.9):.1f} mm ({mm.numel()} planes)"
    )

    labels = [
        onplane_targets(
            plane_distances(
                batch["points"], batch["plane_normals"], batch["plane_points"], batch["plane_mask"]
            ),
            eps1,
        )[0]
        for batch in batches
    ]
    generator = torch.Generator().manual_seed(0)
    for noise in OFFSET_NOISE_MM:
        auroc = BinaryAUROC(thresholds=400)
        for batch, batch_labels in zip(batches, labels, strict=True):
            normals = batch["plane_normals"]
            shift = torch.randn(normals.shape[:2], generator=generator) * noise / 1000
            shifted = batch["plane_points"] + shift[..., None] * normals
            distance = plane_distances(batch["points"], normals, shifted, batch["plane_mask"])
            if distance.shape[-1]:  # a batch without any GT plane has no distances
                score = torch.exp(-distance.min(dim=-1).values / 0.003)
                auroc.update(score.flatten(), batch_labels.flatten())
        print(f"oracle AUROC, plane offset noise {noise:4.1f} mm: {float(auroc.compute()):.3f}")

    if args.ckpt is None:
        return
    from symlit.checkpoints import load_module

    module, _ = load_module(args.ckpt, torch.device("cpu"))
    angles, offset_errors = [], []
    edges = [float(edge) for edge in cfg.bins.occlusion]
    names = [*bin_labels(edges, 100, " %"), "all"]
    bin_aurocs = [BinaryAUROC(thresholds=400) for _ in names]
    bin_counts = [0 for _ in names]
    with torch.no_grad():
        for batch, batch_labels in zip(batches, labels, strict=True):
            outputs = module(batch)
            confidence = torch.sigmoid(outputs["onplane_logits"])
            members = bin_membership(batch["occlusion"], edges)  # (B, bins)
            members = torch.cat([members, members.new_ones(len(members), 1)], dim=1)  # + all
            for index, auroc in enumerate(bin_aurocs):
                chosen = members[:, index]
                auroc.update(confidence[chosen].flatten(), batch_labels[chosen].flatten())
                bin_counts[index] += int(chosen.sum())
            if "proposal_normals" not in outputs:
                raise SystemExit(f"{args.ckpt}: the network has no plane proposals")
            normals, gt_normals = outputs["proposal_normals"], batch["plane_normals"]
            angle = normal_angle_deg(normals[:, :, None], gt_normals[:, None])  # (B, P, K)
            _, error = plane_pair_errors(
                normals,
                outputs["proposal_points"],
                gt_normals,
                batch["plane_points"],
                batch["points"].mean(dim=1),
            )
            closest = angle.argmin(dim=1, keepdim=True)  # (B, 1, K)
            mask = batch["plane_mask"]
            angles.append(angle.gather(1, closest)[:, 0][mask])
            offset_errors.append(error.gather(1, closest)[:, 0][mask])
    angle, offset = torch.cat(angles), torch.cat(offset_errors) * 1000
    print(
        f"proposals of {args.ckpt}: angle median {angle.median():.1f} deg, "
        f"offset median {offset.median():.1f} mm (closest proposal in angle per GT plane)"
    )
    for name, auroc, count in zip(names, bin_aurocs, bin_counts, strict=True):
        print(f"on-plane AUROC, occlusion {name}: {float(auroc.compute()):.3f} ({count} objects)")


if __name__ == "__main__":
    main()

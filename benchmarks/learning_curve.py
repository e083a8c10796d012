"""How fast the network fits a fixed subset: stage-one training AUROC per epoch.

    python benchmarks/learning_curve.py [--instances 256] [--epochs 12] [overrides ...]
    python benchmarks/learning_curve.py model.optimizer.lr=3e-3 model.net.neighbours=0

A diagnostic for issue 4: trains stage one on the first ``--instances`` training instances
of the configured dataset (no augmentation, batch 16, one process) and prints the mean
L_op and the on-plane AUROC on those same instances after every epoch. Any Hydra override
of `conf/config.yaml` can follow (model, data, optimiser).
"""

from __future__ import annotations

import argparse
import time

import hydra
import torch
from hydra import compose, initialize_config_dir
from torch.utils.data import DataLoader, Subset
from torchmetrics.classification import BinaryAUROC

from symlit.data.collate import collate_samples
from symlit.paths import CONFIG_DIR


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=256)
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of conf/config.yaml")
    args = parser.parse_args()
    torch.manual_seed(0)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "config", overrides=["data.num_workers=0", "data.augmentation=null", *args.overrides]
        )
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup("fit")
    subset = Subset(datamodule.datasets["fit"], list(range(args.instances)))
    batches = list(DataLoader(subset, batch_size=16, collate_fn=collate_samples))
    module = hydra.utils.instantiate(cfg.model)
    optimizer = module.optimizer_factory(params=module.parameters())
    start = time.perf_counter()
    for epoch in range(args.epochs):
        losses, plane_losses, auroc = [], [], BinaryAUROC(thresholds=200)
        for batch in batches:
            result = module._step(batch)
            optimizer.zero_grad()
            result["loss"].backward()
            optimizer.step()
            losses.append(float(result["loss_op"].detach()))
            plane_losses.append(float(result["loss_pl"].detach()))
            auroc.update(result["confidence"].detach().flatten(), result["labels"].flatten())
        print(
            f"epoch {epoch:2d}  L_op {sum(losses) / len(losses):.3f}  "
            f"L_pl {sum(plane_losses) / len(plane_losses):.3f}  "
            f"train AUROC {float(auroc.compute()):.3f}  {time.perf_counter() - start:.0f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()

"""Training throughput of the network: samples per second, both sizes.

    python benchmarks/bench_train.py [--steps 10] [--device cpu|cuda] [--precision 32 bf16]

Times forward + backward + Adam steps of the real `SymmetryModule` (stage two: both losses)
built from `conf/model/small.yaml` and `conf/model/densefusion.yaml`, on batches of the
shapes each is trained with (small: 16 samples, 1000 points, 64 x 64 crops; densefusion:
8 samples, 1000 points, 160 x 160 crops, DenseFusion's typical size). Data loading is not
included: `benchmarks/bench_reader.py` measures it. Each size runs in float32 and in bfloat16
autocast (Lightning's ``bf16-mixed``), one after the other.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import hydra
import torch
from hydra import compose, initialize_config_dir

from symlit.paths import CONFIG_DIR
from symlit.testing import box_predictions

SIZES = {"small": (16, 1000, 64), "densefusion": (8, 1000, 160)}


def batch_of(size: int, points: int, crop: int, device: torch.device) -> dict:
    cloud, _, _, gt_normals, centre = box_predictions(size, points, 5.0, seed=0)
    generator = torch.Generator().manual_seed(0)
    return {
        "points": cloud.to(device),
        "rgb": torch.randn(size, 3, crop, crop, generator=generator).to(device),
        "choose": torch.randint(0, crop * crop, (size, points), generator=generator).to(device),
        "class_id": torch.randint(1, 15, (size,), generator=generator).to(device),
        "plane_normals": gt_normals.to(device),
        "plane_points": centre[:, None].expand(-1, 3, -1).contiguous().to(device),
        "plane_mask": torch.ones(size, 3, dtype=torch.bool, device=device),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--precision", nargs="+", default=["32", "bf16"], choices=["32", "bf16"])
    args = parser.parse_args()
    device = torch.device(args.device)
    for (name, (size, points, crop)), precision in itertools.product(SIZES.items(), args.precision):
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = compose("config", overrides=[f"model={name}"])
        module = hydra.utils.instantiate(cfg.model).to(device)
        module.stage = 2
        optimizer = module.optimizer_factory(params=module.parameters())
        batch = batch_of(size, points, crop, device)
        timings = []
        for step in range(args.steps + 2):
            if device.type == "cuda":
                torch.cuda.synchronize()
            start = time.perf_counter()
            with torch.autocast(device.type, torch.bfloat16, enabled=precision == "bf16"):
                loss = module._step(batch)["loss"]
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            if device.type == "cuda":
                torch.cuda.synchronize()
            if step >= 2:  # warm-up
                timings.append(time.perf_counter() - start)
        parameters = sum(p.numel() for p in module.parameters()) / 1e6
        rate = size / statistics.median(timings)
        print(
            f"{name:12s} {parameters:5.2f} M parameters, batch {size} x {points} points, "
            f"{crop}x{crop} crops, {device.type} ({torch.get_num_threads()} threads), "
            f"{'bf16 autocast' if precision == 'bf16' else 'float32'}: "
            f"{rate:.1f} samples/s"
        )


if __name__ == "__main__":
    main()

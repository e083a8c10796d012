"""Training throughput of the network: samples per second, arithmetic and share of peak.

    python benchmarks/bench_train.py [--steps 10] [--sizes small densefusion]
        [--precision 32 bf16] [--profile] [--end-to-end 60] [--device cpu|cuda]

Per network size and precision: samples per second of forward + backward + Adam steps of
the real `SymmetryModule` (stage two: every loss) built from `conf/model/<size>.yaml`, on
fixed batches of the shapes each is trained with (small: 16 samples, 1000 points, 64 x 64
crops; densefusion: 8 samples, 1000 points, 160 x 160 crops); the GFLOP of one step
(`torch.utils.flop_counter.FlopCounterMode`), the GFLOP/s achieved and their share of a
2048 x 2048 matmul's rate in the same precision and process, and the samples per second
the same arithmetic would reach at that rate (about the most the same function can gain).
bfloat16 (Lightning's ``bf16-mixed`` autocast) is measured where the hardware has it, or
when asked for.
``--profile`` prints the ten operators of largest self time over five steps
(`torch.profiler`). ``--end-to-end N`` also times `trainer.fit` of the default run
(`python -m symlit.train`, its data rendered and prepared first if not cached) for N
training steps, loading included, without validation.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import hydra
import lightning as L
import torch
from hydra import compose, initialize_config_dir
from machine import matmul_rate
from torch.utils.flop_counter import FlopCounterMode

from symlit.paths import CONFIG_DIR
from symlit.resolvers import default_precision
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


def compose_config(*overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides))


class Trainable:
    """A module, its optimiser and a fixed batch: one call is one training step."""

    def __init__(self, size: str, precision: str, device: torch.device) -> None:
        cfg = compose_config(f"model={size}")
        self.module = hydra.utils.instantiate(cfg.model).to(device)
        self.module.stage = 2
        self.optimizer = self.module.optimizer_factory(params=self.module.parameters())
        self.batch = batch_of(*SIZES[size], device)
        self.bf16 = precision == "bf16"
        self.device = device

    def loss(self) -> torch.Tensor:
        with torch.autocast(self.device.type, torch.bfloat16, enabled=self.bf16):
            return self.module._step(self.batch)["loss"]

    def __call__(self) -> None:
        loss = self.loss()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        if self.device.type == "cuda":
            torch.cuda.synchronize()

    def gflop(self) -> float:
        """GFLOP of one forward and backward."""
        counter = FlopCounterMode(display=False)
        with counter:
            self.loss().backward()
        self.optimizer.zero_grad()
        return counter.get_total_flops() / 1e9


def profile(step: Trainable, steps: int = 5) -> str:
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            step()
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=10)


class _StepClock(L.Callback):
    """Wall time and samples of every training step after ``skip`` warm-up steps."""

    def __init__(self, skip: int) -> None:
        self.skip, self.samples = skip, 0
        self.start = self.end = 0.0

    def on_train_batch_start(self, trainer, module, batch, batch_idx) -> None:
        if batch_idx == self.skip:
            self.start = time.perf_counter()

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx) -> None:
        if batch_idx >= self.skip and batch is not None:
            self.samples += len(batch["class_id"])
            self.end = time.perf_counter()


def end_to_end(steps: int, overrides: list[str]) -> str:
    """Samples per second of the default run's `trainer.fit` over ``steps`` steps."""
    cfg = compose_config(*overrides)
    L.seed_everything(cfg.seed, workers=True)
    datamodule = hydra.utils.instantiate(cfg.data)
    module = hydra.utils.instantiate(cfg.model)
    module.stage = 2
    clock = _StepClock(skip=min(10, steps // 4))
    trainer = L.Trainer(
        max_steps=steps,
        limit_val_batches=0,
        num_sanity_val_steps=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        precision=cfg.trainer.precision,
        callbacks=[clock],
    )
    datamodule.prepare_data()
    datamodule.setup("fit")  # rendering and preparing are not timed
    trainer.fit(module, datamodule=datamodule)
    rate = clock.samples / (clock.end - clock.start)
    return (
        f"end to end: trainer.fit of the default run, {clock.samples} samples in "
        f"{clock.end - clock.start:.1f} s after {clock.skip} warm-up steps "
        f"({cfg.trainer.precision}, {cfg.data.num_workers} loader workers): {rate:.1f} samples/s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    default_precisions = ["32", "bf16"] if default_precision() == "bf16-mixed" else ["32"]
    parser.add_argument(
        "--precision", nargs="+", default=default_precisions, choices=["32", "bf16"]
    )
    parser.add_argument("--profile", action="store_true", help="top-10 operators per run")
    parser.add_argument("--end-to-end", type=int, default=0, metavar="STEPS")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("overrides", nargs="*", help="config overrides of the end-to-end run")
    args = parser.parse_args()
    device = torch.device(args.device)
    peaks = {
        precision: matmul_rate(device, torch.bfloat16 if precision == "bf16" else torch.float32)
        for precision in args.precision
    }
    for precision, peak in peaks.items():
        print(f"matmul 2048 x 2048, {precision}: {peak:.0f} GFLOP/s")
    for size, precision in itertools.product(args.sizes, args.precision):
        step = Trainable(size, precision, device)
        timings = []
        for index in range(args.steps + 2):
            start = time.perf_counter()
            step()
            if index >= 2:  # warm-up
                timings.append(time.perf_counter() - start)
        seconds = statistics.median(timings)
        gflop = step.gflop()
        batch, points, crop = SIZES[size]
        parameters = sum(p.numel() for p in step.module.parameters()) / 1e6
        print(
            f"{size:12s} {parameters:5.2f} M parameters, batch {batch} x {points} points, "
            f"{crop}x{crop} crops, {device.type} ({torch.get_num_threads()} threads), "
            f"{'bf16 autocast' if precision == 'bf16' else 'float32'}: "
            f"{batch / seconds:.1f} samples/s, {gflop:.1f} GFLOP per step, "
            f"{gflop / seconds:.0f} GFLOP/s = {100 * gflop / seconds / peaks[precision]:.0f} % "
            f"of the matmul's (at its rate: {batch * peaks[precision] / gflop:.0f} samples/s)"
        )
        if args.profile:
            print(profile(step))
    if args.end_to_end:
        print(end_to_end(args.end_to_end, args.overrides))


if __name__ == "__main__":
    main()

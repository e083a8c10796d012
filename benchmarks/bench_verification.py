"""Time plane detection from network outputs: the paper's fusion and the verified default.

    python benchmarks/bench_verification.py --ckpt RUN/checkpoints/best.ckpt \
        [--threads 2] [--repeats 3] [hydra overrides of conf/evaluate.yaml, after the
        real validation frames' data settings]

Runs the network once on every instance of the evaluation split (by default the shared
real validation frames), then times :func:`symlit.network_planes.detect_network` on
those outputs in batches of ``data.batch_size`` for ``inference=paper`` (RANSAC alone),
``inference=default`` (RANSAC + verification, with the class templates registered to each
object) and the default without the templates, and the default's registration of the
class templates alone (:func:`symlit.class_prior.template_candidates`). Prints
milliseconds per object (the best of ``--repeats`` passes), and the machine's speed before
and after (:mod:`machine`: this VM's speed varies).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import hydra
import torch
from hydra import compose, initialize_config_dir
from machine import machine_state

from symlit.checkpoints import load_module
from symlit.class_prior import template_candidates
from symlit.paths import CONFIG_DIR

REAL_VAL = [
    "data=ycb",
    "data.root=../shared/ycb",
    "data.test_list=image_sets/real_val.txt",
]


def skipped(variant: str, override: str) -> bool:
    """Whether ``override`` sets a part of the inference config that ``variant`` lacks."""
    if variant == "paper":
        return "verification" in override
    return variant.endswith("without the class templates") and "templates." in override


def best_time(work: Callable[[torch.Generator], None], repeats: int) -> float:
    """The fastest of ``repeats`` runs of ``work`` (seconds), each with a generator seeded 0."""
    best = float("inf")
    for _ in range(repeats):
        generator = torch.Generator().manual_seed(0)
        start = time.perf_counter()
        with torch.no_grad():
            work(generator)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", required=True)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args, overrides = parser.parse_known_args()
    torch.set_num_threads(args.threads)
    configs = {}
    variants = {
        "paper": ["inference=paper"],
        "default": ["inference=default"],
        "default without the class templates": [
            "inference=default",
            "inference.verification.templates=null",
        ],
    }
    for name, choice in variants.items():
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = compose(
                "evaluate",
                overrides=[
                    *choice,
                    *REAL_VAL,
                    "data.num_workers=0",
                    # inference=paper has no verification, the last variant no templates.
                    *[o for o in overrides if not skipped(name, o)],
                ],
            )
        configs[name] = hydra.utils.instantiate(cfg.inference)
    module, sample_settings = load_module(args.ckpt, torch.device("cpu"))
    datamodule = hydra.utils.instantiate(cfg.data, **sample_settings)
    verification = configs["default"].verification
    module.adopt_classes(datamodule.library(), verification)
    # The samples of symlit.evaluate's verified default, for every variant.
    datamodule.keep_whole_labels(module.whole_label_classes(verification))
    datamodule.setup("test")
    batches = []
    with torch.no_grad():
        for batch in datamodule.test_dataloader():
            if batch is not None:
                outputs = {k: v.float() for k, v in module(batch).items()}
                batches.append((batch, outputs))
    objects = sum(len(batch["points"]) for batch, _ in batches)
    print(f"{objects} objects in {len(batches)} batches, {args.threads} thread(s)")
    print(machine_state())
    for name, inference in configs.items():

        def detect(generator: torch.Generator, inference=inference) -> None:
            for batch, outputs in batches:
                module.detect(batch, outputs, inference, generator)

        seconds = best_time(detect, args.repeats)
        print(f"{name}: {1000 * seconds / objects:.2f} ms per object")

    def register(generator: torch.Generator) -> None:
        for batch, _ in batches:
            template_candidates(
                batch["points"],
                module.templates_of(batch["class_id"], configs["default"].verification),
                batch["depth_window"],
                batch["window_intrinsics"],
                configs["default"].verification.templates,
                generator,
            )

    seconds = best_time(register, args.repeats)
    print(f"the default's template registration: {1000 * seconds / objects:.2f} ms per object")
    print(machine_state())


if __name__ == "__main__":
    main()

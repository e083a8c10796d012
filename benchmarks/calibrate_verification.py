"""Fit the calibrated confidence of the verification on a split's candidates.

    python benchmarks/calibrate_verification.py --ckpt RUN/checkpoints/best.ckpt \
        [--split validate] [hydra overrides of conf/evaluate.yaml, e.g. data.models_root=...]

Runs the network, the RANSAC and the verification (``conf/inference/default.yaml``) on
every instance of a synthetic split, labels each refined candidate by Table 1's matching
rule (1 cm, 20 degrees to the GT plane of closest normal) and fits the logistic model
``sigmoid(bias + sum_k w_k feature_k)`` (L2-regularised, L-BFGS). Prints the weights as
the ``calibration:`` block of ``conf/verification/default.yaml`` (the objects whose class
model is registered), or with ``inference.verification.templates=null`` as its
``calibration_without_model:`` block (the objects without one), and the candidates' AP
under the current and the fitted weights. The second block's bias is then lowered until
the planes of confidence >= 0.5 on the same split are right 9 times in 10 (its comment in
the config gives the command); that moves no plane's rank. Never run it on real
validation frames: they choose settings, they do not train them.
"""

from __future__ import annotations

import argparse

import hydra
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from symlit.checkpoints import load_module
from symlit.metrics import match_planes
from symlit.network_planes import verify_network_planes
from symlit.paths import CONFIG_DIR
from symlit.progress import with_progress
from symlit.verification import (
    CandidateFeatures,
    calibrated_confidence,
    without_model_planes,
)


def collect(
    cfg, ckpt: str, split: str, seed: int, with_model: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """Features (C, F) and match labels (C,) of every real candidate of the split's objects
    that a class model poses planes for (``with_model``) or of the others: the candidates
    each block of the calibration scores (:func:`symlit.verification.verify_planes`)."""
    device = torch.device("cpu")
    module, overrides = load_module(ckpt, device)
    datamodule = hydra.utils.instantiate(cfg.data, **overrides)
    datamodule.prepare_data()
    datamodule.setup(split if split == "test" else "validate")
    loader = datamodule.test_dataloader() if split == "test" else datamodule.val_dataloader()
    inference = hydra.utils.instantiate(cfg.inference)
    if inference.verification is None:
        raise SystemExit("the inference config has no verification to calibrate")
    module.adopt_classes(datamodule.objects, inference.verification)
    generator = torch.Generator().manual_seed(seed)
    features, labels = [], []
    for batch in with_progress(loader, "Collecting candidates"):
        if batch is None:
            continue
        with torch.no_grad():
            _, candidates, candidate_features = verify_network_planes(
                batch["points"],
                module(batch),
                batch["depth_window"],
                batch["window_intrinsics"],
                inference,
                generator,
                templates=module.templates_of(batch["class_id"], inference.verification),
            )
        _, matched = match_planes(
            candidates.normals,
            candidates.points,
            candidates.mask,
            batch["plane_normals"],
            batch["plane_points"],
            batch["plane_mask"],
            float(cfg.metric.angle_threshold),
            torch.tensor([float(cfg.metric.distance_thresholds[0])]),
        )
        unposed = without_model_planes(candidate_features.is_template > 0, candidates.mask)
        usable = candidates.mask & batch["plane_mask"].any(dim=1, keepdim=True)
        usable = usable & (unposed != with_model)
        features.append(candidate_features.stack()[usable])
        labels.append(matched[..., 0][usable].float())
    return torch.cat(features), torch.cat(labels)


def average_precision(scores: torch.Tensor, labels: torch.Tensor) -> float:
    """AP of ranking candidates by score (each candidate one retrieval)."""
    order = scores.argsort(descending=True)
    hits = labels[order]
    precision = hits.cumsum(0) / torch.arange(1, len(hits) + 1)
    return float((precision * hits).sum() / hits.sum().clamp_min(1))


def fit_logistic(features: torch.Tensor, labels: torch.Tensor, l2: float) -> torch.Tensor:
    """(F + 1,) weights, bias last, of an L2-regularised logistic regression."""
    design = torch.cat([features, torch.ones(len(features), 1)], dim=1).double()
    weights = torch.zeros(design.shape[1], dtype=torch.float64, requires_grad=True)
    optimizer = torch.optim.LBFGS([weights], max_iter=500, line_search_fn="strong_wolfe")
    targets = labels.double()

    def closure():
        optimizer.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(design @ weights, targets)
        loss = loss + l2 * (weights[:-1] ** 2).sum()
        loss.backward()
        return loss

    optimizer.step(closure)
    return weights.detach()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", required=True)
    parser.add_argument("--split", default="validate", choices=["validate", "test"])
    parser.add_argument("--l2", type=float, default=1e-3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--exclude", nargs="*", default=[], help="features left out of the model (weight 0)"
    )
    args, overrides = parser.parse_known_args()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=["data.num_workers=0", *overrides])
    names = CandidateFeatures.names()
    with_model = cfg.inference.verification.templates is not None
    block = "calibration" if with_model else "calibration_without_model"
    features, labels = collect(cfg, args.ckpt, args.split, args.seed, with_model)
    current = OmegaConf.to_container(cfg.inference.verification[block])
    as_features = CandidateFeatures(*features.unbind(-1))
    before = calibrated_confidence(as_features, current)
    unknown = set(args.exclude) - set(names)
    if unknown:
        raise SystemExit(f"--exclude: no features {sorted(unknown)} (expected some of {names})")
    kept = torch.tensor([name not in args.exclude for name in names])
    weights = torch.zeros(len(names) + 1, dtype=torch.float64)
    fitted = fit_logistic(features[:, kept], labels, args.l2)
    weights[torch.cat([kept, torch.tensor([True])])] = fitted
    after = torch.sigmoid(
        torch.cat([features, torch.ones(len(features), 1)], 1).double() @ weights
    ).float()
    print(f"{len(labels)} candidates, {int(labels.sum())} matching a GT plane")
    print(
        f"candidate AP: current weights {average_precision(before, labels):.3f}, "
        f"fitted {average_precision(after, labels):.3f}"
    )
    print(f"{block}:")
    print(f"  bias: {float(weights[-1]):.3f}")
    for name, value in zip(names, weights[:-1].tolist(), strict=True):
        print(f"  {name}: {value:.3f}")
    overrides = [f"inference.verification.{block}.bias={float(weights[-1]):.3f}"]
    overrides += [
        f"inference.verification.{block}.{name}={value:.3f}"
        for name, value in zip(names, weights[:-1].tolist(), strict=True)
    ]
    print("as overrides:", " ".join(overrides))


if __name__ == "__main__":
    main()

"""RANSAC fusion speed: batched torch vs a per-object NumPy/SciPy reference.

    python benchmarks/bench_ransac.py [--objects 256] [--points 1000] [--threads 2]

The issue's target: 256 objects of 1000 points in one batch at most 0.5 ms per object, at
least 10x faster than a straightforward per-object NumPy/SciPy version of the same three
steps with Nelder-Mead refinement (the authors' optimiser). Also reports how closely the
planes of the two agree (same inputs; each version draws its own hypotheses).
"""

from __future__ import annotations

import argparse
import statistics
import time

import hydra
import numpy as np
import torch
from omegaconf import OmegaConf
from scipy.optimize import minimize

from symlit.geometry import normal_angle_deg
from symlit.inference import RansacConfig, fuse_planes
from symlit.paths import CONFIG_DIR
from symlit.testing import box_predictions


def _l1(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.minimum(np.abs(a - b).sum(-1), np.abs(a + b).sum(-1))


def reference_fusion(points, confidence, normals, config: RansacConfig, rng) -> list[tuple]:
    """One object, NumPy/SciPy, the three steps, the refit by Nelder-Mead on the voters near
    the hypothesis (the objective of :func:`symlit.inference.refine_planes`)."""
    threshold = max(
        config.confidence_floor,
        config.confidence_mix * confidence.max() + (1 - config.confidence_mix) * confidence.mean(),
    )
    active = confidence > threshold
    planes = []
    while active.sum() >= config.min_points and len(planes) < config.max_planes:
        candidates = np.flatnonzero(active)
        picks = rng.choice(candidates, size=min(config.hypotheses, len(candidates)), replace=False)
        best, best_support = None, -1
        for index in picks:
            normal, centre = normals[index], points[index]
            distance = np.abs((points[active] - centre) @ normal)
            agree = _l1(normals[active], normal) < config.vote_distance
            support = np.sum(agree & (distance < config.inlier_distance)) * 10_000
            support += np.sum(agree & (distance < config.loose_distance))
            if support > best_support:
                best, best_support = index, support
        normal, centre = normals[best], points[best]
        votes = active & (_l1(normals, normal) < config.vote_distance)
        near = votes & (np.abs((points - centre) @ normal) <= config.refine_distance)
        voters, voter_normals = points[near], normals[near]

        def cost(x: np.ndarray, voters=voters, voter_normals=voter_normals) -> float:
            # symlit.inference.refine_planes's objective: squared distances plus the
            # predicted normals' disagreement at the scale normal_scale.
            n = x[:3] / max(np.linalg.norm(x[:3]), 1e-12)
            distance = ((voters - x[3:]) @ n) ** 2
            disagreement = config.normal_scale**2 * (1 - (voter_normals @ n) ** 2)
            return float((distance + disagreement).sum())

        result = minimize(
            cost,
            np.concatenate([normal, centre]),
            method="Nelder-Mead",
            options={"maxiter": 600, "xatol": 1e-6, "fatol": 1e-9},
        )
        normal = result.x[:3] / np.linalg.norm(result.x[:3])
        centre = result.x[3:]
        distance = np.abs((points - centre) @ normal)
        covered = votes & (distance < config.inlier_distance)
        deviation = _l1(normals[votes], normal).mean() / 3 if votes.any() else 0.0
        score = covered.sum() / max(votes.sum(), 1) - config.deviation_penalty * deviation
        if votes.sum() >= config.min_votes:
            planes.append((normal, centre, float(np.clip(score, 0, 1))))
        active = active & ~(_l1(normals, normal) < config.removal_distance)
    return sorted(planes, key=lambda p: -p[2])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=256)
    parser.add_argument("--points", type=int, default=1000)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument(
        "--reference-objects", type=int, default=64, help="objects timed with the slow reference"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    config = hydra.utils.instantiate(OmegaConf.load(CONFIG_DIR / "ransac" / "paper.yaml"))
    points, confidence, normals, gt_normals, _ = box_predictions(
        args.objects, args.points, 5.0, seed=0
    )
    fuse_planes(points, confidence, normals, config)  # warm-up
    timings = []
    for repeat in range(7):
        start = time.perf_counter()
        fused = fuse_planes(
            points, confidence, normals, config, generator=torch.Generator().manual_seed(repeat)
        )
        timings.append(time.perf_counter() - start)
    batched_ms = statistics.median(timings) * 1e3 / args.objects

    rng = np.random.default_rng(0)
    count = min(args.reference_objects, args.objects)
    start = time.perf_counter()
    reference = [
        reference_fusion(
            points[b].double().numpy(),
            confidence[b].double().numpy(),
            normals[b].double().numpy(),
            config,
            rng,
        )
        for b in range(count)
    ]
    reference_ms = (time.perf_counter() - start) * 1e3 / count

    angles, offsets, recovered = [], [], 0
    for b in range(count):
        for normal, point, score in reference[b]:
            if score <= 0:
                continue
            ours = fused.normals[b][fused.mask[b]]
            if not len(ours):
                continue
            angle = normal_angle_deg(ours, torch.from_numpy(normal).float())
            k = int(angle.argmin())
            angles.append(float(angle[k]))
            offset = fused.points[b][fused.mask[b]][k] - torch.from_numpy(point).float()
            offsets.append(abs(float(offset @ torch.from_numpy(normal).float())))
        for k in range(3):
            gt = gt_normals[b, k]
            if fused.mask[b].any():
                angle = normal_angle_deg(fused.normals[b][fused.mask[b]], gt).min()
                recovered += float(angle) < 2.0
    print(f"{args.objects} objects x {args.points} points, {args.threads} torch thread(s):")
    print(
        f"  batched torch fusion:        {batched_ms:.3f} ms per object "
        f"({batched_ms * args.objects:.1f} ms per batch)"
    )
    print(f"  per-object NumPy/Nelder-Mead: {reference_ms:.2f} ms per object ({count} objects)")
    print(f"  speed ratio: {reference_ms / batched_ms:.1f}x")
    print(
        f"  agreement on {len(angles)} reference planes: median angle "
        f"{statistics.median(angles):.2f} deg, median offset "
        f"{statistics.median(offsets) * 1e3:.2f} mm"
    )
    print(f"  GT planes recovered within 2 deg by the batched fusion: {recovered}/{3 * count}")


if __name__ == "__main__":
    main()

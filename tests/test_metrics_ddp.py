"""SymmetryPR and PlaneErrors on two gloo ranks equal one process's figures.

In a module of its own: the spawned ranks import this file, and so only the metrics,
not Lightning and the commands the other evaluation tests need.
"""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from symlit.inference import fuse_planes
from symlit.metrics import SymmetryPR
from symlit.plane_errors import PlaneErrors
from symlit.testing import box_predictions

from .test_inference import ransac_config
from .test_metrics import PAPER_BIN_KEYS, flat


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _batches():
    """Ten instances of fused-free box predictions, GT planes and bins."""
    points, confidence, normals, gt_normals, centre = box_predictions(10, 600, 8.0, seed=4)
    gt_points = centre[:, None].expand(-1, 3, -1).clone()
    gt_mask = torch.ones(10, 3, dtype=torch.bool)
    gt_mask[3, 2] = False
    occlusion = torch.linspace(0.3, 0.95, 10)
    circumference = torch.linspace(0.05, 0.3, 30).reshape(10, 3)
    return points, confidence, normals, gt_normals, gt_points, gt_mask, occlusion, circumference


def _update(metrics: tuple[SymmetryPR, PlaneErrors], rows: slice) -> None:
    points, confidence, normals, gt_n, gt_p, gt_m, occ, circ = _batches()
    planes = fuse_planes(
        points[rows],
        confidence[rows],
        normals[rows],
        ransac_config(),
        generator=torch.Generator().manual_seed(0),
    )
    pr, errors = metrics
    pr.update(gt_n[rows], gt_p[rows], gt_m[rows], occ[rows], circ[rows], planes=planes)
    errors.update(gt_n[rows], gt_p[rows], gt_m[rows], occ[rows], planes=planes)


def _metric() -> tuple[SymmetryPR, PlaneErrors]:
    pr = SymmetryPR([0.01, 0.02, 0.03, 0.04, 0.05], 20.0, [0.6, 0.8], [0.10, 0.15])
    return pr, PlaneErrors.like(pr)


def _results(metrics: tuple[SymmetryPR, PlaneErrors]) -> dict:
    pr, errors = metrics
    result = pr.compute()
    return {**{k: result[k] for k in PAPER_BIN_KEYS}, **errors.compute()}


def _rank(rank: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    metrics = _metric()
    # Different numbers of instances per rank: 7 and 3.
    _update(metrics, slice(0, 7) if rank == 0 else slice(7, 10))
    result = _results(metrics)
    if rank == 0:
        Path(out).write_text(json.dumps(result))
    dist.destroy_process_group()


@pytest.mark.slow
@pytest.mark.ddp
def test_symmetry_pr_is_the_same_on_two_ranks_as_in_one_process(tmp_path):
    # Per-rank RANSAC draws differ from one process's: fuse first, then split the planes.
    single = _metric()
    _update(single, slice(0, 7))
    _update(single, slice(7, 10))
    expected = _results(single)
    assert expected["errors"]["all"]["matched"] > 0
    out = tmp_path / "ddp.json"
    mp.spawn(_rank, args=(_free_port(), str(out)), nprocs=2, join=True)
    assert flat(json.loads(out.read_text())) == pytest.approx(flat(expected), nan_ok=True)
    assert expected["all"]["0.01"]["recall"] > 0  # a case where detections do count

"""Reflective planes found on complete models, for BOP datasets without a plane annotation.

    python -m symlit.data.bop planes root=BOP_ROOT out=symmetries.txt [tolerance=1.5]

On the 21 YCB-Video models it finds 34 of the 35 annotated planes again (within 10
degrees), 5 planes the annotation lacks and 9 planes through an axis of revolution
(``python benchmarks/model_planes.py``, docs/results.md).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from symlit.data.bop import read_json, read_ply_vertices
from symlit.data.ycb import SymmetryAnnotation, write_symmetries
from symlit.geometry import (
    estimate_normals,
    mirror_pair_planes,
    plane_modes,
    principal_planes,
    reflect_points,
    select_planes,
    symmetric_fit,
)

log = logging.getLogger(__name__)


def model_planes(
    points: np.ndarray,
    tolerance: float = 1.5,
    far: float = 4.0,
    max_planes: int = 3,
    seed: int = 0,
) -> SymmetryAnnotation:
    """Reflective planes of a complete model (metres, its own frame) for a dataset without
    a plane annotation: candidates from the principal planes, the frame's axis planes
    through the box centre and the modes of random point pairs whose normals mirror each
    other, refined by symmetric fitting; kept where the reflected model lands on itself
    (median nearest-neighbour distance at most ``tolerance``, metres), best first, no two
    closer than 10 degrees or oblique (a surface of revolution is reported by one plane and
    its axis comes from ``models_info.json``).

    Returns:
        the planes through one centre (the least-squares point of the planes nearest the
        box centre), no axis.
    """
    generator = torch.Generator().manual_seed(seed)
    centre = (points.min(0) + points.max(0)) / 2
    local = torch.from_numpy((points - centre)[None]).float()
    normals, spacing = estimate_normals(local, 16)
    pairs, kept = mirror_pair_planes(local, normals, 4000, 10.0, 0.01, generator)
    modes, found = plane_modes(pairs, kept, 12, 6.0, 0.006)
    axis_planes = torch.cat([torch.eye(3), torch.zeros(3, 1)], 1)[None]
    candidates = torch.cat([principal_planes(local), axis_planes, modes], 1)
    valid = torch.cat([torch.ones(1, 6, dtype=torch.bool), found], 1)
    sources = torch.randperm(local.shape[1], generator=generator)[:512][None]
    radii = np.linspace(0.02, max(2 * float(spacing[0]), 0.002), 8).tolist()
    refined = symmetric_fit(local, normals, candidates, sources, radii, 30.0, 0.01)[0]
    tree = cKDTree(local[0].numpy())
    # How far each reflected point lands from the model, per plane.
    mirrored = reflect_points(local[0].expand(len(refined), -1, -1), refined)
    distances = [tree.query(reflected)[0] for reflected in mirrored.numpy()]
    typical = torch.tensor([float(np.median(d)) for d in distances])
    worst = torch.tensor([float(np.quantile(d, 0.9)) for d in distances])
    unit = float(spacing[0])
    keep = valid[0] & (typical <= tolerance * unit) & (worst <= far * unit)
    score = torch.where(keep, -typical, torch.full_like(typical, -1e9))
    picks, chosen = select_planes(
        refined[None], score[None], score[None] > -1e9, max_planes, 10.0, 0.01, 5.0
    )
    planes = refined[picks[0][chosen[0]]].numpy().astype(np.float64)
    if len(planes) == 0:
        return SymmetryAnnotation(centre, np.zeros((0, 3)), None)
    # The point nearest the box centre on all planes (n . x + d = 0 in the local frame).
    system = np.vstack([planes[:, :3], 1e-3 * np.eye(3)])
    target = np.concatenate([-planes[:, 3], np.zeros(3)])
    point = np.linalg.lstsq(system, target, rcond=None)[0]
    return SymmetryAnnotation(centre + point, planes[:, :3], None)


def annotate_models(root: Path, out: Path, tolerance: float = 1.5) -> list[SymmetryAnnotation]:
    """``symmetries.txt`` for the models of a BOP dataset that has no plane annotation, in
    the BOP models' frame (metres): planes by :func:`model_planes`, the axis of
    ``models_info.json``'s ``symmetries_continuous`` (then only the planes across the axis
    are kept: those containing it are implied by it), one centre on all of them."""
    info = read_json(root / "models" / "models_info.json", "per obj_id: the model's box")
    annotations = []
    for obj_id in sorted(int(key) for key in info):
        points = read_ply_vertices(root / "models" / f"obj_{obj_id:06d}.ply") / 1000
        found = model_planes(points, tolerance)
        continuous = info[str(obj_id)].get("symmetries_continuous") or []
        if continuous:
            axis = np.asarray(continuous[0]["axis"], dtype=np.float64)
            axis /= np.linalg.norm(axis)
            origin = np.asarray(continuous[0]["offset"], dtype=np.float64) / 1000
            across = [n for n in found.normals if abs(n @ axis) > np.cos(np.radians(10))]
            centre = origin
            if across:  # where the axis crosses the plane
                normal = across[0]
                centre = origin + axis * float(normal @ (found.center - origin)) / float(
                    normal @ axis
                )
            found = SymmetryAnnotation(centre, np.array(across).reshape(-1, 3), axis)
        annotations.append(found)
        log.info(
            "obj_%06d: %d plane(s)%s",
            obj_id,
            len(found.normals),
            ", an axis" if found.axis is not None else "",
        )
    write_symmetries(out, annotations)
    return annotations

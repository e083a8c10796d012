"""Drawings of detected planes: an object's points with its predicted and GT planes."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from symlit.geometry import plane_basis


def _plane_patch(normal: Tensor, point: Tensor, cloud: Tensor) -> np.ndarray:
    """(5, 3) closed outline of the plane's square patch over the cloud's extent."""
    first, second = plane_basis(normal[None])
    centre = cloud.mean(0)
    centre = centre - ((centre - point) @ normal) * normal  # the centroid, projected
    # Robust to stray pixels (depth edges, label bleed): the 95th percentile radius.
    half = 0.8 * float((cloud - centre).norm(dim=1).quantile(0.95))
    corners = [(-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1)]
    return np.stack([(centre + half * (a * first[0] + b * second[0])).numpy() for a, b in corners])


def draw_instance_planes(
    points: Tensor,
    predicted: list[dict[str, Any]],
    gt_normals: Tensor,
    gt_points: Tensor,
    title: str,
    max_points: int = 3000,
):
    """An object's points with its predicted planes (filled, by confidence) and GT planes
    (dashed outlines), camera frame, seen from the camera.

    Args:
        points: (N, 3) the object's points, metres.
        predicted: predictions-file plane entries (``normal``, ``point``, ``confidence``).
        gt_normals, gt_points: (K, 3) the GT planes.
        title: figure title.
        max_points: points drawn at most (an even subset).

    Returns:
        the matplotlib figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    cloud = points[:: max(1, points.shape[0] // max_points)].to(torch.float64)
    figure = plt.figure(figsize=(5.0, 5.0))
    axis = figure.add_subplot(projection="3d")
    axis.scatter(*cloud.T.numpy(), s=1, c="0.35", depthshade=False)
    colours = plt.get_cmap("autumn")
    for plane in predicted:
        patch = _plane_patch(
            torch.tensor(plane["normal"], dtype=torch.float64),
            torch.tensor(plane["point"], dtype=torch.float64),
            cloud,
        )
        colour = colours(1.0 - float(plane["confidence"]))
        axis.add_collection3d(Poly3DCollection([patch[:4]], alpha=0.35, facecolor=colour))
        axis.plot(*patch.T, color=colour, label=f"predicted, conf {plane['confidence']:.2f}")
    for normal, point in zip(gt_normals.double(), gt_points.double(), strict=True):
        patch = _plane_patch(normal, point, cloud)
        axis.plot(*patch.T, color="tab:green", linestyle="--", label="GT")
    # Camera frame: x right, y down, z away from the camera.
    axis.view_init(elev=-70, azim=-90)
    middle = cloud.median(dim=0).values
    extent = float((cloud - middle).norm(dim=1).quantile(0.95))
    for setter, centre in zip(
        (axis.set_xlim, axis.set_ylim, axis.set_zlim), middle.tolist(), strict=True
    ):
        setter(centre - extent, centre + extent)
    axis.set_xlabel("x (m)")
    axis.set_ylabel("y (m)")
    axis.set_zlabel("z (m)")
    handles, labels = axis.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    axis.legend(unique.values(), unique.keys(), loc="upper left", fontsize=7)
    axis.set_title(title, fontsize=9)
    figure.tight_layout()
    return figure

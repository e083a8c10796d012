"""Drawings of detected planes and axes: over the colour image, and an object's points in
3-D."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from symlit.geometry import (
    extent_along,
    plane_basis,
    plane_from_normal_point,
    project,
    signed_distance,
)


@dataclass(frozen=True)
class InstanceDrawing:
    """What the overlay draws of one instance.

    Attributes:
        label: its legend entry.
        rows, cols: (V,) image pixel of each of its valid pixels.
        points: (V, 3) those pixels back-projected, camera frame, metres.
        planes: its predictions-file plane entries (``normal``, ``point``, ``confidence``).
        axes: its predictions-file axis entries (``direction``, ``point``, ``confidence``).
    """

    label: str
    rows: np.ndarray
    cols: np.ndarray
    points: Tensor
    planes: list[dict[str, Any]]
    axes: list[dict[str, Any]]


def axis_segment(direction: Tensor, point: Tensor, cloud: Tensor) -> Tensor:
    """(2, 3) the stretch of the axis ``(point, direction)`` ((3,) each) along which the
    cloud (N, 3) lies, metres."""
    direction = direction / direction.norm()
    extent = extent_along(cloud[None], point[None], direction[None])[0]  # (2,)
    return point + extent[:, None] * direction


def draw_frame_planes(
    color: np.ndarray,
    instances: Sequence[InstanceDrawing],
    min_confidence: float,
    faint: bool,
    band: float,
    intrinsics: Tensor | None = None,
):
    """The colour image with each detected plane drawn where it cuts its object, and each
    axis where it runs through it.

    A plane is drawn as the instance's visible pixels within ``band`` of it (a line
    across the object), in the instance's colour, labelled with its confidence; an axis
    (with ``intrinsics``) as the dashed projection of its stretch along the object. Those
    below ``min_confidence`` are drawn faint, or left out when ``faint`` is False. The
    figure has the image's size in pixels (at its dpi).

    Args:
        color: (H, W, 3) uint8 RGB.
        instances: what to draw per instance.
        min_confidence: planes below are faint or left out.
        faint: draw the planes below ``min_confidence`` faint instead of leaving them out.
        band: metres from the plane.
        intrinsics: (3, 3) the camera matrix, to draw the axes (None: planes only).

    Returns:
        the matplotlib figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    height, width = color.shape[:2]
    dpi = 100
    figure = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    axis = figure.add_axes((0.0, 0.0, 1.0, 1.0))
    axis.imshow(color, interpolation="nearest")
    axis.set_xlim(-0.5, width - 0.5)
    axis.set_ylim(height - 0.5, -0.5)
    axis.axis("off")
    palette = plt.get_cmap("tab10")
    handles = []
    size = max(0.6, 1.2 * width / 640)
    for number, drawing in enumerate(instances):
        colour = palette(number % 10)
        strong_count = sum(p["confidence"] >= min_confidence for p in drawing.planes)
        handles.append(
            Line2D(
                [],
                [],
                color=colour,
                lw=3,
                label=f"{drawing.label}: {strong_count} of {len(drawing.planes)} plane(s)",
            )
        )
        if intrinsics is not None:
            _draw_axes(axis, drawing, intrinsics, colour, min_confidence, faint, width)
        shown = [p for p in drawing.planes if faint or p["confidence"] >= min_confidence]
        if not shown:
            continue
        normals = torch.tensor([p["normal"] for p in shown], dtype=torch.float64)
        origins = torch.tensor([p["point"] for p in shown], dtype=torch.float64)
        distance = signed_distance(
            drawing.points.to(torch.float64)[None], plane_from_normal_point(normals, origins)
        ).abs()  # (K, V)
        for k, (plane, near) in enumerate(zip(shown, (distance <= band).numpy(), strict=True)):
            if not near.any():
                continue
            strong = plane["confidence"] >= min_confidence
            alpha = 0.9 if strong else 0.3
            rows, cols = drawing.rows[near], drawing.cols[near]
            axis.scatter(cols, rows, s=size, color=colour, alpha=alpha, lw=0)
            # Labels of one instance's planes sit at different points along their lines.
            along = np.argsort(rows + cols)[(k + 1) * len(rows) // (len(shown) + 1)]
            axis.annotate(
                f"{plane['confidence']:.2f}",
                (float(cols[along]), float(rows[along])),
                fontsize=max(6.0, 8.0 * width / 640),
                color="black",
                alpha=1.0 if strong else 0.5,
                ha="center",
                va="center",
                bbox={"boxstyle": "round,pad=0.15", "fc": colour, "ec": "none", "alpha": alpha},
            )
    if handles:
        axis.legend(
            handles=handles,
            loc="upper left",
            fontsize=max(6.0, 7.0 * width / 640),
            framealpha=0.8,
            title=f"planes of confidence >= {min_confidence:.2f}"
            + (" (fainter: below)" if faint else ""),
            title_fontsize=max(6.0, 7.0 * width / 640),
        )
    return figure


def _draw_axes(
    axis: Any,
    drawing: InstanceDrawing,
    intrinsics: Tensor,
    colour: Any,
    min_confidence: float,
    faint: bool,
    width: int,
) -> None:
    """The instance's axes as dashed lines over the image (see :func:`draw_frame_planes`)."""
    for entry in drawing.axes:
        strong = entry["confidence"] >= min_confidence
        if not (strong or faint):
            continue
        segment = axis_segment(
            torch.tensor(entry["direction"], dtype=torch.float64),
            torch.tensor(entry["point"], dtype=torch.float64),
            drawing.points.to(torch.float64),
        )
        ends = project(segment, intrinsics.to(torch.float64)).numpy()  # (2, 2) pixels
        alpha = 0.9 if strong else 0.3
        axis.plot(ends[:, 0], ends[:, 1], color=colour, lw=2, ls="--", alpha=alpha)
        axis.annotate(
            f"axis {entry['confidence']:.2f}",
            (float(ends[1, 0]), float(ends[1, 1])),
            fontsize=max(6.0, 8.0 * width / 640),
            color="black",
            alpha=1.0 if strong else 0.5,
            bbox={"boxstyle": "round,pad=0.15", "fc": colour, "ec": "none", "alpha": alpha},
        )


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
    gt_normals: Tensor | None,
    gt_points: Tensor | None,
    title: str,
    max_points: int = 3000,
    predicted_axes: Sequence[dict[str, Any]] = (),
    gt_axis: tuple[Tensor, Tensor] | None = None,
):
    """An object's points with its predicted planes (filled, by confidence) and GT planes
    (dashed outlines), and its predicted and GT rotation axes (solid and dashed lines),
    camera frame, seen from the camera.

    Args:
        points: (N, 3) the object's points, metres.
        predicted: predictions-file plane entries (``normal``, ``point``, ``confidence``).
        gt_normals, gt_points: (K, 3) the GT planes, or None (no ground truth).
        title: figure title.
        max_points: points drawn at most (an even subset).
        predicted_axes: predictions-file axis entries (``direction``, ``point``,
            ``confidence``).
        gt_axis: the GT axis's direction and point ((3,) each), or None.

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
    if gt_normals is None or gt_points is None:
        gt_normals = gt_points = torch.zeros(0, 3)
    for normal, point in zip(gt_normals.double(), gt_points.double(), strict=True):
        patch = _plane_patch(normal, point, cloud)
        axis.plot(*patch.T, color="tab:green", linestyle="--", label="GT")
    for entry in predicted_axes:
        segment = axis_segment(
            torch.tensor(entry["direction"], dtype=torch.float64),
            torch.tensor(entry["point"], dtype=torch.float64),
            cloud,
        )
        axis.plot(
            *segment.T.numpy(),
            color="tab:purple",
            lw=2,
            label=f"predicted axis, conf {entry['confidence']:.2f}",
        )
    if gt_axis is not None:
        segment = axis_segment(gt_axis[0].double(), gt_axis[1].double(), cloud)
        axis.plot(*segment.T.numpy(), color="tab:green", lw=2, ls="--", label="GT axis")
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
    # A figure title above the axes box: an axes title of a 3-D plot runs into its labels.
    figure.suptitle(title, fontsize=9, y=0.985)
    figure.subplots_adjust(left=0.0, right=0.95, bottom=0.03, top=0.93)
    return figure

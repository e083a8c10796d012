"""The typed containers of detections: what every method yields and every metric reads.

:class:`FusedPlanes` holds planes per object (the RANSAC's, the verification's, the
geometric baseline's, a predictions file's), :class:`FusedAxes` rotation axes;
:class:`Detections` adds which instances of which frames they belong to and the ground
truth the batch carries for scoring.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, Self

import torch
from torch import Tensor


class _Slots:
    """Per-object tensors padded to a number of slots (dim 1): the shared operations of
    :class:`FusedPlanes` and :class:`FusedAxes`."""

    def _tensors(self) -> tuple[Tensor, ...]:
        return tuple(getattr(self, field.name) for field in fields(self))  # type: ignore[arg-type]

    @classmethod
    def cat(cls, parts: Sequence[Self]) -> Self:
        """The objects of ``parts`` (at least one) as one batch, padded to the most slots."""
        slots = max(part.mask.shape[1] for part in parts)

        def pad(tensor: Tensor) -> Tensor:
            missing = slots - tensor.shape[1]
            if missing == 0:
                return tensor
            filler = tensor.new_zeros((tensor.shape[0], missing, *tensor.shape[2:]))
            return torch.cat([tensor, filler], dim=1)

        columns = zip(*(part._tensors() for part in parts), strict=True)
        return cls(*(torch.cat([pad(t) for t in column]) for column in columns))

    def real(self, index: int) -> list[tuple[Tensor, Tensor, float]]:
        """Object ``index``'s real slots, in slot order: (3,) vector (normal or direction),
        (3,) point and confidence of each."""
        vectors, points, confidence, mask = self._tensors()
        return [
            (vectors[index, k], points[index, k], float(confidence[index, k]))
            for k in range(mask.shape[1])
            if mask[index, k]
        ]

    def select(self, rows: Tensor) -> Self:
        """The objects at ``rows`` ((B,) bool or indices)."""
        return type(self)(*(t[rows] for t in self._tensors()))

    def to(self, device: torch.device | str) -> Self:
        """The same objects on ``device``."""
        return type(self)(*(t.to(device) for t in self._tensors()))


@dataclass
class FusedPlanes(_Slots):
    """Planes per object, padded to ``max_planes`` and sorted by confidence.

    Attributes:
        normals: (B, K, 3) unit normals.
        points: (B, K, 3) a point on each plane, metres.
        confidence: (B, K) in [0, 1]; 0 where padded.
        mask: (B, K) bool, real planes.
    """

    normals: Tensor
    points: Tensor
    confidence: Tensor
    mask: Tensor


@dataclass
class FusedAxes(_Slots):
    """Rotation axes per object (lines), padded to ``A`` slots (one in symlit's detectors).

    Attributes:
        directions: (B, A, 3) unit directions (the sign means nothing).
        points: (B, A, 3) a point on each axis, metres.
        confidence: (B, A) in [0, 1]; 0 where padded.
        mask: (B, A) bool, real axes.
    """

    directions: Tensor
    points: Tensor
    confidence: Tensor
    mask: Tensor

    @classmethod
    def empty(cls, batch: int, slots: int, device: torch.device | str = "cpu") -> FusedAxes:
        """No axes for ``batch`` objects: zeros, float32."""
        zeros = torch.zeros(batch, slots, 3, device=device)
        return cls(
            zeros,
            zeros.clone(),
            torch.zeros(batch, slots, device=device),
            torch.zeros(batch, slots, dtype=torch.bool, device=device),
        )


#: The ground truth a batch carries for scoring its detections (zero planes and NaN
#: occlusion for frames without annotation).
TARGET_KEYS = (
    "plane_normals",
    "plane_points",
    "plane_mask",
    "occlusion",
    "visible_circumference",
    "points",
    "model_pose",
    "axis",
    "axis_point",
    "has_axis",
)


@dataclass
class Detections:
    """The planes detected on a batch of instances, and which instances they are.

    Attributes:
        frame: B frame ids; instance: B indices into each frame's instances.
        class_id: (B,) int64, 0 where unknown.
        planes: the planes of each instance.
        targets: the batch's :data:`TARGET_KEYS`, for scoring.
        axes: the rotation axes of each instance, where the method looks for them.
    """

    frame: list[str]
    instance: list[int]
    class_id: Tensor
    planes: FusedPlanes
    targets: dict[str, Tensor]
    axes: FusedAxes | None = None

    def select(self, rows: Tensor) -> Detections:
        """The detections of the instances at ``rows`` ((B,) bool)."""
        kept = rows.nonzero()[:, 0].tolist()
        return Detections(
            frame=[self.frame[i] for i in kept],
            instance=[self.instance[i] for i in kept],
            class_id=self.class_id[rows],
            planes=self.planes.select(rows),
            targets={key: value[rows] for key, value in self.targets.items()},
            axes=None if self.axes is None else self.axes.select(rows),
        )

    @classmethod
    def of_batch(
        cls, batch: Mapping[str, Any], planes: FusedPlanes, axes: FusedAxes | None = None
    ) -> Detections:
        """The detections of a collated batch, on the CPU."""
        return cls(
            frame=list(batch["frame"]),
            instance=[int(i) for i in batch["instance"]],
            class_id=batch["class_id"].cpu(),
            planes=planes.to("cpu"),
            targets={key: batch[key].cpu() for key in TARGET_KEYS},
            axes=None if axes is None else axes.to("cpu"),
        )

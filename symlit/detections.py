"""The typed containers of detected planes: what every method yields and every metric reads.

:class:`FusedPlanes` holds planes per object (the RANSAC's, the verification's, the
geometric baseline's, a predictions file's); :class:`Detections` adds which instances of
which frames they belong to and the ground truth the batch carries for scoring.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor


@dataclass
class FusedPlanes:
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

    @classmethod
    def cat(cls, parts: Sequence[FusedPlanes]) -> FusedPlanes:
        """The objects of ``parts`` (at least one) as one batch, padded to the most slots."""
        slots = max(part.mask.shape[1] for part in parts)

        def pad(tensor: Tensor) -> Tensor:
            missing = slots - tensor.shape[1]
            if missing == 0:
                return tensor
            filler = tensor.new_zeros((tensor.shape[0], missing, *tensor.shape[2:]))
            return torch.cat([tensor, filler], dim=1)

        return cls(
            *(
                torch.cat([pad(getattr(part, name)) for part in parts])
                for name in ("normals", "points", "confidence", "mask")
            )
        )

    def select(self, rows: Tensor) -> FusedPlanes:
        """The planes of the objects at ``rows`` ((B,) bool or indices)."""
        return FusedPlanes(
            self.normals[rows], self.points[rows], self.confidence[rows], self.mask[rows]
        )

    def to(self, device: torch.device | str) -> FusedPlanes:
        """The same planes on ``device``."""
        return FusedPlanes(
            *(t.to(device) for t in (self.normals, self.points, self.confidence, self.mask))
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
    """

    frame: list[str]
    instance: list[int]
    class_id: Tensor
    planes: FusedPlanes
    targets: dict[str, Tensor]

    def select(self, rows: Tensor) -> Detections:
        """The detections of the instances at ``rows`` ((B,) bool)."""
        kept = rows.nonzero()[:, 0].tolist()
        return Detections(
            frame=[self.frame[i] for i in kept],
            instance=[self.instance[i] for i in kept],
            class_id=self.class_id[rows],
            planes=self.planes.select(rows),
            targets={key: value[rows] for key, value in self.targets.items()},
        )

    @classmethod
    def of_batch(cls, batch: Mapping[str, Any], planes: FusedPlanes) -> Detections:
        """The detections of a collated batch, on the CPU."""
        return cls(
            frame=list(batch["frame"]),
            instance=[int(i) for i in batch["instance"]],
            class_id=batch["class_id"].cpu(),
            planes=planes.to("cpu"),
            targets={key: batch[key].cpu() for key in TARGET_KEYS},
        )

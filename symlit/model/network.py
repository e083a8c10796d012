"""The DenseFusion-style network of DESIGN.md section 2.

Per point: a colour embedding gathered from the CNN and a PointNet geometry feature are
fused densely, a global (average- or max-pooled) feature is appended, and two point-wise heads
predict the on-plane logit and a plane normal. Heads are per class (the sample's class is
selected), as in the paper, or shared with ``per_class_heads=False``.

Beyond the paper (``plane_proposals > 0``): the global feature also regresses a few whole
planes, and every point's signed distance to each of them is computed exactly and fed to
both heads. Whether a point lies within 2 mm of a plane is then a threshold on an input
instead of a bilinear function of the point and the global feature that the point-wise
MLP has to learn.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from symlit.geometry import knn_indices, principal_frame
from symlit.model.cnn import PSPEmbedding


def _mlp(widths: Sequence[int], last_activation: bool = True) -> nn.Sequential:
    """Point-wise (1x1 Conv1d) layers with ReLU between them."""
    layers: list[nn.Module] = []
    for index, (a, b) in enumerate(pairwise(widths)):
        layers.append(nn.Conv1d(a, b, 1))
        if last_activation or index < len(widths) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def local_shape_features(points: Tensor, neighbours: int) -> Tensor:
    """Shape of each point's neighbourhood: its k nearest neighbours' mean offset and
    covariance (normalised by its trace), which encode the local surface orientation and
    curvature without any learned weights.

    Args:
        points: (B, N, 3) centred points, metres.
        neighbours: k.

    Returns:
        (B, 9, N): mean offset (3, in units of the neighbourhood's spread) and the 6 unique
        entries of the normalised covariance.
    """
    index = knn_indices(points, neighbours)
    batch = torch.arange(points.shape[0], device=points.device)[:, None, None]
    offsets = points[batch, index] - points[:, :, None]  # (B, N, k, 3)
    mean = offsets.mean(dim=2)
    centred = offsets - mean[:, :, None]
    covariance = centred.transpose(-1, -2) @ centred / neighbours  # (B, N, 3, 3)
    spread = covariance.diagonal(dim1=-2, dim2=-1).sum(-1).clamp_min(1e-12)  # (B, N)
    rows, cols = torch.triu_indices(3, 3)
    normalised = covariance[..., rows, cols] / spread[..., None]
    features = torch.cat([mean / spread.sqrt()[..., None], normalised], dim=-1)
    return features.transpose(1, 2)


class SymmetryNet(nn.Module):
    """Point-wise on-plane confidence and plane normal from an RGB-D object crop.

    Args:
        num_classes: classes the per-class heads cover (ids 1..num_classes).
        cnn: the colour branch (its ``embedding_dim`` sets the colour feature size).
        point_widths: PointNet widths ``[w1, w2, w3, w_global]``: two fused levels
            (geometry and colour at w1 and w2 each), then w3 and the global feature size.
        head_widths: hidden widths of both heads.
        per_class_heads: one head per class (the paper's) or one shared head.
        class_embedding: size of a learned class embedding appended to the global feature
            (0 for none).
        neighbours: k of the local shape features added to the geometry input (0 for
            plain PointNet; see :func:`local_shape_features`).
        use_color: feed the colour embedding (False: geometry only, for ablations).
        principal_axes: express the points in their principal frame
            (:func:`principal_frame`) and predict normals there, so the network need not
            learn every orientation of an object; normals are rotated back.
        length_unit: metres per unit of the network's coordinate inputs (and of the
            proposal distances): inputs of order one train faster than metres.
        plane_proposals: planes regressed from the global feature (0 for none); see the
            module docstring.
        global_pool: ``"mean"`` (DenseFusion's average pooling) or ``"max"`` (PointNet's).
    """

    def __init__(
        self,
        num_classes: int,
        cnn: PSPEmbedding,
        point_widths: Sequence[int] = (64, 128, 512, 1024),
        head_widths: Sequence[int] = (640, 256, 128),
        per_class_heads: bool = True,
        class_embedding: int = 0,
        neighbours: int = 0,
        use_color: bool = True,
        principal_axes: bool = False,
        length_unit: float = 1.0,
        plane_proposals: int = 0,
        global_pool: str = "mean",
    ) -> None:
        super().__init__()
        if len(point_widths) != 4:
            raise ValueError(f"point_widths needs 4 values, got {list(point_widths)}")
        self.num_classes = num_classes
        self.cnn = cnn
        self.use_color = use_color
        self.neighbours = neighbours
        self.principal_axes = principal_axes
        self.length_unit = length_unit
        if global_pool not in ("mean", "max"):
            raise ValueError(f"global_pool must be 'mean' or 'max', got {global_pool!r}")
        self.global_pool = global_pool
        w1, w2, w3, w_global = point_widths
        geometry_in = 3 + (9 if neighbours > 0 else 0)
        color_in = cnn.embedding_dim
        self.geometry1 = _mlp([geometry_in, w1])
        self.geometry2 = _mlp([w1, w2])
        self.color1 = _mlp([color_in, w1])
        self.color2 = _mlp([w1, w2])
        self.global_mlp = _mlp([2 * w2, w3, w_global])
        self.class_embedding = (
            nn.Embedding(num_classes + 1, class_embedding) if class_embedding > 0 else None
        )
        self.plane_proposals = plane_proposals
        self.proposal_head = (
            nn.Sequential(
                _mlp([w_global + class_embedding, head_widths[0]]),
                nn.Conv1d(head_widths[0], 4 * plane_proposals, 1),
            )
            if plane_proposals > 0
            else None
        )
        # Per proposal: the point's signed distance and the plane's normal.
        fused = 2 * w1 + 2 * w2 + w_global + class_embedding + 4 * plane_proposals
        outputs = num_classes if per_class_heads else 1
        self.per_class_heads = per_class_heads
        self.onplane_head = nn.Sequential(
            _mlp([fused, *head_widths]), nn.Conv1d(head_widths[-1], outputs, 1)
        )
        self.normal_head = nn.Sequential(
            _mlp([fused, *head_widths]), nn.Conv1d(head_widths[-1], 3 * outputs, 1)
        )

    def forward(self, points: Tensor, rgb: Tensor, choose: Tensor, class_id: Tensor):
        """
        Args:
            points: (B, N, 3) camera-frame points, metres.
            rgb: (B, 3, H, W) normalised crops.
            choose: (B, N) pixel index of each point in the flattened crop.
            class_id: (B,) 1-based classes.

        Returns:
            dict with ``onplane_logits`` (B, N) and ``normals`` (B, N, 3) unit vectors; with
            plane proposals also ``proposal_normals`` (B, P, 3) unit vectors and
            ``proposal_points`` (B, P, 3) a point on each plane, metres (camera frame).
        """
        if int(class_id.max()) > self.num_classes or int(class_id.min()) < 1:
            raise ValueError(
                f"class ids {class_id.tolist()} outside the model's 1..{self.num_classes}; "
                "set model.num_classes to the dataset's class count"
            )
        batch, num_points, _ = points.shape
        # On-plane-ness and normals do not depend on where the object is: centre the cloud.
        centroid = points.mean(dim=1, keepdim=True)
        centred = points - centroid
        frame = principal_frame(centred) if self.principal_axes else None
        if frame is not None:
            centred = centred @ frame
        geometry = (centred / self.length_unit).transpose(1, 2)
        if self.neighbours > 0:
            local = local_shape_features(centred, self.neighbours)
            geometry = torch.cat([geometry, local], dim=1)
        color = self.cnn(rgb, choose)
        if not self.use_color:
            color = torch.zeros_like(color)
        g1, c1 = self.geometry1(geometry), self.color1(color)
        g2, c2 = self.geometry2(g1), self.color2(c1)
        level2 = torch.cat([g2, c2], dim=1)
        global_feature = self.global_mlp(level2)
        if self.global_pool == "max":
            global_feature = global_feature.amax(dim=2, keepdim=True)
        else:
            global_feature = global_feature.mean(dim=2, keepdim=True)
        if self.class_embedding is not None:
            global_feature = torch.cat(
                [global_feature, self.class_embedding(class_id)[:, :, None]], dim=1
            )
        parts = [g1, c1, level2, global_feature.expand(-1, -1, num_points)]
        outputs: dict[str, Tensor] = {}
        if self.proposal_head is not None:
            raw = self.proposal_head(global_feature).view(batch, self.plane_proposals, 4)
            proposal_normals = F.normalize(raw[..., :3], dim=-1)  # (B, P, 3), network frame
            proposal_offsets = raw[..., 3] * self.length_unit  # (B, P), metres from centroid
            signed_distances = (
                centred @ proposal_normals.transpose(1, 2) - proposal_offsets[:, None]
            )  # (B, N, P), metres
            parts.append(signed_distances.transpose(1, 2) / self.length_unit)
            parts.append(proposal_normals.reshape(batch, -1, 1).expand(-1, -1, num_points))
            if frame is not None:
                proposal_normals = proposal_normals @ frame.transpose(1, 2)
            outputs["proposal_normals"] = proposal_normals
            outputs["proposal_points"] = centroid + proposal_offsets[..., None] * proposal_normals
        fused = torch.cat(parts, dim=1)
        logits = self.onplane_head(fused)  # (B, C, N)
        normals = self.normal_head(fused).view(batch, -1, 3, num_points)
        if self.per_class_heads:
            select = (class_id - 1).view(batch, 1, 1)
            logits = logits.gather(1, select.expand(-1, 1, num_points))
            normals = normals.gather(1, select[..., None].expand(-1, 1, 3, num_points))
        normals = normals[:, 0].transpose(1, 2)  # (B, N, 3)
        if frame is not None:
            normals = normals @ frame.transpose(1, 2)
        outputs["onplane_logits"] = logits[:, 0]
        outputs["normals"] = F.normalize(normals, dim=-1)
        return outputs

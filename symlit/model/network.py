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

With ``axes``, a third head predicts per point whether its object has a rotation axis
(a logit), the axis direction and the offset from the point to its foot on the axis
(:func:`symlit.axis_fusion.fuse_axes` fuses them).

Point features are laid out (B, N, C) and the shared per-point layers are ``nn.Linear``
(DenseFusion's 1x1 convolutions, computed faster on a CPU); the heads apply the per-sample
part of their input (global feature, class embedding, proposal normals) once per sample
(:class:`PointHead`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import pairwise

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from symlit.geometry import knn_indices, principal_frame
from symlit.model.cnn import PSPEmbedding

#: Per point and class, the axis head's outputs: a logit, a direction, a foot offset.
AXIS_OUTPUTS = 7


def _full_precision(tensor: Tensor) -> torch.autocast:
    """A region where autocast (mixed-precision training) is off, on ``tensor``'s device."""
    return torch.autocast(tensor.device.type, enabled=False)


class PointBatchNorm(nn.BatchNorm1d):
    """Batch normalisation of (B, N, C) point features over all B x N points."""

    def forward(self, features: Tensor) -> Tensor:
        return super().forward(features.reshape(-1, features.shape[-1])).view_as(features)


def _mlp(
    widths: Sequence[int], last_activation: bool = True, batch_norm: bool = False
) -> nn.Sequential:
    """Shared per-point layers on (..., C) features (Linear layers, the same as 1x1
    convolutions and faster on a CPU) with ReLU between them, and batch normalisation
    before each ReLU when ``batch_norm``.

    The ReLUs are not in place: on the views :class:`PointBatchNorm` returns, an in-place
    ReLU makes autograd copy the whole feature map twice in the backward pass."""
    layers: list[nn.Module] = []
    for index, (a, b) in enumerate(pairwise(widths)):
        activated = last_activation or index < len(widths) - 2
        layers.append(nn.Linear(a, b, bias=not (batch_norm and activated)))
        if activated:
            if batch_norm:
                layers.append(PointBatchNorm(b))
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class PointHead(nn.Module):
    """A per-point MLP on each point's features joined with its sample's (global) features.

    The same function as an MLP on the concatenation broadcast to every point, but the
    sample part of the first layer is computed once per sample instead of once per point
    (about half of the heads' operations: the global feature is the widest input).

    Args:
        point_dim: per-point input channels.
        sample_dim: per-sample input channels.
        widths: hidden widths.
        out_dim: output channels.
        batch_norm: batch normalisation before each ReLU.
    """

    def __init__(
        self,
        point_dim: int,
        sample_dim: int,
        widths: Sequence[int],
        out_dim: int,
        batch_norm: bool = False,
    ) -> None:
        super().__init__()
        self.point_input = nn.Linear(point_dim, widths[0], bias=not batch_norm)
        self.sample_input = nn.Linear(sample_dim, widths[0], bias=False)
        # Initialised as one layer on the concatenation (PyTorch's default bounds).
        bound = 1 / math.sqrt(point_dim + sample_dim)
        for parameter in (*self.point_input.parameters(), self.sample_input.weight):
            nn.init.uniform_(parameter, -bound, bound)
        self.input_norm = PointBatchNorm(widths[0]) if batch_norm else None
        self.layers = nn.Sequential(
            _mlp(widths, batch_norm=batch_norm), nn.Linear(widths[-1], out_dim)
        )

    def forward(self, point_features: Tensor, sample_features: Tensor) -> Tensor:
        """(B, N, point_dim) and (B, sample_dim) -> (B, N, out_dim)."""
        hidden = self.point_input(point_features) + self.sample_input(sample_features)[:, None]
        return self.finish(hidden)

    def finish(self, hidden: Tensor) -> Tensor:
        """The layers after the input layer: (B, N, widths[0]) -> (B, N, out_dim)."""
        if self.input_norm is not None:
            hidden = self.input_norm(hidden)
        return self.layers(F.relu(hidden))


def joint_point_heads(
    heads: Sequence[PointHead], point_features: Tensor, sample_features: Tensor
) -> list[Tensor]:
    """Several :class:`PointHead` s on the same inputs, their input layers as one.

    The same function as calling each head, but the widest matrix products (every point's
    features times each head's input weights, and the backward ones) run once on the
    stacked weights instead of once per head, and the input gradient is not summed over
    heads afterwards.

    Args:
        heads: heads of the same ``point_dim`` and ``sample_dim``.
        point_features: (B, N, point_dim).
        sample_features: (B, sample_dim).

    Returns:
        each head's (B, N, out_dim).
    """
    point_weight = torch.cat([head.point_input.weight for head in heads])
    biases = [head.point_input.bias for head in heads]
    point_bias = None if any(b is None for b in biases) else torch.cat(biases)
    sample_weight = torch.cat([head.sample_input.weight for head in heads])
    hidden = (
        F.linear(point_features, point_weight, point_bias)
        + F.linear(sample_features, sample_weight)[:, None]
    )
    widths = [head.point_input.out_features for head in heads]
    # Contiguous parts: batch norm is several times slower on strided features.
    parts = hidden.split(widths, dim=-1)
    return [head.finish(part.contiguous()) for head, part in zip(heads, parts, strict=True)]


def local_shape_features(points: Tensor, neighbours: int) -> Tensor:
    """Shape of each point's neighbourhood: its k nearest neighbours' mean offset and
    covariance (normalised by its trace), which encode the local surface orientation and
    curvature without any learned weights.

    Args:
        points: (B, N, 3) centred points, metres.
        neighbours: k.

    Returns:
        (B, N, 9): mean offset (3, in units of the neighbourhood's spread) and the 6 unique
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
    return torch.cat([mean / spread.sqrt()[..., None], normalised], dim=-1)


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
        batch_norm: batch normalisation in the point-wise layers (PointNet's; DenseFusion
            has none). The proposal head, one vector per sample, stays without.
        axes: add the rotation-axis head (symlit's; off: exactly the network without it).
    """

    def __init__(
        self,
        num_classes: int,
        cnn: PSPEmbedding,
        point_widths: Sequence[int],
        head_widths: Sequence[int],
        per_class_heads: bool,
        class_embedding: int,
        neighbours: int,
        use_color: bool,
        principal_axes: bool,
        length_unit: float,
        plane_proposals: int,
        global_pool: str,
        batch_norm: bool,
        axes: bool,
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
        self.geometry1 = _mlp([geometry_in, w1], batch_norm=batch_norm)
        self.geometry2 = _mlp([w1, w2], batch_norm=batch_norm)
        self.color1 = _mlp([color_in, w1], batch_norm=batch_norm)
        self.color2 = _mlp([w1, w2], batch_norm=batch_norm)
        self.global_mlp = _mlp([2 * w2, w3, w_global], batch_norm=batch_norm)
        self.class_embedding = (
            nn.Embedding(num_classes + 1, class_embedding) if class_embedding > 0 else None
        )
        self.plane_proposals = plane_proposals
        self.proposal_head = (
            nn.Sequential(
                _mlp([w_global + class_embedding, head_widths[0]]),
                nn.Linear(head_widths[0], 4 * plane_proposals),
            )
            if plane_proposals > 0
            else None
        )
        # Per point: both fused levels and the signed distance to each proposal; per
        # sample: the global feature (and class embedding) and the proposals' normals.
        point_dim = 2 * w1 + 2 * w2 + plane_proposals
        sample_dim = w_global + class_embedding + 3 * plane_proposals
        outputs = num_classes if per_class_heads else 1
        self.per_class_heads = per_class_heads
        self.onplane_head = PointHead(point_dim, sample_dim, head_widths, outputs, batch_norm)
        self.normal_head = PointHead(point_dim, sample_dim, head_widths, 3 * outputs, batch_norm)
        # Created last: without axes, the same parameters from the same random draws.
        self.axis_head = (
            PointHead(point_dim, sample_dim, head_widths, AXIS_OUTPUTS * outputs, batch_norm)
            if axes
            else None
        )

    @property
    def needs_class_ids(self) -> bool:
        """Whether the outputs depend on the class (per-class heads or a class embedding)."""
        return self.per_class_heads or self.class_embedding is not None

    def forward(self, points: Tensor, rgb: Tensor, choose: Tensor, class_id: Tensor):
        """
        Args:
            points: (B, N, 3) camera-frame points, metres.
            rgb: (B, 3, H, W) normalised crops.
            choose: (B, N) pixel index of each point in the flattened crop.
            class_id: (B,) 1-based classes (any value where not :attr:`needs_class_ids`).

        Returns:
            dict with ``onplane_logits`` (B, N) and ``normals`` (B, N, 3) unit vectors; with
            plane proposals also ``proposal_normals`` (B, P, 3) unit vectors and
            ``proposal_points`` (B, P, 3) a point on each plane, metres (camera frame); with
            axes also ``axis_logits`` (B, N), ``axis_directions`` (B, N, 3) unit vectors and
            ``axis_feet`` (B, N, 3), each point's offset to its foot on the axis, metres. All
            float32, also under autocast.
        """
        if self.needs_class_ids and (
            int(class_id.max()) > self.num_classes or int(class_id.min()) < 1
        ):
            raise ValueError(
                f"class ids {class_id.tolist()} outside the model's 1..{self.num_classes}; "
                "set model.num_classes to the dataset's class count"
            )
        batch, num_points, _ = points.shape
        # Geometry stays in float32 under mixed precision (bf16 keeps 3 significant digits:
        # a tenth of a millimetre at 5 cm); only the learned layers run in lower precision.
        with _full_precision(points):
            points = points.float()
            # On-plane-ness and normals do not depend on where the object is: centre the cloud.
            centroid = points.mean(dim=1, keepdim=True)
            centred = points - centroid
            frame = principal_frame(centred) if self.principal_axes else None
            if frame is not None:
                centred = centred @ frame
            geometry = centred / self.length_unit  # (B, N, 3); features are (B, N, C) below
            if self.neighbours > 0:
                local = local_shape_features(centred, self.neighbours)
                geometry = torch.cat([geometry, local], dim=-1)
        color = self.cnn(rgb, choose).transpose(1, 2)
        if not self.use_color:
            color = torch.zeros_like(color)
        g1, c1 = self.geometry1(geometry), self.color1(color)
        g2, c2 = self.geometry2(g1), self.color2(c1)
        level2 = torch.cat([g2, c2], dim=-1)
        global_feature = self.global_mlp(level2)
        if self.global_pool == "max":
            # max, not amax: its backward routes each gradient to the arg-max point
            # instead of building a mask of ties over all points.
            global_feature = global_feature.max(dim=1).values
        else:
            global_feature = global_feature.mean(dim=1)
        if self.class_embedding is not None:
            global_feature = torch.cat([global_feature, self.class_embedding(class_id)], dim=-1)
        point_parts, sample_parts = [g1, c1, level2], [global_feature]
        outputs: dict[str, Tensor] = {}
        if self.proposal_head is not None:
            raw = self.proposal_head(global_feature).view(batch, self.plane_proposals, 4)
            with _full_precision(raw):
                raw = raw.float()
                proposal_normals = F.normalize(raw[..., :3], dim=-1)  # (B, P, 3), network frame
                proposal_offsets = raw[..., 3] * self.length_unit  # (B, P), metres from centroid
                signed_distances = (
                    centred @ proposal_normals.transpose(1, 2) - proposal_offsets[:, None]
                )  # (B, N, P), metres
                point_parts.append(signed_distances / self.length_unit)
                sample_parts.append(proposal_normals.reshape(batch, -1))
                if frame is not None:
                    proposal_normals = proposal_normals @ frame.transpose(1, 2)
                outputs["proposal_normals"] = proposal_normals
                outputs["proposal_points"] = (
                    centroid + proposal_offsets[..., None] * proposal_normals
                )
        point_features = torch.cat(point_parts, dim=-1)
        sample_features = torch.cat(sample_parts, dim=-1)
        heads = [self.onplane_head, self.normal_head]
        if self.axis_head is not None:
            heads.append(self.axis_head)
        logits, normals, *axis = joint_point_heads(heads, point_features, sample_features)
        normals = self._select_class(normals.view(batch, num_points, -1, 3), class_id)
        logits = self._select_class(logits[..., None], class_id)
        with _full_precision(normals):
            normals = normals.float()  # (B, N, 3)
            if frame is not None:
                normals = normals @ frame.transpose(1, 2)
            outputs["onplane_logits"] = logits[..., 0].float()
            outputs["normals"] = F.normalize(normals, dim=-1)
        if axis:
            axis = self._select_class(axis[0].view(batch, num_points, -1, AXIS_OUTPUTS), class_id)
            with _full_precision(axis):
                axis = axis.float()
                directions, feet = axis[..., 1:4], axis[..., 4:7] * self.length_unit
                if frame is not None:
                    directions = directions @ frame.transpose(1, 2)
                    feet = feet @ frame.transpose(1, 2)
                outputs["axis_logits"] = axis[..., 0]
                outputs["axis_directions"] = F.normalize(directions, dim=-1)
                outputs["axis_feet"] = feet
        return outputs

    def _select_class(self, per_class: Tensor, class_id: Tensor) -> Tensor:
        """(B, N, C, K) outputs of every class's head -> (B, N, K) of each sample's class
        (the one head's with shared heads)."""
        if not self.per_class_heads:
            return per_class[:, :, 0]
        batch, num_points, _, size = per_class.shape
        select = (class_id - 1).view(batch, 1, 1, 1).expand(-1, num_points, 1, size)
        return per_class.gather(2, select)[:, :, 0]

"""Training targets and losses of DESIGN.md section 3.

- A point is on-plane if it lies within ``eps1`` of any GT plane of its instance;
  ``L_op`` is the binary cross-entropy of the on-plane confidence against that label,
  with the rare positives weighted.
- ``L_nv`` (stage two): for points within ``eps2`` of a plane and predicted on-plane
  (``P > P_th``), the L1 distance between the predicted normal and that plane's normal
  (the nearest plane when several), compared with whichever sign is closer.
- ``L = L_op + lambda * L_nv``.
- symlit's auxiliary ``L_sl`` (both stages): the fusion's step 1 as a loss, no slab
  parallel to a GT plane holding more on-plane confidence than the plane, see
  :func:`slab_loss`.
- symlit's auxiliary ``L_pl`` (networks with plane proposals, both stages): a set loss
  between the regressed planes and the GT planes, see :func:`plane_set_loss`.
- symlit's ``L_ax`` (networks with the axis head, both stages): whether the object has a
  rotation axis, and where, see :func:`axis_loss`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from symlit.geometry import plane_from_normal_point, sign_invariant_l1, signed_distance


def plane_distances(
    points: Tensor, plane_normals: Tensor, plane_points: Tensor, plane_mask: Tensor
) -> Tensor:
    """Unsigned distance of every point to every GT plane; ``inf`` for padded planes.

    Args:
        points: (B, N, 3) metres.
        plane_normals: (B, K, 3) unit normals.
        plane_points: (B, K, 3) a point on each plane, metres.
        plane_mask: (B, K) bool, real planes.

    Returns:
        (B, N, K) distances, metres.
    """
    offsets = points[:, :, None, :] - plane_points[:, None, :, :]  # (B, N, K, 3)
    distance = (offsets * plane_normals[:, None, :, :]).sum(dim=-1).abs()
    return torch.where(plane_mask[:, None, :], distance, torch.full_like(distance, torch.inf))


def onplane_targets(distances: Tensor, eps: float) -> tuple[Tensor, Tensor]:
    """On-plane labels and the nearest plane of each point.

    Args:
        distances: (B, N, K) from :func:`plane_distances`.
        eps: on-plane threshold, metres.

    Returns:
        labels (B, N) bool (within ``eps`` of some plane) and nearest (B, N) int64 plane
        index (meaningful where a label is True).
    """
    if distances.shape[-1] == 0:
        shape, device = distances.shape[:-1], distances.device
        return (
            torch.zeros(shape, dtype=torch.bool, device=device),
            torch.zeros(shape, dtype=torch.long, device=device),
        )
    nearest_distance, nearest = distances.min(dim=-1)
    return nearest_distance < eps, nearest


def onplane_loss(
    logits: Tensor, labels: Tensor, pos_weight: float | None, focal_gamma: float
) -> Tensor:
    """Binary cross-entropy of on-plane logits (mean over points), optionally focal.

    Args:
        logits: (B, N) on-plane logits.
        labels: (B, N) bool.
        pos_weight: weight of positive points; None balances the batch (negatives /
            positives, at least 1).
        focal_gamma: each point's term is scaled by ``(1 - p_t) ** focal_gamma``, ``p_t``
            its probability of its own label (Lin et al.'s focal loss): the points it gets
            confidently wrong (a box's face with high ``P``) weigh more than those it gets
            right. 0: the plain cross-entropy.
    """
    target = labels.to(logits.dtype)
    if pos_weight is None:
        positives = target.sum()
        pos_weight = float(((target.numel() - positives) / positives.clamp_min(1)).clamp_min(1))
    weight = torch.tensor(pos_weight, dtype=logits.dtype, device=logits.device)
    terms = F.binary_cross_entropy_with_logits(logits, target, pos_weight=weight, reduction="none")
    if focal_gamma > 0:
        probability = torch.sigmoid(logits)
        terms = terms * (1 - torch.where(labels, probability, 1 - probability)).pow(focal_gamma)
    return terms.mean()


def normal_loss(
    normals: Tensor,
    confidence: Tensor,
    distances: Tensor,
    plane_normals: Tensor,
    eps: float,
    confidence_threshold: float,
) -> tuple[Tensor, Tensor]:
    """Gated, sign-invariant L1 loss of predicted normals against the nearest GT plane.

    Args:
        normals: (B, N, 3) predicted unit normals.
        confidence: (B, N) on-plane probabilities ``P(p)`` (not differentiated through).
        distances: (B, N, K) point-plane distances.
        plane_normals: (B, K, 3) GT normals.
        eps: looser on-plane threshold eps2, metres.
        confidence_threshold: P_th.

    Returns:
        the loss (mean over gated points, 0 when none) and the gate (B, N) bool.
    """
    near, nearest = onplane_targets(distances, eps)
    gate = near & (confidence.detach() > confidence_threshold)
    if not gate.any():
        return normals.sum() * 0.0, gate
    target = torch.gather(plane_normals, 1, nearest[..., None].expand(-1, -1, 3))
    return sign_invariant_l1(normals[gate], target[gate]).mean(), gate


def slab_loss(
    confidence: Tensor,
    normals: Tensor,
    points: Tensor,
    plane_normals: Tensor,
    plane_points: Tensor,
    plane_mask: Tensor,
    bandwidth: float,
    separation: float,
    vote_distance: float,
) -> Tensor:
    """symlit's ``L_sl``: the fusion's step 1 as a loss, so that no slab parallel to a GT
    plane draws more on-plane confidence than the plane itself.

    Step 1 keeps the proposal whose plane holds the most confident points that vote for
    its normal. Each slice of the object parallel to a GT plane is such a proposal; a box's
    face parallel to its mirror plane holds many points, so a little confidence spread
    over it outvotes the plane. For GT plane ``k`` and offset ``t`` along its normal the
    support is ``S_k(t) = sum_p P(p) w_pk exp(-((s_pk - t) / bandwidth)^2 / 2)``, ``s_pk``
    the point's signed distance to the plane and ``w_pk = exp(-(l1_pk / vote_distance)^2)``
    the agreement of its predicted normal (not differentiated) with the plane's, ``l1_pk``
    their sign-free L1 distance. The loss of a plane is
    ``softplus(log(1 + max_{|t| > separation} S_k(t)) - log(1 + S_k(0)))`` over offsets
    ``t`` at most a ``bandwidth`` apart from one end of the cloud to the other; planes with
    no offset that far inside the cloud add nothing.

    Args:
        confidence: (B, N) on-plane probabilities ``P(p)``.
        normals: (B, N, 3) predicted unit normals.
        points: (B, N, 3) metres.
        plane_normals: (B, K, 3) GT unit normals; plane_points: (B, K, 3) metres.
        plane_mask: (B, K) bool, real GT planes.
        bandwidth: metres, the width of a slab (about the fusion's inlier distance).
        separation: metres, offsets farther than this from the plane are wrong planes.
        vote_distance: sign-free L1 scale of the normals' agreement.

    Returns:
        () mean over the planes that have a wrong offset inside their cloud (0 when none).
    """
    planes = plane_from_normal_point(plane_normals, plane_points)  # (B, K, 4)
    signed = signed_distance(points[:, None], planes).transpose(1, 2)  # (B, N, K)
    low, high = signed.min(dim=1).values, signed.max(dim=1).values  # (B, K)
    extent = (high - low).masked_fill(~plane_mask, 0.0)
    count = int((extent.max() / bandwidth).ceil().item()) + 2  # offsets at most a bandwidth apart
    steps = torch.linspace(0.0, 1.0, count, dtype=signed.dtype, device=signed.device)
    offsets = low[..., None] + extent[..., None] * steps  # (B, K, T), from end to end
    agreement = sign_invariant_l1(normals.detach()[:, :, None], plane_normals[:, None])  # (B, N, K)
    weights = confidence[..., None] * torch.exp(-((agreement / vote_distance) ** 2))  # (B, N, K)
    kernel = torch.exp(-0.5 * ((signed[..., None] - offsets[:, None]) / bandwidth) ** 2)
    support = (weights[..., None] * kernel).sum(dim=1)  # (B, K, T)
    at_plane = (weights * torch.exp(-0.5 * (signed / bandwidth) ** 2)).sum(dim=1)  # (B, K)
    wrong = offsets.abs() > separation
    rival = torch.where(wrong, support, torch.zeros_like(support)).max(dim=-1).values
    valid = plane_mask & wrong.any(dim=-1)
    if not valid.any():
        return confidence.sum() * 0.0
    terms = F.softplus(torch.log1p(rival) - torch.log1p(at_plane))
    return terms[valid].mean()


def plane_pair_errors(
    proposal_normals: Tensor,
    proposal_points: Tensor,
    plane_normals: Tensor,
    plane_points: Tensor,
    reference: Tensor,
) -> tuple[Tensor, Tensor]:
    """Normal and offset errors of every proposal against every GT plane, up to sign.

    The GT normal is taken with the sign that agrees with the proposal's (and its offset
    with it); offsets are the signed distances of ``reference`` to each plane.

    Args:
        proposal_normals: (B, P, 3) unit normals.
        proposal_points: (B, P, 3) a point on each proposal, metres.
        plane_normals: (B, K, 3) GT unit normals.
        plane_points: (B, K, 3) a point on each GT plane, metres.
        reference: (B, 3) where offsets are compared, metres.

    Returns:
        (B, P, K) L1 distances of the normals and (B, P, K) offset differences, metres.
    """
    reference = reference[:, None, None]  # (B, 1, 1, 3): one point per plane
    proposal_planes = plane_from_normal_point(proposal_normals, proposal_points)  # (B, P, 4)
    gt_planes = plane_from_normal_point(plane_normals, plane_points)  # (B, K, 4)
    proposal_offsets = signed_distance(reference, proposal_planes)[..., 0]  # (B, P)
    plane_offsets = signed_distance(reference, gt_planes)[..., 0]  # (B, K)
    cosine = proposal_normals @ plane_normals.transpose(1, 2)  # (B, P, K)
    sign = torch.where(cosine < 0, -1.0, 1.0).to(cosine.dtype)
    normal_error = (
        (proposal_normals[:, :, None] - sign[..., None] * plane_normals[:, None]).abs().sum(-1)
    )
    offset_error = (proposal_offsets[:, :, None] - sign * plane_offsets[:, None]).abs()
    return normal_error, offset_error


def plane_set_loss(
    proposal_normals: Tensor,
    proposal_points: Tensor,
    plane_normals: Tensor,
    plane_points: Tensor,
    plane_mask: Tensor,
    reference: Tensor,
    offset_scale: float,
) -> Tensor:
    """Set loss between regressed planes and GT planes, up to each normal's sign.

    The error of a proposal against a GT plane is :func:`plane_pair_errors`' normal error
    plus its offset error in units of ``offset_scale``. Every GT plane is pulled to its
    closest proposal (so all are covered) and every proposal to its closest GT plane (so
    none drifts off); samples without GT planes add nothing.

    Args:
        proposal_normals, proposal_points, plane_normals, plane_points, reference: as for
            :func:`plane_pair_errors` (``reference``: the cloud's centroid).
        plane_mask: (B, K) bool, real GT planes.
        offset_scale: metres of offset error that cost as much as an L1 normal error of 1.

    Returns:
        () mean of the covering and the accuracy terms.
    """
    has_planes = plane_mask.any(dim=1)
    if not has_planes.any():
        return proposal_normals.sum() * 0.0
    normal_error, offset_error = plane_pair_errors(
        proposal_normals, proposal_points, plane_normals, plane_points, reference
    )
    error = normal_error + offset_error / offset_scale
    error = torch.where(plane_mask[:, None], error, torch.full_like(error, torch.inf))
    covering = error.min(dim=1).values[plane_mask].mean()
    accuracy = error.min(dim=2).values[has_planes].mean()
    return 0.5 * (covering + accuracy)


def axis_feet(points: Tensor, axis_directions: Tensor, axis_points: Tensor) -> Tensor:
    """Each point's offset to its perpendicular foot on its object's axis.

    Args:
        points: (B, N, 3) metres.
        axis_directions: (B, 3) unit; axis_points: (B, 3) a point on each axis, metres.

    Returns:
        (B, N, 3) ``c + ((p - c) . d) d - p``, metres.
    """
    offsets = points - axis_points[:, None]
    along = (offsets * axis_directions[:, None]).sum(-1, keepdim=True)
    return along * axis_directions[:, None] - offsets


def axis_loss(
    logits: Tensor,
    directions: Tensor,
    feet: Tensor,
    points: Tensor,
    axis_directions: Tensor,
    axis_points: Tensor,
    has_axis: Tensor,
    offset_scale: float,
) -> dict[str, Tensor]:
    """``L_ax``: the point-wise axis predictions against the object's GT axis.

    Every point of an object with an axis is a positive of the binary cross-entropy of
    ``logits``; on those objects, the sign-free L1 error of the predicted directions and
    the distance between the predicted and the true foot offsets in units of
    ``offset_scale`` are added (means over points).

    Args:
        logits: (B, N) axis logits; directions: (B, N, 3) unit; feet: (B, N, 3) metres.
        points: (B, N, 3) metres.
        axis_directions, axis_points: (B, 3) GT axes (zeros without one).
        has_axis: (B,) bool.
        offset_scale: metres of foot error that cost as much as an L1 direction error of 1.

    Returns:
        ``loss`` () the sum of ``presence``, ``direction`` and ``foot`` ().
    """
    target = has_axis[:, None].expand_as(logits).to(logits.dtype)
    presence = F.binary_cross_entropy_with_logits(logits, target)
    if has_axis.any():
        direction = sign_invariant_l1(directions[has_axis], axis_directions[has_axis, None])
        true_feet = axis_feet(points[has_axis], axis_directions[has_axis], axis_points[has_axis])
        foot = (feet[has_axis] - true_feet).norm(dim=-1) / offset_scale
        direction, foot = direction.mean(), foot.mean()
    else:
        direction = foot = (directions.sum() + feet.sum()) * 0.0
    return {
        "loss": presence + direction + foot,
        "presence": presence,
        "direction": direction,
        "foot": foot,
    }

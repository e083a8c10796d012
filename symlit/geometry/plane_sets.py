"""Sets of planes: when two planes are one, the modes of many, the consensus of several
poses' planes, the selection of the kept ones, and planes turned onto a cloud's surface
directions. Planes are ``(n, d)`` 4-vectors (see :mod:`symlit.geometry.planes`), batched
over objects ``B``; lengths in metres, angles in degrees.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def same_plane(first: Tensor, second: Tensor, angle: float, distance: float) -> Tensor:
    """Whether planes coincide up to sign, offsets compared at the origin.

    Use in a frame centred on the object, so that the offsets are distances from it.

    Args:
        first: (*, A, 4), second: (*, B, 4) planes with unit normals.
        angle: degrees; distance: metres.

    Returns:
        (*, A, B) bool.
    """
    cosine = first[..., :3] @ second[..., :3].transpose(-1, -2)  # (*, A, B)
    sign = torch.where(cosine >= 0, 1.0, -1.0).to(first.dtype)
    offsets = (first[..., :, None, 3] - sign * second[..., None, :, 3]).abs()
    return (cosine.abs() >= math.cos(math.radians(angle))) & (offsets <= distance)


def same_plane_sets(
    alternatives: Tensor, alternative_mask: Tensor, angle: float, distance: float
) -> Tensor:
    """Whether two alternatives hold the same set of planes: each real plane of either
    coincides with one of the other's (:func:`same_plane`).

    Use in a frame centred on the object, so that the offsets are distances from it.

    Args:
        alternatives: (B, R, K, 4) the K planes of each of R alternatives.
        alternative_mask: (B, R, K) the real ones.
        angle: degrees; distance: metres.

    Returns:
        (B, R, R) bool, symmetric, true on the diagonal.
    """
    close = same_plane(alternatives[:, :, None], alternatives[:, None], angle, distance)
    close = close & alternative_mask[:, None, :, None, :]  # (B, R, R, K, K): [i, j, k, l]
    # Every real plane k of i has a match l in j, and every real plane l of j one in i.
    covers = (close.any(-1) | ~alternative_mask[:, :, None]).all(-1)  # (B, R, R)
    return covers & covers.transpose(1, 2)


def distinct_plane_sets(
    alternatives: Tensor,
    alternative_mask: Tensor,
    priority: Tensor,
    angle: float,
    distance: float,
) -> Tensor:
    """One alternative per set of planes, the first by ``priority`` (two alternatives hold
    the same set by :func:`same_plane_sets`). Poses that differ only by a symmetry of the
    model (a can turned about its axis, a box turned half about one of its planes'
    normals) hold the same planes: they are one explanation of the view, and a vote of
    explanations counts them once. Greedy: in order of priority, an alternative is kept
    unless it holds the same planes as one kept before it.

    Use in a frame centred on the object, so that the offsets are distances from it.

    Args:
        alternatives: (B, R, K, 4) the K planes of each of R alternatives.
        alternative_mask: (B, R, K) the real ones.
        priority: (B, R) higher first (ties: the earlier alternative first).
        angle: degrees; distance: metres.

    Returns:
        (B, R) bool, the alternatives kept.
    """
    batch, count = priority.shape
    same = same_plane_sets(alternatives, alternative_mask, angle, distance)
    order = priority.argsort(dim=1, descending=True, stable=True)
    rows = torch.arange(batch, device=priority.device)
    kept = torch.zeros(batch, count, dtype=torch.bool, device=priority.device)
    for step in range(count):
        index = order[:, step]
        kept[rows, index] = ~(same[rows, index] & kept).any(-1)
    return kept


def plane_consensus(
    planes: Tensor,
    alternatives: Tensor,
    alternative_mask: Tensor,
    weights: Tensor,
    angle: float,
    distance: float,
) -> Tensor:
    """How many of a set of alternative hypotheses (e.g. poses that explain a view about
    as well) hold each plane too: the weighted share of the alternatives with a plane
    that coincides with it (:func:`same_plane`).

    Use in a frame centred on the object, so that the offsets are distances from it.

    Args:
        planes: (B, A, 4) planes with unit normals.
        alternatives: (B, R, K, 4) the K planes of each of R alternatives.
        alternative_mask: (B, R, K) the real ones.
        weights: (B, R) each alternative's weight (e.g. 1 for the poses that count, 0 for
            the rest); a row of zeros gives shares of 0.
        angle: degrees; distance: metres.

    Returns:
        (B, A) in [0, 1].
    """
    close = same_plane(planes[:, None], alternatives, angle, distance)  # (B, R, A, K)
    held = (close & alternative_mask[:, :, None, :]).any(-1).to(planes.dtype)  # (B, R, A)
    weights = weights.to(planes.dtype)
    total = weights.sum(1, keepdim=True)
    share = (held * weights[..., None]).sum(1) / total.clamp_min(torch.finfo(planes.dtype).tiny)
    return torch.where(total > 0, share, torch.zeros_like(share))


def select_planes(
    planes: Tensor,
    confidence: Tensor,
    candidates: Tensor,
    max_planes: int,
    merge_angle: float,
    merge_distance: float,
    orthogonal_tolerance: float,
    limits: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Greedy selection per object, most confident first.

    A candidate is kept when no more confident kept plane is a near-duplicate of it
    (:func:`same_plane` within ``merge_angle`` and ``merge_distance``) or more than
    ``orthogonal_tolerance`` degrees from perpendicular to it. The last rule is what a
    bounded object allows: two mirror planes at an oblique angle compose to a rotation of
    another order than 2, so they belong to a continuum of planes around an axis (a surface
    of revolution), reported by its most confident plane; 90 degrees disables it.

    Args:
        planes: (B, H, 4) object-centred planes; confidence: (B, H).
        candidates: (B, H) bool, the planes that may be kept.
        max_planes: K, slots per object.
        limits: optional (B,) int64, at most this many planes per object.

    Returns:
        (B, K) int64 indices into H of the kept planes and (B, K) bool, True where a plane
        was kept.
    """
    duplicate = same_plane(planes, planes, merge_angle, merge_distance)
    cosine = planes[..., :3] @ planes[..., :3].transpose(-1, -2)  # (B, H, H)
    oblique = cosine.abs() > math.sin(math.radians(orthogonal_tolerance))
    conflict = duplicate | oblique  # a plane conflicts with itself: removed once kept
    open_ = candidates.clone()
    rows = torch.arange(planes.shape[0], device=planes.device)
    picks, kept = [], []
    for rank in range(max_planes):
        score = torch.where(open_, confidence, torch.full_like(confidence, -torch.inf))
        best = score.argmax(dim=1)
        found = open_[rows, best]
        if limits is not None:
            found = found & (rank < limits)
        picks.append(best)
        kept.append(found)
        open_ = open_ & ~(conflict[rows, best] & found[:, None])
    return torch.stack(picks, dim=1), torch.stack(kept, dim=1)


def plane_modes(
    planes: Tensor, valid: Tensor, count: int, angle: float, distance: float
) -> tuple[Tensor, Tensor]:
    """The ``count`` most voted-for planes: greedy mode seeking with suppression.

    Each valid plane votes for every valid plane it coincides with (:func:`same_plane`);
    the most voted one is averaged with its voters (signs aligned) and they are removed,
    ``count`` times.

    Args:
        planes: (B, P, 4) unit-normal planes in object-centred frames; valid: (B, P) bool.

    Returns:
        modes (B, count, 4), most votes first, and (B, count) bool, the modes found (the
        rest hold any unit-normal plane).
    """
    batch = planes.shape[0]
    modes = torch.zeros(batch, count, 4, dtype=planes.dtype, device=planes.device)
    modes[..., 0] = 1.0
    found = torch.zeros(batch, count, dtype=torch.bool, device=planes.device)
    # The valid planes first, in order; O(P^2) memory for the largest valid count only.
    order = torch.sort(valid.to(torch.uint8), dim=1, descending=True, stable=True).indices
    size = int(valid.sum(1).max()) if valid.numel() else 0
    if size == 0:
        return modes, found
    order = order[:, :size]
    planes = planes.gather(1, order[..., None].expand(-1, -1, 4))
    valid = valid.gather(1, order)
    pair = valid[:, :, None] & valid[:, None, :]
    neighbours = same_plane(planes, planes, angle, distance) & pair  # (B, P, P), symmetric
    remaining = valid.clone()
    # Votes among the remaining planes, updated as voters are removed (O(P^2) in all; the
    # counts are small integers, exact in float32, and summed faster than booleans).
    neighbour_counts = neighbours.float()
    votes = neighbour_counts.sum(-1)
    rows = torch.arange(batch, device=planes.device)
    for slot in range(count):
        masked = torch.where(remaining, votes, torch.full_like(votes, -1))
        best = masked.argmax(dim=1)  # (B,)
        hit = masked[rows, best] > 0
        members = neighbours[rows, best] & remaining & hit[:, None]  # (B, P)
        sign = torch.where((planes[..., :3] * planes[rows, best, None, :3]).sum(-1) >= 0, 1.0, -1.0)
        weights = (sign * members).to(planes.dtype)
        mean = (planes * weights[..., None]).sum(1) / members.sum(1, keepdim=True).clamp_min(1)
        mean = mean / mean[:, :3].norm(dim=-1, keepdim=True).clamp_min(1e-12)
        modes[:, slot] = torch.where(hit[:, None], mean, modes[:, slot])
        found[:, slot] = hit
        remaining &= ~members
        votes = votes - (members[:, None].float() @ neighbour_counts)[:, 0]
    return modes, found


def surface_directions(normals: Tensor, count: int, angle: float) -> tuple[Tensor, Tensor]:
    """The ``count`` most common directions of each object's surface normals (sign-free
    modes, :func:`plane_modes` of planes through the origin): a box's faces.

    Args:
        normals: (B, N, 3) unit surface normals.
        count: modes per object; angle: normals closer than this (degrees) vote for one.

    Returns:
        (B, count, 3) unit directions, most common first, and (B, count) bool, found.
    """
    every = torch.ones_like(normals[..., 0], dtype=torch.bool)
    through_origin = torch.cat([normals, torch.zeros_like(normals[..., :1])], -1)
    modes, found = plane_modes(through_origin, every, count, angle, 1.0)
    return modes[..., :3], found


def with_perpendicular(directions: Tensor, found: Tensor) -> tuple[Tensor, Tensor]:
    """``directions`` and, after them, the direction perpendicular to the first two (a
    box's faces that the view does not show: its mirror planes are mutually perpendicular).

    Args:
        directions: (B, K, 3) unit directions, K >= 2; found: (B, K) bool.

    Returns:
        (B, K + 1, 3) and (B, K + 1) bool: the added one found where the first two are
        and are not parallel.
    """
    across = torch.linalg.cross(directions[:, 0], directions[:, 1])
    length = across.norm(dim=-1, keepdim=True)
    added = found[:, 0] & found[:, 1] & (length[:, 0] > 1e-6)
    across = across / length.clamp_min(1e-12)
    return torch.cat([directions, across[:, None]], 1), torch.cat([found, added[:, None]], 1)


def snapped_planes(
    planes: Tensor, valid: Tensor, directions: Tensor, found: Tensor, angle: float
) -> tuple[Tensor, Tensor]:
    """Each plane turned onto its nearest direction within ``angle`` degrees, about its
    point nearest the origin (a box's mirror planes are parallel to its faces).

    Args:
        planes: (B, H, 4) unit-normal planes, object-centred; valid: (B, H) bool.
        directions: (B, K, 3) unit directions; found: (B, K) bool, the real ones.

    Returns:
        (B, H, 4) the turned planes and (B, H) bool, those with a direction that near
        (the others hold their plane unchanged).
    """
    normals = planes[..., :3]
    cosine = (normals @ directions.transpose(1, 2)).abs()  # (B, H, K)
    cosine = torch.where(found[:, None], cosine, torch.full_like(cosine, -1.0))
    nearest, index = cosine.max(-1)
    direction = directions.gather(1, index[..., None].expand(-1, -1, 3))
    direction = direction * torch.sign((direction * normals).sum(-1, keepdim=True) + 1e-12)
    # The plane n.x + d = 0 holds -d n; the turned plane m.x + d' = 0 through it: d' = d n.m.
    offset = planes[..., 3:] * (direction * normals).sum(-1, keepdim=True)
    turned = torch.cat([direction, offset], -1)
    keep = valid & (nearest >= math.cos(math.radians(angle)))
    return torch.where(keep[..., None], turned, planes), keep

"""Planes in 3D: construction, distances, reflections, angles and posing.

A plane is stored as a homogeneous 4-vector ``(n, d)`` with unit normal ``n`` and offset
``d = -n . p`` for any point ``p`` on it, so that ``{x : n . x + d = 0}``. Lengths are in
metres, angles in degrees. All functions broadcast over leading batch dimensions ``*``.
"""

from __future__ import annotations

import torch
from torch import Tensor

#: Below this cross product of two rows of ``A - lambda I`` (A scaled to unit trace),
#: :func:`smallest_eigenvectors` takes ``torch.linalg.eigh``'s vector: float32 rounding
#: leaves crosses of about 1e-7 where the two smallest eigenvalues coincide.
_DEGENERATE_CROSS = 1.0e-4


def _check_last_dim(name: str, tensor: Tensor, size: int) -> None:
    if tensor.shape[-1] != size:
        raise ValueError(f"{name} must have shape (*, {size}), got {tuple(tensor.shape)}")


def plane_from_normal_point(normals: Tensor, points: Tensor, eps: float = 1e-12) -> Tensor:
    """Homogeneous plane through ``points`` with normal direction ``normals``.

    Args:
        normals: (*, 3) plane normals, any non-zero length (normalised here).
        points: (*, 3) a point on each plane, metres.

    Returns:
        (*, 4) planes ``(n, d)`` with ``|n| = 1`` and ``d = -n . p``.
    """
    _check_last_dim("normals", normals, 3)
    _check_last_dim("points", points, 3)
    unit = normals / normals.norm(dim=-1, keepdim=True).clamp_min(eps)
    unit, points = torch.broadcast_tensors(unit, points)
    offset = -(unit * points).sum(dim=-1, keepdim=True)
    return torch.cat([unit, offset], dim=-1)


def plane_normal_point(planes: Tensor) -> tuple[Tensor, Tensor]:
    """Split planes into unit normals and the plane point closest to the origin.

    Args:
        planes: (*, 4) planes ``(n, d)`` with unit ``n``.

    Returns:
        normals (*, 3) and points (*, 3) with ``p = -d n``, metres.
    """
    _check_last_dim("planes", planes, 4)
    normals = planes[..., :3]
    return normals, -planes[..., 3:] * normals


def signed_distance(points: Tensor, planes: Tensor) -> Tensor:
    """Signed distance ``n . x + d`` of points to planes, metres.

    Args:
        points: (*, N, 3) points.
        planes: (*, 4) one plane per batch item, unit normals.

    Returns:
        (*, N) signed distances, positive on the side the normal points to.
    """
    _check_last_dim("points", points, 3)
    _check_last_dim("planes", planes, 4)
    # einsum contracts by a matrix product: where points broadcast over planes (all
    # pairs), ten times faster on a CPU than products and a sum over the size-3 axis.
    return torch.einsum("...nc,...c->...n", points, planes[..., :3]) + planes[..., None, 3]


def reflect_points(points: Tensor, planes: Tensor) -> Tensor:
    """Mirror points about planes: ``x' = x - 2 (n . x + d) n``.

    Args:
        points: (*, N, 3) points, metres.
        planes: (*, 4) one plane per batch item, unit normals.

    Returns:
        (*, N, 3) reflected points.
    """
    distance = signed_distance(points, planes)
    return torch.addcmul(points, distance[..., None], planes[..., None, :3], value=-2.0)


def reflect_normals(normals: Tensor, planes: Tensor) -> Tensor:
    """Mirror directions about planes: ``v' = v - 2 (n . v) n``.

    Args:
        normals: (*, N, 3) directions.
        planes: (*, 4) one plane per batch item, unit normals.

    Returns:
        (*, N, 3) reflected directions.
    """
    along = torch.einsum("...nc,...c->...n", normals, planes[..., :3])
    return torch.addcmul(normals, along[..., None], planes[..., None, :3], value=-2.0)


def principal_frame(points: Tensor) -> Tensor:
    """Rotation into each cloud's principal axes, signs fixed by the third moment.

    The columns are the principal axes (largest variance first), each flipped so that the
    points' skewness along it is positive; ``points @ R`` are the points in that frame.
    Not differentiated (a frame, not a feature).

    Args:
        points: (B, N, 3) centred points.

    Returns:
        (B, 3, 3) orthogonal matrices.
    """
    with torch.no_grad():
        covariance = points.transpose(1, 2) @ points
        axes = torch.linalg.eigh(covariance.double()).eigenvectors.flip(-1).to(points.dtype)
        skew = ((points @ axes) ** 3).sum(dim=1)  # (B, 3)
        return axes * torch.where(skew < 0, -1.0, 1.0).to(points.dtype)[:, None, :]


def smallest_eigenvectors(matrices: Tensor) -> Tensor:
    """Unit eigenvectors of the smallest eigenvalue of symmetric 3 x 3 matrices: of a
    scatter matrix, the normal of the points' best-fitting plane (sign arbitrary).

    In closed form (the eigenvalue by the trigonometric solution of the characteristic
    cubic, the vector as the longest cross product of two rows of ``A - lambda I``), about
    six times faster than ``torch.linalg.eigh`` on a CPU for many small matrices (12,800:
    2.7 against 16.3 ms). Where the two smallest eigenvalues (nearly) coincide, the vector
    is ill-defined and ``torch.linalg.eigh``'s is returned. Not differentiated.

    Args:
        matrices: (*, 3, 3) symmetric.

    Returns:
        (*, 3) unit vectors.
    """
    if matrices.shape[-2:] != (3, 3):
        raise ValueError(f"matrices must have shape (*, 3, 3), got {tuple(matrices.shape)}")
    with torch.no_grad():
        trace = matrices.diagonal(dim1=-2, dim2=-1).sum(-1)
        scaled = matrices / trace.abs().clamp_min(1e-30)[..., None, None]  # entries <= 1
        a00, a11, a22 = scaled.diagonal(dim1=-2, dim2=-1).unbind(-1)
        a01, a02, a12 = scaled[..., 0, 1], scaled[..., 0, 2], scaled[..., 1, 2]
        mean = (a00 + a11 + a22) / 3
        b00, b11, b22 = a00 - mean, a11 - mean, a22 - mean
        off = a01.square() + a02.square() + a12.square()
        spread = ((b00.square() + b11.square() + b22.square() + 2 * off) / 6).sqrt()
        det = (
            b00 * (b11 * b22 - a12.square())
            - a01 * (a01 * b22 - a12 * a02)
            + a02 * (a01 * a12 - b11 * a02)
        )
        cosine = (det / (2 * spread.clamp_min(1e-12) ** 3)).clamp(-1.0, 1.0)
        smallest = mean + 2 * spread * torch.cos(torch.arccos(cosine) / 3 + 2 * torch.pi / 3)
        shifted = scaled - smallest[..., None, None] * torch.eye(
            3, dtype=matrices.dtype, device=matrices.device
        )
        rows = shifted.unbind(-2)
        crosses = torch.stack(
            [
                torch.linalg.cross(rows[0], rows[1]),
                torch.linalg.cross(rows[0], rows[2]),
                torch.linalg.cross(rows[1], rows[2]),
            ],
            dim=-2,
        )  # (*, 3, 3): each orthogonal to two rows, so in the null space
        lengths = crosses.norm(dim=-1)
        longest = lengths.argmax(dim=-1, keepdim=True)
        length = lengths.gather(-1, longest)
        vectors = crosses.gather(-2, longest[..., None].expand(*longest.shape, 3))[..., 0, :]
        vectors = vectors / length.clamp_min(1e-30)
        # A rank-one A - lambda I (a double smallest eigenvalue) has no longest cross.
        degenerate = ~(length[..., 0] >= _DEGENERATE_CROSS)  # NaN too
        if degenerate.any():
            vectors[degenerate] = torch.linalg.eigh(matrices[degenerate]).eigenvectors[..., 0]
        return vectors


def normal_angle_deg(normals_a: Tensor, normals_b: Tensor) -> Tensor:
    """Angle between plane normals up to sign, degrees in [0, 90].

    A normal and its negative describe the same plane, so ``angle(n, -n) = 0``.

    Args:
        normals_a: (*, 3) normals, any non-zero length.
        normals_b: (*, 3) normals, broadcastable to ``normals_a``.

    Returns:
        (*,) ``acos(|a . b| / (|a| |b|))`` in degrees, computed as
        ``atan2(|a x b|, |a . b|)``: the arc cosine of a float32 cosine near 1 resolves small
        angles only to about 0.001 degree (one unit in the last place at 0.1 degree), the
        arc tangent to float32's own precision.
    """
    _check_last_dim("normals_a", normals_a, 3)
    _check_last_dim("normals_b", normals_b, 3)
    normals_a, normals_b = torch.broadcast_tensors(normals_a, normals_b)
    sine = torch.linalg.cross(normals_a, normals_b, dim=-1).norm(dim=-1)
    cosine = (normals_a * normals_b).sum(dim=-1).abs()
    return torch.rad2deg(torch.atan2(sine, cosine))


def plane_match_errors(
    pred_normals: Tensor,
    pred_points: Tensor,
    gt_normals: Tensor,
    gt_points: Tensor,
) -> tuple[Tensor, Tensor]:
    """Angle and offset of every prediction to every GT plane of its instance (the
    quantities of Table 1's match rule, DESIGN.md section 4).

    Args:
        pred_normals, pred_points: (B, P, 3); gt_normals, gt_points: (B, G, 3).

    Returns:
        angles (B, P, G), degrees in [0, 90]; offsets (B, P, G), metres,
        ``|n_gt . (c_pred - c_gt)|``.
    """
    angles = normal_angle_deg(pred_normals[:, :, None], gt_normals[:, None])
    offsets = ((pred_points[:, :, None] - gt_points[:, None]) * gt_normals[:, None]).sum(-1)
    return angles, offsets.abs()


def pose_planes(
    normals: Tensor, points: Tensor, rotations: Tensor, translations: Tensor
) -> tuple[Tensor, Tensor]:
    """Move model-frame planes ``(c, n)`` into the camera frame with pose ``[R|t]``.

    The posed plane has normal ``R n`` and passes through ``R c + t``.

    Args:
        normals: (*, K, 3) model-frame unit normals.
        points: (*, K, 3) model-frame plane points, metres.
        rotations: (*, 3, 3) object-to-camera rotations.
        translations: (*, 3) object-to-camera translations, metres.

    Returns:
        camera-frame normals (*, K, 3) and points (*, K, 3).
    """
    _check_last_dim("normals", normals, 3)
    _check_last_dim("points", points, 3)
    if rotations.shape[-2:] != (3, 3):
        raise ValueError(f"rotations must have shape (*, 3, 3), got {tuple(rotations.shape)}")
    _check_last_dim("translations", translations, 3)
    posed_normals = normals @ rotations.transpose(-1, -2)
    posed_points = points @ rotations.transpose(-1, -2) + translations[..., None, :]
    return posed_normals, posed_points


def transform_points(points: Tensor, rotations: Tensor, translations: Tensor) -> Tensor:
    """Apply ``x' = R x + t``.

    Args:
        points: (*, N, 3) points, metres.
        rotations: (*, 3, 3) rotations.
        translations: (*, 3) translations, metres.

    Returns:
        (*, N, 3) transformed points.
    """
    _check_last_dim("points", points, 3)
    return points @ rotations.transpose(-1, -2) + translations[..., None, :]


def axis_angle_rotations(vectors: Tensor) -> Tensor:
    """Rotations by ``|v|`` radians about ``v / |v|`` (Rodrigues' formula; the identity for
    a zero vector).

    Args:
        vectors: (*, 3) axis times angle, radians.

    Returns:
        (*, 3, 3) rotation matrices.
    """
    angle = vectors.norm(dim=-1)[..., None, None]
    axis = vectors / angle[..., 0].clamp_min(1e-12)
    x, y, z = axis.unbind(-1)
    zero = torch.zeros_like(x)
    cross = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1)
    cross = cross.reshape(*vectors.shape[:-1], 3, 3)  # K v = axis x v
    eye = torch.eye(3, dtype=vectors.dtype, device=vectors.device)
    return eye + angle.sin() * cross + (1 - angle.cos()) * (cross @ cross)


def rotate_by_each(points: Tensor, rotations: Tensor) -> Tensor:
    """Every item's points rotated by each of its rotations, ``R_h x``.

    The same as ``points[:, None] @ rotations.transpose(-1, -2)`` but one matrix product
    per item (points times the H rotations side by side): batched 3 x 3 products are
    several times slower on a CPU.

    Args:
        points: (B, N, 3).
        rotations: (B, H, 3, 3).

    Returns:
        (B, H, N, 3), a view of a (B, N, H, 3) tensor.
    """
    _check_last_dim("points", points, 3)
    batch, hypotheses = rotations.shape[:2]
    # side_by_side[b, j, 3 h + i] = R[b, h, i, j]
    side_by_side = rotations.permute(0, 3, 1, 2).reshape(batch, 3, 3 * hypotheses)
    return (points @ side_by_side).view(batch, -1, hypotheses, 3).transpose(1, 2)


def sign_invariant_l1(predicted: Tensor, target: Tensor) -> Tensor:
    """``min(|a - b|_1, |a + b|_1)``: a normal and its negative are the same plane.

    Args:
        predicted: (*, 3) normals.
        target: (*, 3) normals.

    Returns:
        (*,) L1 distances.
    """
    plus = (predicted - target).abs().sum(dim=-1)
    minus = (predicted + target).abs().sum(dim=-1)
    return torch.minimum(plus, minus)

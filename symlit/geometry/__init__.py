"""Pure, batched geometry on torch tensors (metres, degrees)."""

from symlit.geometry.camera import backproject, project
from symlit.geometry.neighbours import knn_indices, nearest_neighbours
from symlit.geometry.planes import (
    normal_angle_deg,
    plane_from_normal_point,
    plane_normal_point,
    pose_planes,
    principal_frame,
    reflect_normals,
    reflect_points,
    signed_distance,
    transform_points,
)
from symlit.geometry.symmetry import (
    MirrorEvidence,
    estimate_normals,
    free_space_violations,
    mirror_correspondences,
    mirror_evidence,
    mirror_pair_planes,
    plane_modes,
    principal_planes,
    same_plane,
    symmetric_fit,
)
from symlit.geometry.visibility import (
    convex_hull_perimeter,
    near_plane_mask,
    occlusion_degree,
    plane_basis,
    plane_circumference,
    visible_circumference,
    visible_points,
)

__all__ = [
    "MirrorEvidence",
    "backproject",
    "convex_hull_perimeter",
    "estimate_normals",
    "free_space_violations",
    "knn_indices",
    "mirror_correspondences",
    "mirror_evidence",
    "mirror_pair_planes",
    "near_plane_mask",
    "nearest_neighbours",
    "normal_angle_deg",
    "occlusion_degree",
    "plane_basis",
    "plane_circumference",
    "plane_from_normal_point",
    "plane_modes",
    "plane_normal_point",
    "pose_planes",
    "principal_frame",
    "principal_planes",
    "project",
    "reflect_normals",
    "reflect_points",
    "same_plane",
    "signed_distance",
    "symmetric_fit",
    "transform_points",
    "visible_circumference",
    "visible_points",
]

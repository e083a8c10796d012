"""Object shapes for rendering: procedural solids with closed-form planes, or real models.

Every shape is sampled as oriented surface points (surfels) on a regular grid of its
parameterisation, centred so that the sampling itself is mirror-symmetric about each of
the shape's planes: reflecting the samples about a plane maps them onto each other.
Model frame: metres, origin on every reflective plane, z up in the upright pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import pairwise

import cv2
import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from symlit.data.meshes import TexturedMesh
from symlit.data.ycb import SymmetryAnnotation


def centred_grid(length: float, spacing: float) -> np.ndarray:
    """Cell centres of ``round(length / spacing)`` equal cells over ``[-length/2, length/2]``."""
    count = max(1, round(length / spacing))
    return (np.arange(count) + 0.5) * (length / count) - length / 2


@dataclass(frozen=True)
class Surfels:
    """Oriented surface samples.

    Attributes:
        points: (M, 3) positions, metres.
        normals: (M, 3) unit normals; outward when ``oriented``.
        radii: (M,) disk radius of each sample, metres, so that the disks cover the surface.
        oriented: whether normals point outward (enables back-face culling).
    """

    points: np.ndarray
    normals: np.ndarray
    radii: np.ndarray
    oriented: bool = True


def box_faces(size: tuple[float, float, float], spacing: float, center=(0.0, 0.0, 0.0)):
    """Grid samples and outward normals on the six faces of an axis-aligned box."""
    half = np.asarray(size) / 2
    points, normals = [], []
    for axis in range(3):
        first, second = [a for a in range(3) if a != axis]
        grid_a, grid_b = np.meshgrid(
            centred_grid(size[first], spacing), centred_grid(size[second], spacing), indexing="ij"
        )
        for sign in (-1.0, 1.0):
            face = np.zeros((grid_a.size, 3))
            face[:, first], face[:, second] = grid_a.ravel(), grid_b.ravel()
            face[:, axis] = sign * half[axis]
            normal = np.zeros((grid_a.size, 3))
            normal[:, axis] = sign
            points.append(face + np.asarray(center))
            normals.append(normal)
    return np.concatenate(points), np.concatenate(normals)


def revolution(profile: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of the surface swept by a polyline profile ``(r, z)`` around the z axis.

    The profile is traversed with the solid on its left, so the outward normal of a segment
    with tangent ``(dr, dz)`` is ``(dz, -dr)``. Rings hold an even number of samples at
    angles ``(k + 1/2) 2 pi / n``: mirror-symmetric about the planes x = 0 and y = 0.
    """
    points, normals = [], []
    for (r0, z0), (r1, z1) in pairwise(profile):
        length = math.hypot(r1 - r0, z1 - z0)
        normal_rz = np.array([z1 - z0, -(r1 - r0)]) / length
        for s in centred_grid(length, spacing) / length + 0.5:
            radius, height = r0 + s * (r1 - r0), z0 + s * (z1 - z0)
            count = max(4, 2 * round(math.pi * radius / spacing))
            angles = (np.arange(count) + 0.5) * (2 * math.pi / count)
            cos, sin = np.cos(angles), np.sin(angles)
            points.append(np.stack([radius * cos, radius * sin, np.full(count, height)], 1))
            normals.append(
                np.stack([normal_rz[0] * cos, normal_rz[0] * sin, np.full(count, normal_rz[1])], 1)
            )
    return np.concatenate(points), np.concatenate(normals)


def torus_segment(
    center: tuple[float, float, float],
    major: float,
    minor: float,
    half_angle: float,
    spacing: float,
) -> tuple[np.ndarray, np.ndarray]:
    """A handle: a torus tube in the xz-plane around ``center``, over ``[-a, a]`` of its
    centre circle (angle from +x), mirror-symmetric about y = 0."""
    phis = centred_grid(2 * half_angle * major, spacing) / major
    psis = np.arange(max(8, 2 * round(math.pi * minor / spacing))) + 0.5
    psis = psis * (2 * math.pi / len(psis))
    phi, psi = np.meshgrid(phis, psis, indexing="ij")
    radial = np.stack([np.cos(phi), np.zeros_like(phi), np.sin(phi)], -1)
    side = np.array([0.0, 1.0, 0.0])
    normal = np.cos(psi)[..., None] * radial + np.sin(psi)[..., None] * side
    points = np.asarray(center) + major * radial + minor * normal
    return points.reshape(-1, 3), normal.reshape(-1, 3)


def _drop_inside(points, normals, boxes, margin=1e-6):
    """Remove samples strictly inside any of ``boxes`` (``(center, size)`` pairs)."""
    keep = np.ones(len(points), dtype=bool)
    for center, size in boxes:
        inside = np.all(np.abs(points - np.asarray(center)) < np.asarray(size) / 2 - margin, 1)
        keep &= ~inside
    return points[keep], normals[keep]


def _finish(points: np.ndarray, normals: np.ndarray, spacing: float) -> Surfels:
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    # A grid sample is at most spacing / sqrt(2) from any surface point of its cell.
    radii = np.full(len(points), 0.8 * spacing)
    return Surfels(points=points, normals=normals, radii=radii)


@dataclass(frozen=True)
class ProceduralShape:
    """A solid with known reflective planes.

    Attributes:
        name: class folder name.
        kind: box, can, bottle, mug, bowl or a shape without planes (step, ell).
        params: dimensions, metres (meaning per kind, see :meth:`sample`).
        color: base RGB in [0, 1].
    """

    name: str
    kind: str
    params: dict[str, float] = field(hash=False)
    color: tuple[float, float, float] = (0.5, 0.5, 0.5)

    def sample(self, spacing: float) -> Surfels:
        """Regular oriented samples about ``spacing`` metres apart."""
        p = self.params
        if self.kind == "box":
            points, normals = box_faces((p["x"], p["y"], p["z"]), spacing)
        elif self.kind == "can":
            r, h = p["radius"], p["height"]
            profile = np.array([[0, -h / 2], [r, -h / 2], [r, h / 2], [0, h / 2]])
            points, normals = revolution(profile, spacing)
        elif self.kind == "bottle":
            r, h, rn, neck, shoulder = (
                p["radius"],
                p["height"],
                p["neck_radius"],
                p["neck"],
                p["shoulder"],
            )
            profile = np.array(
                [
                    [0, -h / 2],
                    [r, -h / 2],
                    [r, h / 2 - neck - shoulder],
                    [rn, h / 2 - neck],
                    [rn, h / 2],
                    [0, h / 2],
                ]
            )
            points, normals = revolution(profile, spacing)
            # Flatten the cross-section into an ellipse; normals follow the inverse transpose.
            scale = np.array([1.0, p["flatten"], 1.0])
            points, normals = points * scale, normals / scale
        elif self.kind == "mug":
            r, h, wall = p["radius"], p["height"], p["wall"]
            profile = np.array(
                [
                    [0, 0],
                    [r, 0],
                    [r, h],
                    [r - wall, h],
                    [r - wall, wall],
                    [0, wall],
                ]
            )
            body_points, body_normals = revolution(profile, spacing)
            major, minor = p["handle"], p["handle_thickness"]
            # Centre chosen so that both ends of the handle meet the outer wall.
            offset = 0.35 * major
            handle_points, handle_normals = torus_segment(
                (r + offset, 0.0, h / 2), major, minor, math.acos(-offset / major), spacing
            )
            inside = np.hypot(handle_points[:, 0], handle_points[:, 1]) < r
            points = np.concatenate([body_points, handle_points[~inside]])
            normals = np.concatenate([body_normals, handle_normals[~inside]])
            points = points - np.array([0.0, 0.0, h / 2])
        elif self.kind == "bowl":
            r, h, wall, foot = p["radius"], p["height"], p["wall"], p["foot"]
            angles = np.linspace(0, math.pi / 2, 7)
            outer = [[foot + (r - foot) * math.sin(a), h * (1 - math.cos(a))] for a in angles]
            inner = [
                [(foot + (r - foot) * math.sin(a)) - wall, wall + (h - wall) * (1 - math.cos(a))]
                for a in angles[::-1]
            ]
            profile = np.array([[0, 0], *outer, *inner, [0, wall]])
            points, normals = revolution(profile, spacing)
            points = points - np.array([0.0, 0.0, h / 2])
        elif self.kind in ("step", "ell"):
            boxes = self._boxes()
            parts = [box_faces(size, spacing, center) for center, size in boxes]
            kept = [
                _drop_inside(pts, nrm, [b for j, b in enumerate(boxes) if j != i])
                for i, (pts, nrm) in enumerate(parts)
            ]
            points = np.concatenate([k[0] for k in kept])
            normals = np.concatenate([k[1] for k in kept])
        else:
            raise ValueError(f"unknown procedural shape kind {self.kind!r} of {self.name}")
        return _finish(points, normals, spacing)

    def _boxes(self) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
        p = self.params
        if self.kind == "step":
            # Two blocks of different sizes offset along x, y and z: no mirror plane.
            return [
                ((0.0, 0.0, 0.0), (p["x"], p["y"], p["z"])),
                (
                    (0.45 * p["x"], 0.3 * p["y"], 0.35 * p["z"]),
                    (0.6 * p["x"], 0.5 * p["y"], 0.8 * p["z"]),
                ),
            ]
        # An L bracket with arms of different lengths, widths and heights.
        t = p["thickness"]
        return [
            ((p["x"] / 2, t / 2, p["z"] / 2), (p["x"], t, p["z"])),
            ((0.6 * t, p["y"] / 2, 0.35 * p["z"]), (1.2 * t, p["y"], 0.7 * p["z"])),
        ]

    @property
    def symmetry(self) -> SymmetryAnnotation:
        """Closed-form planes through the origin (and rotation axis), model frame."""
        x, y, z = np.eye(3, dtype=np.float32)
        planes = {
            "box": [x, y, z],
            "can": [z],  # as YCB-Video's annotation of cans: the plane across the axis
            "bottle": [x, y],
            "mug": [y],
            "bowl": [],
            "step": [],
            "ell": [],
        }[self.kind]
        axis = z if self.kind in ("can", "bowl") else None
        return SymmetryAnnotation(
            center=np.zeros(3, dtype=np.float32),
            normals=np.array(planes, dtype=np.float32).reshape(-1, 3),
            axis=axis,
        )

    @property
    def rest_axes(self) -> list[np.ndarray]:
        """Model-frame directions that can point up when the object rests on a table."""
        x, y, z = np.eye(3)
        return {
            "box": [x, -x, y, -y, z, -z],
            "can": [z, -z, x, y],
            "bottle": [z, y, -y],
            "mug": [z, y, -y],
            "bowl": [z, -z],
            "step": [x, -x, y, -y, z, -z],
            "ell": [x, -x, y, -y, z, -z],
        }[self.kind]


@dataclass(frozen=True)
class PointModel:
    """A real object known only by its model points (e.g. YCB-Video's ``points.xyz``).

    Rendered as surfels: normals from the principal axes of each point's neighbourhood,
    radii from the local spacing, so that the sparse points still give a closed surface.
    """

    name: str
    points: np.ndarray
    symmetry: SymmetryAnnotation
    color: tuple[float, float, float]
    neighbours: int = 8

    def sample(self, spacing: float | None = None) -> Surfels:
        tree = cKDTree(self.points)
        distances, index = tree.query(self.points, k=self.neighbours + 1)
        neighbourhood = self.points[index] - self.points[index].mean(axis=1, keepdims=True)
        _, _, vt = np.linalg.svd(neighbourhood, full_matrices=False)
        normals = vt[:, -1]
        radii = 1.2 * np.median(distances[:, 1:4], axis=1)
        return Surfels(self.points.astype(np.float64), normals, radii, oriented=False)

    @property
    def rest_axes(self) -> list[np.ndarray]:
        """The model's principal axes, either way up."""
        centred = self.points - self.points.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        return [sign * axis for axis in vt for sign in (1.0, -1.0)]


def procedural_library() -> list[ProceduralShape]:
    """The default classes: YCB-like sizes (5 to 25 cm), known planes."""
    return [
        ProceduralShape("box_cereal", "box", {"x": 0.16, "y": 0.06, "z": 0.22}, (0.85, 0.2, 0.15)),
        ProceduralShape("box_sugar", "box", {"x": 0.09, "y": 0.045, "z": 0.175}, (0.9, 0.85, 0.3)),
        ProceduralShape("box_pudding", "box", {"x": 0.11, "y": 0.09, "z": 0.035}, (0.45, 0.3, 0.2)),
        ProceduralShape(
            "cube_block", "box", {"x": 0.085, "y": 0.085, "z": 0.085}, (0.75, 0.6, 0.35)
        ),
        ProceduralShape("can_large", "can", {"radius": 0.05, "height": 0.14}, (0.2, 0.35, 0.8)),
        ProceduralShape("can_soup", "can", {"radius": 0.034, "height": 0.1}, (0.8, 0.15, 0.2)),
        ProceduralShape("can_tuna", "can", {"radius": 0.043, "height": 0.034}, (0.3, 0.6, 0.75)),
        ProceduralShape(
            "bottle_mustard",
            "bottle",
            {
                "radius": 0.045,
                "height": 0.19,
                "neck_radius": 0.014,
                "neck": 0.03,
                "shoulder": 0.04,
                "flatten": 0.62,
            },
            (0.95, 0.8, 0.1),
        ),
        ProceduralShape(
            "bottle_bleach",
            "bottle",
            {
                "radius": 0.05,
                "height": 0.25,
                "neck_radius": 0.018,
                "neck": 0.035,
                "shoulder": 0.06,
                "flatten": 0.7,
            },
            (0.9, 0.9, 0.92),
        ),
        ProceduralShape(
            "mug",
            "mug",
            {
                "radius": 0.04,
                "height": 0.085,
                "wall": 0.005,
                "handle": 0.03,
                "handle_thickness": 0.007,
            },
            (0.7, 0.15, 0.15),
        ),
        ProceduralShape(
            "mug_tall",
            "mug",
            {
                "radius": 0.035,
                "height": 0.11,
                "wall": 0.005,
                "handle": 0.035,
                "handle_thickness": 0.008,
            },
            (0.2, 0.55, 0.3),
        ),
        ProceduralShape(
            "bowl",
            "bowl",
            {"radius": 0.08, "height": 0.055, "wall": 0.006, "foot": 0.035},
            (0.85, 0.3, 0.5),
        ),
        ProceduralShape("step_block", "step", {"x": 0.12, "y": 0.08, "z": 0.06}, (0.55, 0.4, 0.75)),
        ProceduralShape(
            "ell_bracket",
            "ell",
            {"x": 0.15, "y": 0.09, "z": 0.07, "thickness": 0.03},
            (0.3, 0.3, 0.3),
        ),
    ]


def stable_rest_axes(
    mesh: TexturedMesh, most: int = 8, tolerance: float = 0.002
) -> tuple[list[np.ndarray], np.ndarray]:
    """The object-frame "up" directions a mesh can rest in on a table, with weights.

    A face of the convex hull is a resting face when the centre of mass (of the solid,
    from the mesh's signed tetrahedra; the vertices' mean for an open mesh) projects
    inside its support polygon (the hull's vertices within ``tolerance`` of its plane).
    Faces whose normals lie within 5 degrees of each other are one pose. Each pose is
    weighted by the solid angle its faces subtend from the centre of mass (the chance
    that a dropped object lands on them) times its support polygon's area (people set
    objects down on their broad faces: a can and a pitcher stand more often than they
    lie); the ``most`` likeliest are kept.

    Returns:
        up: unit vectors (minus the resting face's outward normal), likeliest first.
        weights: (K,) their probabilities.
    """
    corners = mesh.vertices[mesh.faces]
    volumes = np.einsum("fi,fi->f", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])) / 6
    if abs(volumes.sum()) > 1e-9:
        centre = (volumes[:, None] * corners.sum(1) / 4).sum(0) / volumes.sum()
    else:
        centre = mesh.vertices.mean(0)
    hull = ConvexHull(mesh.vertices)
    normals, offsets = hull.equations[:, :3], hull.equations[:, 3]
    triangles = mesh.vertices[hull.simplices] - centre
    # Solid angle of each hull triangle from the centre (Van Oosterom and Strackee).
    a, b, c = (triangles[:, k] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    numerator = np.abs(np.einsum("fi,fi->f", a, np.cross(b, c)))
    denominator = la * lb * lc + (a * b).sum(1) * lc + (a * c).sum(1) * lb + (b * c).sum(1) * la
    solid = 2 * np.arctan2(numerator, denominator)
    poses: list[tuple[np.ndarray, float]] = []
    order = np.argsort(-solid)
    taken = np.zeros(len(normals), dtype=bool)
    cos_tolerance = math.cos(math.radians(5))
    for face in order:
        if taken[face]:
            continue
        group = (normals @ normals[face] > cos_tolerance) & ~taken
        taken |= group
        normal = normals[group].mean(0)
        normal /= np.linalg.norm(normal)
        support = mesh.vertices[hull.vertices]
        on_plane = support[np.abs(support @ normal + offsets[face]) < tolerance]
        if len(on_plane) < 3:
            continue
        u = np.cross(normal, np.eye(3)[np.argmin(np.abs(normal))])
        u /= np.linalg.norm(u)
        v = np.cross(normal, u)
        polygon = np.stack([on_plane @ u, on_plane @ v], 1).astype(np.float32)
        hull_2d = cv2.convexHull(polygon)
        inside = cv2.pointPolygonTest(hull_2d, (float(centre @ u), float(centre @ v)), True)
        if inside > 0.002:  # the centre of mass 2 mm inside the support: stable
            area = float(cv2.contourArea(hull_2d))
            poses.append((-normal, float(solid[group].sum()) * area))
    if not poses:
        raise ValueError("the mesh has no stable resting face")
    poses = sorted(poses, key=lambda p: -p[1])[:most]
    weights = np.array([w for _, w in poses])
    return [up for up, _ in poses], weights / weights.sum()

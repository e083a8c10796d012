"""Textured triangle meshes: Wavefront OBJ with its MTL and texture image.

YCB-Video's classes come as ``meshes/<class>/textured.obj`` (``v``, ``vt`` and triangles
``f v/vt[/vn]``), ``textured.mtl`` (``map_Kd`` names the texture) and ``texture_map.png``,
in the frame and units of ``models/<class>/points.xyz`` (metres). A texture's row for
texture coordinate ``v`` is ``(1 - v) x height``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from symlit.errors import DatasetError

#: The OBJ file of a class folder.
MESH_FILE = "textured.obj"

#: Weights of red, green and blue in a grey level (ITU-R BT.601 luma).
LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


@dataclass(frozen=True)
class TexturedMesh:
    """A triangle mesh with a colour texture, object frame.

    Attributes:
        vertices: (V, 3) float64 positions, metres.
        faces: (F, 3) int64 vertex indices of each triangle (counter-clockwise seen from
            outside, as OBJ files write them).
        uv: (F, 3, 2) float32 texture coordinates of each triangle's corners, or None.
        texture: (H, W, 3) uint8 RGB texture, or None (then ``color`` everywhere).
        color: (3,) RGB in [0, 1] where there is no texture (the MTL's ``Kd``).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    texture: np.ndarray | None
    color: np.ndarray = field(default_factory=lambda: np.full(3, 0.7))

    @property
    def vertex_normals(self) -> np.ndarray:
        """(V, 3) unit normals, the area-weighted mean of the adjacent faces' normals."""
        corners = self.vertices[self.faces]
        face_normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        normals = np.zeros_like(self.vertices)
        for k in range(3):
            np.add.at(normals, self.faces[:, k], face_normals)
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        return normals / np.maximum(length, 1e-12)


def _numbers(lines: list[str], path: Path, what: str, columns: int) -> np.ndarray:
    """Parse ``lines`` (their keyword dropped) into an (N, columns) float64 array."""
    if not lines:
        return np.zeros((0, columns))
    values = np.array(" ".join(lines).split(), dtype=np.float64)
    if values.size != columns * len(lines):
        raise DatasetError(f"{path}: expected {columns} numbers on every '{what}' line")
    return values.reshape(-1, columns)


def _faces(lines: list[str], path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertex and texture-coordinate indices (0-based) of triangle ``f`` lines."""
    fast = _uniform_faces(lines)
    if fast is not None:
        return fast
    corners = [line.split() for line in lines]
    bad = next((k for k, c in enumerate(corners) if len(c) != 3), None)
    if bad is not None:
        raise DatasetError(
            f"{path}: face {bad + 1} has {len(corners[bad])} corners (expected triangles)"
        )
    parts = [corner.split("/") for face in corners for corner in face]
    try:
        vertex = np.array([int(p[0]) for p in parts], dtype=np.int64).reshape(-1, 3)
        textured = all(len(p) > 1 and p[1] for p in parts)
        texcoord = (
            np.array([int(p[1]) for p in parts], dtype=np.int64).reshape(-1, 3)
            if textured
            else None
        )
    except ValueError as error:
        raise DatasetError(f"{path}: malformed 'f' line ({error}; expected v/vt/vn)") from error
    return vertex - 1, None if texcoord is None else texcoord - 1


def _uniform_faces(lines: list[str]) -> tuple[np.ndarray, np.ndarray | None] | None:
    """:func:`_faces` in one parse where every line is a triangle of ``v/vt/vn`` or
    ``v/vt`` corners (a scan's OBJ), else None (the line-by-line parse names the fault)."""
    text = " ".join(lines)
    if "//" in text:
        return None
    fields = 1 + text.split(maxsplit=1)[0].count("/")
    if fields not in (2, 3):
        return None
    try:
        numbers = np.array(text.replace("/", " ").split(), dtype=np.int64)
    except ValueError:
        return None
    if numbers.size != 3 * fields * len(lines):
        return None
    corners = numbers.reshape(len(lines), 3, fields)
    return corners[..., 0] - 1, corners[..., 1] - 1


def _material(obj_path: Path, library: str | None) -> tuple[Path | None, np.ndarray]:
    """The texture image named by the MTL's ``map_Kd`` (or None) and its ``Kd`` colour."""
    color = np.full(3, 0.7)
    if library is None:
        return None, color
    mtl_path = obj_path.parent / library
    if not mtl_path.is_file():
        raise DatasetError(f"{obj_path}: its material library {mtl_path} does not exist")
    texture = None
    for line in mtl_path.read_text().splitlines():
        words = line.split()
        if len(words) >= 2 and words[0] == "map_Kd":
            texture = obj_path.parent / " ".join(words[1:])
        elif len(words) == 4 and words[0] == "Kd":
            color = np.array([float(w) for w in words[1:]])
    return texture, color


def read_textured_mesh(path: str | Path) -> TexturedMesh:
    """Read a triangle OBJ (a file, or a class folder holding ``textured.obj``), its MTL
    and texture. Raises :class:`DatasetError` naming the file for anything malformed."""
    path = Path(path)
    if path.is_dir():
        path = path / MESH_FILE
    if not path.is_file():
        raise DatasetError(f"{path}: file not found (expected a triangle mesh, Wavefront OBJ)")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise DatasetError(f"{path}: cannot be read as a Wavefront OBJ: {error}") from error
    by_keyword: dict[str, list[str]] = {"v": [], "vt": [], "f": [], "mtllib": []}
    for line in text.splitlines():
        keyword, _, rest = line.strip().partition(" ")
        if keyword in by_keyword:
            by_keyword[keyword].append(rest.strip())
    vertices = _numbers(by_keyword["v"], path, "v", 3)
    if len(vertices) == 0 or not by_keyword["f"]:
        raise DatasetError(f"{path}: no vertices or faces (expected 'v' and 'f' lines)")
    if not np.isfinite(vertices).all():
        raise DatasetError(f"{path}: vertex coordinates are not finite (expected metres)")
    faces, texcoord = _faces(by_keyword["f"], path)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise DatasetError(
            f"{path}: face vertex indices span {faces.min() + 1}..{faces.max() + 1}, "
            f"expected 1..{len(vertices)}"
        )
    texture_path, color = _material(path, (by_keyword["mtllib"] or [None])[0])
    uv = texture = None
    if texcoord is not None and texture_path is not None:
        coords = _numbers([" ".join(c.split()[:2]) for c in by_keyword["vt"]], path, "vt", 2)
        if texcoord.min() < 0 or texcoord.max() >= len(coords):
            raise DatasetError(
                f"{path}: face texture indices span {texcoord.min() + 1}..{texcoord.max() + 1}, "
                f"expected 1..{len(coords)}"
            )
        uv = coords[texcoord].astype(np.float32)
        bgr = cv2.imread(str(texture_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DatasetError(f"{texture_path}: cannot be decoded as an image (the texture)")
        texture = np.ascontiguousarray(bgr[..., ::-1])
    return TexturedMesh(vertices=vertices, faces=faces, uv=uv, texture=texture, color=color)


def surface_grey(mesh: TexturedMesh, points: np.ndarray) -> np.ndarray:
    """The mesh's mean grey level (in [0, 1], ITU-R BT.601 luma) around each of ``points``
    (T, 3, its frame, metres): over the faces whose centroids lie nearer that point than
    any other (the point's share of the surface), or at its nearest face where none does.
    Texels are looked up at the faces' centroid texture coordinates; a mesh without a
    texture is its ``color`` everywhere."""
    if mesh.texture is None or mesh.uv is None:
        return np.full(len(points), float(mesh.color @ LUMA), dtype=np.float32)
    height, width = mesh.texture.shape[:2]
    uv = mesh.uv.mean(1) % 1.0  # (F, 2): wrapped like a repeating texture
    rows = np.clip(((1.0 - uv[:, 1]) * height).astype(np.int64), 0, height - 1)
    cols = np.clip((uv[:, 0] * width).astype(np.int64), 0, width - 1)
    face_grey = (mesh.texture[rows, cols].astype(np.float64) / 255.0) @ LUMA  # (F,)
    centroids = torch.from_numpy(mesh.vertices[mesh.faces].mean(1).astype(np.float32))
    distance = torch.cdist(centroids, torch.from_numpy(np.asarray(points, dtype=np.float32)))
    owner = distance.argmin(1).numpy()  # (F,) each face's nearest point
    total = np.bincount(owner, weights=face_grey, minlength=len(points))
    count = np.bincount(owner, minlength=len(points))
    nearest = distance.argmin(0).numpy()  # (T,) each point's nearest face
    grey = np.where(count > 0, total / np.maximum(count, 1), face_grey[nearest])
    return grey.astype(np.float32)

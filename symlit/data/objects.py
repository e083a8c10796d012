"""The object classes of a dataset: names, model points and symmetry planes.

Everything here is in the object (model) frame and independent of any frame's pose, so it
is computed once per class and cached: model points, the reflective planes of
``symmetries.txt``, each plane's circumference and which model points lie near it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from symlit.data.meshes import MESH_FILE, read_textured_mesh, surface_grey
from symlit.data.ycb import (
    MAX_PLANES,
    DatasetError,
    SymmetryAnnotation,
    read_classes,
    read_model_points,
    read_symmetries,
)
from symlit.geometry import (
    Templates,
    estimate_normals,
    near_plane_mask,
    plane_circumference,
    plane_from_normal_point,
)


@dataclass(frozen=True)
class ObjectModel:
    """One class's model, object frame.

    Attributes:
        class_id: 1-based class id.
        name: class folder name.
        points: (M, 3) float32 surface points, metres.
        plane_normals: (K, 3) unit normals of the K reflective planes (K may be 0).
        plane_points: (K, 3) a point on each plane, metres.
        center: (3,) the annotation's centre ``c``: on every plane and on the axis, metres.
        axis: (3,) unit rotation axis through ``center``, or None.
        circumference: (K,) length of each plane's cut through the surface, metres.
        near_plane: (K, M) bool, the model points within the circumference band of each plane.
    """

    class_id: int
    name: str
    points: Tensor
    plane_normals: Tensor
    plane_points: Tensor
    center: Tensor
    axis: Tensor | None
    circumference: Tensor
    near_plane: Tensor

    @property
    def num_planes(self) -> int:
        return int(self.plane_normals.shape[0])


def build_object_model(
    class_id: int,
    name: str,
    points: Tensor,
    symmetry: SymmetryAnnotation,
    circumference_band: float,
) -> ObjectModel:
    """Derive an :class:`ObjectModel` from model points and a symmetry annotation.

    Args:
        class_id: 1-based class id.
        name: class name.
        points: (M, 3) model points, metres.
        symmetry: the class's annotation.
        circumference_band: half-width of the near-plane band, metres.
    """
    normals = torch.as_tensor(symmetry.normals, dtype=torch.float32).reshape(-1, 3)
    center = torch.as_tensor(symmetry.center, dtype=torch.float32)
    plane_points = center.expand(normals.shape[0], 3).clone()
    planes = plane_from_normal_point(normals, plane_points)  # (K, 4)
    expanded = points.expand(normals.shape[0], *points.shape)
    return ObjectModel(
        class_id=class_id,
        name=name,
        points=points,
        plane_normals=normals,
        plane_points=plane_points,
        center=center,
        axis=None if symmetry.axis is None else torch.as_tensor(symmetry.axis),
        circumference=plane_circumference(expanded, planes, circumference_band),
        near_plane=near_plane_mask(expanded, planes, circumference_band),
    )


class ObjectLibrary:
    """Lazily loaded class models of a dataset in the YCB-Video layout.

    Args:
        classes_file: ``classes.txt``, one class folder name per line.
        symmetries_file: ``symmetries.txt`` with one block per class.
        models_dir: folder holding ``<class>/points.xyz``.
        circumference_band: half-width of the band of model points that defines a plane's
            cut through the surface, metres (DESIGN.md section 4).
        meshes_dir: folder holding ``<class>/textured.obj`` (:mod:`symlit.data.meshes`), the
            templates' colours; None, or a class without one: templates without colour.
    """

    def __init__(
        self,
        classes_file: str | Path,
        symmetries_file: str | Path,
        models_dir: str | Path,
        circumference_band: float,
        meshes_dir: str | Path | None = None,
    ) -> None:
        self.classes_file = Path(classes_file)
        self.meshes_dir = None if meshes_dir is None else Path(meshes_dir)
        self.symmetries_file = Path(symmetries_file)
        self.models_dir = Path(models_dir)
        self.circumference_band = circumference_band
        self.names = read_classes(self.classes_file)
        self.symmetries = read_symmetries(self.symmetries_file, num_classes=len(self.names))
        self._models: dict[int, ObjectModel] = {}
        self._points: dict[int, Tensor] = {}

    @property
    def num_classes(self) -> int:
        return len(self.names)

    def planes_per_class(self) -> list[int]:
        """The number of annotated reflective planes of each class, in class-id order
        (index 0 is class id 1)."""
        return [int(annotation.normals.shape[0]) for annotation in self.symmetries]

    def axis_per_class(self) -> list[bool]:
        """Whether each class has an annotated rotation axis, in class-id order."""
        return [annotation.axis is not None for annotation in self.symmetries]

    def check_class_id(self, class_id: int, source: str | Path) -> None:
        """Raise a :class:`DatasetError` naming ``source`` if ``class_id`` is unknown."""
        if not 1 <= class_id <= self.num_classes:
            raise DatasetError(
                f"{source}: class id {class_id} is not in {self.classes_file} "
                f"(expected 1..{self.num_classes})"
            )

    def __getitem__(self, class_id: int) -> ObjectModel:
        if class_id not in self._models:
            self.check_class_id(class_id, self.classes_file)
            self._models[class_id] = build_object_model(
                class_id,
                self.names[class_id - 1],
                self._model_points(class_id),
                self.symmetries[class_id - 1],
                self.circumference_band,
            )
        return self._models[class_id]

    def _model_points(self, class_id: int) -> Tensor:
        """(M, 3) the class's model points, read once (without deriving its model)."""
        if class_id not in self._points:
            path = self.models_dir / self.names[class_id - 1] / "points.xyz"
            self._points[class_id] = torch.from_numpy(read_model_points(path))
        return self._points[class_id]

    def sampled_points(self, count: int) -> Tensor:
        """(num_classes + 1, count, 3) ``count`` of each class's model points, model frame,
        metres: the same ones on every call (drawn with the class id as seed; repeated
        where a model has fewer). Row 0, the unknown class, is zeros."""
        points = torch.zeros(self.num_classes + 1, count, 3)
        for class_id in range(1, self.num_classes + 1):
            model_points = self._model_points(class_id)
            generator = torch.Generator().manual_seed(class_id)
            draw = torch.randperm(len(model_points), generator=generator)
            points[class_id] = model_points[draw[torch.arange(count) % len(draw)]]
        return points

    def diagonals(self) -> Tensor:
        """(num_classes + 1,) each class's bounding-box diagonal in its model frame,
        metres; row ``c`` is class id ``c`` (row 0, the unknown class, is 0)."""
        sizes = torch.zeros(self.num_classes + 1)
        for class_id in range(1, self.num_classes + 1):
            points = self._model_points(class_id)
            sizes[class_id] = (points.amax(0) - points.amin(0)).norm().float()
        return sizes

    @property
    def has_meshes(self) -> bool:
        """Whether the library has a folder of meshes (:attr:`meshes_dir`)."""
        return self.meshes_dir is not None and self.meshes_dir.is_dir()

    def surface_colours(self, points: Tensor) -> Tensor:
        """(num_classes + 1, T) the grey level of each class's textured mesh around its
        template points ``points`` (num_classes + 1, T, 3); 0.5 for row 0 and the classes
        without a mesh under :attr:`meshes_dir`."""
        colours = torch.full(points.shape[:2], 0.5)
        for class_id in range(1, self.num_classes + 1):
            folder = self.meshes_dir / self.names[class_id - 1]
            if (folder / MESH_FILE).is_file():
                mesh = read_textured_mesh(folder)
                colours[class_id] = torch.from_numpy(surface_grey(mesh, points[class_id].numpy()))
        return colours

    def templates(self, count: int, neighbours: int) -> Templates:
        """Every class's model as a registration template: row ``c`` is class id ``c``
        (row 0, the unknown class, has no planes and no axis).

        Each class keeps ``count`` of its model points (:meth:`sampled_points`), with
        normals by PCA of ``neighbours`` neighbours, oriented away from the model's
        centroid, and where the library has a folder of meshes, the grey level of the
        class's textured mesh around each (:func:`symlit.data.meshes.surface_grey`; 0.5
        where it has none).
        """
        rows = self.num_classes + 1
        points = self.sampled_points(count)
        plane_normals = torch.zeros(rows, MAX_PLANES, 3)
        plane_points = torch.zeros(rows, MAX_PLANES, 3)
        plane_mask = torch.zeros(rows, MAX_PLANES, dtype=torch.bool)
        axis_directions, axis_points = torch.zeros(rows, 3), torch.zeros(rows, 3)
        axis_mask = torch.zeros(rows, dtype=torch.bool)
        for class_id in range(1, rows):
            annotation = self.symmetries[class_id - 1]
            if annotation.axis is not None:
                axis_directions[class_id] = torch.as_tensor(annotation.axis).float()
                axis_points[class_id] = torch.as_tensor(annotation.center).float()
                axis_mask[class_id] = True
            normals = torch.as_tensor(annotation.normals, dtype=torch.float32).reshape(-1, 3)
            planes = len(normals)
            plane_normals[class_id, :planes] = normals
            plane_points[class_id, :planes] = torch.as_tensor(annotation.center).float()
            plane_mask[class_id, :planes] = True
        normals = estimate_normals(points, min(neighbours, count - 1))[0]
        outward = ((points - points.mean(dim=1, keepdim=True)) * normals).sum(-1, keepdim=True)
        return Templates(
            points=points,
            normals=torch.where(outward >= 0, normals, -normals),
            colours=None if not self.has_meshes else self.surface_colours(points),
            plane_normals=plane_normals,
            plane_points=plane_points,
            plane_mask=plane_mask,
            axis_directions=axis_directions,
            axis_points=axis_points,
            axis_mask=axis_mask,
        )

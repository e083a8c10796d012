"""Class templates: each class's model points with their normals, annotated planes and axis
and surface colours, and the grid that answers their nearest-neighbour queries
(:func:`symlit.geometry.registration.fit_template` registers them). Model frame, metres.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields

import torch
from torch import Tensor

#: The model points' nearest neighbours whose distances :class:`ModelGrid` keeps.
SPACING_NEIGHBOURS = 8


@dataclass(frozen=True)
class ModelGrid:
    """The nearest model points of every cell of a cube around each model (``R`` rows):
    a nearest-neighbour query is one cell lookup and ``K`` distances.

    The tables hold ``C`` models (e.g. one per class) and row ``r`` looks up table row
    ``table_rows[r]``: picking rows (:meth:`rows`, e.g. one per object of a batch) copies
    no table.

    Attributes:
        origin: (R, 3) the corner of cell (0, 0, 0), model frame, metres.
        cell: (R,) the cells' side, metres.
        index: (C, G, G, G, K) int32, the ``K`` model points nearest each cell's centre,
            nearest first.
        candidates: (C, G, G, G, 4, K) those points' x, y, z (metres) and squared norm,
            coordinate by coordinate: one row lookup gives a query all it needs.
        table_rows: (R,) int64, each row's table row.
        spacing: (C, T, S) each model point's distances to its ``S`` nearest other model
            points, nearest first, metres: how sparsely the model is sampled around it.
    """

    origin: Tensor
    cell: Tensor
    index: Tensor
    candidates: Tensor
    table_rows: Tensor
    spacing: Tensor

    @property
    def cells(self) -> int:
        """``G``, the cells along each side."""
        return self.index.shape[1]

    @property
    def neighbours(self) -> int:
        """``K``, the model points kept per cell."""
        return self.index.shape[-1]

    def rows(self, index: Tensor) -> ModelGrid:
        return ModelGrid(
            self.origin[index],
            self.cell[index],
            self.index,
            self.candidates,
            self.table_rows[index],
            self.spacing,
        )


def model_grid(points: Tensor, cells: int, neighbours: int) -> ModelGrid:
    """The :class:`ModelGrid` of models ``points`` (R, T, 3): ``cells`` cells along each side
    of a cube one cell wider on each side than the model's bounding box's longest side."""
    low, high = points.amin(1), points.amax(1)
    cell = ((high - low).amax(-1) / max(cells - 2, 1)).clamp_min(1e-6)
    origin = (low + high) / 2 - cell[:, None] * (cells / 2)
    steps = torch.arange(cells, dtype=points.dtype, device=points.device) + 0.5
    lattice = torch.stack(torch.meshgrid(steps, steps, steps, indexing="ij"), dim=-1)
    keep = min(neighbours, points.shape[1])
    index, spacing = [], []
    others = min(SPACING_NEIGHBOURS, points.shape[1] - 1)
    for row_points, row_origin, row_cell in zip(points, origin, cell, strict=True):
        centres = (row_origin + lattice * row_cell).reshape(-1, 3)
        nearest = torch.cdist(centres, row_points).topk(keep, dim=-1, largest=False).indices
        index.append(nearest.reshape(cells, cells, cells, keep).to(torch.int32))
        pairs = torch.cdist(row_points, row_points)
        spacing.append(pairs.topk(others + 1, dim=-1, largest=False).values[:, 1:])
    index, spacing = torch.stack(index), torch.stack(spacing)
    table_rows = torch.arange(len(points), device=points.device)  # one table row per model
    table = torch.cat([points, points.square().sum(-1, keepdim=True)], dim=-1)  # (R, T, 4)
    rows = table_rows[:, None, None, None, None]
    candidates = table[rows, index.long()].movedim(-1, -2)  # (R, G, G, G, 4, K)
    return ModelGrid(origin, cell, index, candidates.contiguous(), table_rows, spacing)


@dataclass(frozen=True)
class Templates:
    """Model points and annotated reflective planes, model frame, one row per class or
    per object (``R`` rows; :meth:`rows` picks them).

    Attributes:
        points: (R, T, 3) model points, metres.
        normals: (R, T, 3) their outward unit normals.
        plane_normals: (R, K, 3) unit normals of the annotated planes.
        plane_points: (R, K, 3) a point on each, metres.
        plane_mask: (R, K) bool, the real planes (a row without planes has none).
        axis_directions: (R, 3) unit direction of the annotated rotation axis.
        axis_points: (R, 3) a point on it, metres.
        axis_mask: (R,) bool, the rows with an axis. The three are None where the axes
            are not known (templates stored before they held them).
        colours: (R, T) the surface's grey level (in [0, 1]) around each model point, from
            the class's textured mesh (constant where it has none), or None.
        grid: the points' nearest-neighbour grid (:meth:`with_grid`), or None. Derived
            from the points, so not part of :meth:`state`.
    """

    points: Tensor
    normals: Tensor
    plane_normals: Tensor
    plane_points: Tensor
    plane_mask: Tensor
    axis_directions: Tensor | None = None
    axis_points: Tensor | None = None
    axis_mask: Tensor | None = None
    colours: Tensor | None = None
    grid: ModelGrid | None = None

    @classmethod
    def from_state(cls, state: Mapping[str, Tensor]) -> Templates:
        """Templates from their :meth:`state` read back (a checkpoint's), each tensor's
        shape and values checked: a ValueError names the first that does not fit."""
        required = {"points", "normals", "plane_normals", "plane_points", "plane_mask"}
        stored = {field.name for field in fields(cls)} - {"grid"}
        unknown, missing = sorted(set(state) - stored), sorted(required - set(state))
        if unknown or missing:
            raise ValueError(
                f"class_templates: fields {unknown or missing} "
                f"{'unknown' if unknown else 'missing'} (expected those of Templates.state)"
            )
        points, mask = state["points"], state["plane_mask"]
        if points.dim() != 3 or points.shape[-1] != 3 or mask.dim() != 2:
            raise ValueError(
                f"class_templates: points {tuple(points.shape)} and plane_mask "
                f"{tuple(mask.shape)}, expected (R, T, 3) and (R, K)"
            )
        (rows, count, _), planes = points.shape, mask.shape[1]
        expected = {
            "normals": (rows, count, 3),
            "plane_normals": (rows, planes, 3),
            "plane_points": (rows, planes, 3),
            "axis_directions": (rows, 3),
            "axis_points": (rows, 3),
            "axis_mask": (rows,),
            "colours": (rows, count),
        }
        for name, value in state.items():
            if name in expected and tuple(value.shape) != expected[name]:
                raise ValueError(
                    f"class_templates.{name}: shape {tuple(value.shape)}, "
                    f"expected {expected[name]} (points {tuple(points.shape)})"
                )
            if value.is_floating_point() and not bool(torch.isfinite(value).all()):
                raise ValueError(f"class_templates.{name}: values that are not finite")
        return cls(**state)

    def rows(self, index: Tensor) -> Templates:
        """The rows ``index`` (any shape of int64 indices, e.g. (B,) class ids)."""
        index = index.to(self.points.device)
        grid = None if self.grid is None else self.grid.rows(index)
        return Templates(**{name: value[index] for name, value in self.state().items()}, grid=grid)

    def to(self, device: torch.device | str, dtype: torch.dtype | None = None) -> Templates:
        """On ``device``, the floating-point tensors in ``dtype`` (where given)."""

        def moved(value: Tensor) -> Tensor:
            cast = dtype if dtype is not None and value.is_floating_point() else None
            return value.to(device, cast)

        grid = self.grid
        if grid is not None:  # integer tables keep their dtype: moved casts floats only
            grid = ModelGrid(
                **{field.name: moved(getattr(grid, field.name)) for field in fields(grid)}
            )
        return Templates(**{name: moved(value) for name, value in self.state().items()}, grid=grid)

    def with_grid(self, cells: int, neighbours: int) -> Templates:
        """These templates with a :class:`ModelGrid` of ``cells`` and ``neighbours`` (at
        most the model's point count; the same object where they have that grid already)."""
        grid = self.grid
        wanted = (cells, min(neighbours, self.points.shape[1]))
        if grid is not None and (grid.cells, grid.neighbours) == wanted:
            return self
        return Templates(**self.state(), grid=model_grid(self.points, cells, neighbours))

    def state(self) -> dict[str, Tensor]:
        """The tensors by field name, without the grid, the axes and colours only where
        known (stored in checkpoints; ``Templates(**state)``)."""
        values = {field.name: getattr(self, field.name) for field in fields(self)}
        return {
            name: value for name, value in values.items() if name != "grid" and value is not None
        }

    def holds(self, state: dict[str, Tensor]) -> bool:
        """Whether these templates are ``state`` (:meth:`state`, e.g. from a checkpoint),
        tensor for tensor on any device."""
        own = self.state()
        return own.keys() == state.keys() and all(
            torch.equal(own[name].cpu(), state[name].cpu()) for name in own
        )

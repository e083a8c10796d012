"""How well planes found on complete models (`symlit.data.bop.model_planes`, for BOP
datasets without a reflective-plane annotation) agree with an annotation.

    python benchmarks/model_planes.py [--root ../shared/ycb] [--tolerance 2.0] [--angle 10]

Per class of ``ROOT/classes.txt``: the annotated planes found again (a found normal within
``--angle`` degrees) and the largest offset between such an annotated plane and the model's
own mirror plane (the annotation's plane may pass beside the model's symmetry: then a
detector that finds the symmetry misses the annotation by that much), the planes found
that the annotation lacks, and for classes with a rotation axis the found planes that
contain it (planes of a surface of revolution, implied by its axis).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from symlit.data.bop_planes import model_planes
from symlit.data.ycb import read_classes, read_model_points, read_symmetries


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("../shared/ycb"))
    parser.add_argument("--tolerance", type=float, default=1.5)
    parser.add_argument("--angle", type=float, default=10.0)
    args = parser.parse_args()
    names = read_classes(args.root / "classes.txt")
    annotation = read_symmetries(args.root / "symmetries.txt", len(names))
    cosine = np.cos(np.radians(args.angle))
    totals = np.zeros(4, dtype=int)
    for name, symmetry in zip(names, annotation, strict=True):
        points = read_model_points(args.root / "models" / name / "points.xyz")
        found_planes = model_planes(points.astype(np.float64), args.tolerance)
        found = found_planes.normals
        truth = np.asarray(symmetry.normals).reshape(-1, 3)
        # An annotated plane's offset from the found plane nearest its normal, at the centres.
        gap = np.asarray(found_planes.center) - np.asarray(symmetry.center)
        offsets = [
            abs(float(t @ gap)) for t in truth if len(found) and np.abs(found @ t).max() >= cosine
        ]
        axis = symmetry.axis
        # Planes that contain the axis: their normals are perpendicular to it.
        sine = np.sin(np.radians(args.angle))
        contains = np.array([axis is not None and abs(n @ axis) < sine for n in found], bool)
        through_axis, others = found[contains], found[~contains]
        recovered = sum(len(others) > 0 and np.abs(others @ t).max() >= cosine for t in truth)
        extra = sum(len(truth) == 0 or np.abs(truth @ n).max() < cosine for n in others)
        totals += [len(truth), recovered, extra, len(through_axis)]
        print(
            f"{name:24s} annotated {len(truth)}, found again {recovered}"
            + (f" (offset up to {1000 * max(offsets):.1f} mm)" if offsets else "")
            + f", extra {extra}, through its axis {len(through_axis)}"
        )
    print(
        f"all: {totals[1]} of {totals[0]} annotated planes found again, {totals[2]} extra, "
        f"{totals[3]} through an axis (tolerance {args.tolerance} x spacing, {args.angle} deg)"
    )


if __name__ == "__main__":
    main()

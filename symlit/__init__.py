"""symlit: reflective symmetry detection in occluded RGB-D point clouds.

``from symlit import Detector`` (:mod:`symlit.detector`) is the detector from Python.
"""

from typing import Any

from symlit.resolvers import register_resolvers

__version__ = "0.1.0"

register_resolvers()


def __getattr__(name: str) -> Any:
    # Imported on first use: ``import symlit`` stays light for the renderer's workers.
    if name == "Detector":
        from symlit.detector import Detector

        return Detector
    raise AttributeError(f"module 'symlit' has no attribute {name!r}")

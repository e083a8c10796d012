"""symlit: reflective symmetry detection in occluded RGB-D point clouds."""

__version__ = "0.1.0"

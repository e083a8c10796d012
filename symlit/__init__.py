"""symlit: reflective symmetry detection in occluded RGB-D point clouds."""

from symlit.resolvers import register_resolvers

__version__ = "0.1.0"

register_resolvers()

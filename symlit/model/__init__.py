"""The network (colour CNN + PointNet, point-wise heads) and its training module."""

from symlit.model.cnn import PSPEmbedding
from symlit.model.module import SymmetryModule
from symlit.model.network import SymmetryNet

__all__ = ["PSPEmbedding", "SymmetryModule", "SymmetryNet"]

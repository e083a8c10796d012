"""Synthetic occluded RGB-D scenes with known symmetry planes, in the YCB-Video layout."""

from symlit.synth.generate import generate_dataset
from symlit.synth.scene import SceneConfig

__all__ = ["SceneConfig", "generate_dataset"]

"""Synthetic occluded RGB-D scenes with known symmetry planes, in the YCB-Video layout."""

from collections.abc import Mapping
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from symlit.synth.generate import generate_dataset
from symlit.synth.scene import SceneConfig

__all__ = ["SceneConfig", "generate_dataset", "scene_config"]


def scene_config(values: Mapping[str, Any]) -> SceneConfig:
    """A :class:`SceneConfig` from a mapping (e.g. Hydra's ``scene`` node); lists -> tuples."""
    if isinstance(values, DictConfig):
        values = OmegaConf.to_container(values, resolve=True)
    return SceneConfig(
        **{
            key: tuple(value) if isinstance(value, list | tuple | ListConfig) else value
            for key, value in values.items()
        }
    )

"""Loading the networks that ``symlit.train`` wrote."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import hydra
import torch

from symlit.data.ycb import DatasetError
from symlit.model.module import SymmetryModule

log = logging.getLogger(__name__)


def load_module(
    ckpt_path: str | Path, device: torch.device | str = "cpu"
) -> tuple[SymmetryModule, dict[str, Any]]:
    """Rebuild a trained module from a checkpoint written by ``symlit.train``.

    Returns:
        the module (eval mode, on ``device``) and the sample settings it was trained with
        (``num_points``, ``crop_size``; empty for older checkpoints).
    """
    path = Path(ckpt_path)
    if not path.is_file():
        raise DatasetError(f"{path}: checkpoint not found")
    checkpoint = torch.load(path, map_location=device, weights_only=True)
    config = checkpoint.get("model_config")
    if config is None:
        raise DatasetError(f"{path}: no 'model_config' (expected a checkpoint of symlit.train)")
    module: SymmetryModule = hydra.utils.instantiate(config)
    module.load_state_dict(checkpoint["state_dict"])
    module.stage = checkpoint.get("stage", 1)
    module.planes_per_class = checkpoint.get("planes_per_class")
    if module.planes_per_class is None:
        log.info("%s holds no planes_per_class: the verification runs without a class prior", path)
    return module.to(device).eval(), checkpoint.get("input_config") or {}

"""Loading the networks that ``symlit.train`` wrote, and the model shipped with symlit."""

from __future__ import annotations

import hashlib
import logging
import os
from importlib import resources
from pathlib import Path
from typing import Any

import hydra
import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from symlit.errors import DatasetError
from symlit.geometry import Templates
from symlit.model.module import CHECKPOINT_FORMAT, SymmetryModule

#: The ``ckpt_path`` that names the model shipped in the package (docs/model_card.md).
SHIPPED = "default"
#: What a shipped (exported) checkpoint keeps of a training checkpoint.
EXPORTED_KEYS = (
    "state_dict",
    "model_config",
    "input_config",
    "holdout_classes",
    "class_names",
    "planes_per_class",
    "class_templates",
    "stage",
    "epoch",
    "global_step",
    "pytorch-lightning_version",
)

log = logging.getLogger(__name__)

#: What a ``model_config`` key meant in checkpoints written before the key existed: the
#: network and training system of those versions (the paper's network; no axes, no
#: proposals). Only keys missing from a stored config are filled; ``conf/model/`` holds
#: today's values.
LEGACY_MODEL_DEFAULTS: dict[str, Any] = {
    "pos_weight": None,
    "focal_gamma": 0.0,
    "slab_weight": 0.0,
    "slab_bandwidth": 0.002,
    "slab_separation": 0.01,
    "slab_vote_distance": 0.6,
    "scheduler": None,
    "image_log_points": 1000,
    "pr_batches": None,
    "compile_network": False,
    "axes": False,
    "axis_weight": 0.0,
    "axis_offset_scale": 0.01,
    "net": {
        "point_widths": [64, 128, 512, 1024],
        "head_widths": [640, 256, 128],
        "per_class_heads": True,
        "class_embedding": 0,
        "neighbours": 0,
        "use_color": True,
        "principal_axes": False,
        "length_unit": 1.0,
        "plane_proposals": 0,
        "global_pool": "mean",
        "batch_norm": False,
        "axes": False,
    },
}


def with_legacy_defaults(config: dict[str, Any]) -> dict[str, Any]:
    """A stored ``model_config`` with the keys it lacks set to :data:`LEGACY_MODEL_DEFAULTS`
    (a new dict; the keys it has are kept)."""
    legacy = LEGACY_MODEL_DEFAULTS
    net = {**legacy["net"], **config.get("net", {})}
    return {**{key: value for key, value in legacy.items() if key != "net"}, **config, "net": net}


def shipped_checkpoint() -> Path:
    """The model shipped with the package (``symlit/pretrained/ycb.ckpt``)."""
    return Path(str(resources.files("symlit.pretrained") / "ycb.ckpt"))


def checkpoint_path(ckpt_path: str | Path) -> Path:
    """The file of a ``ckpt_path`` setting: ``default`` is the shipped model."""
    return shipped_checkpoint() if str(ckpt_path) == SHIPPED else Path(ckpt_path).expanduser()


def read_checkpoint(path: str | Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    """A checkpoint written by ``symlit.train`` (or ``default``, the shipped model), opened
    safely (``weights_only``).

    Raises:
        DatasetError: naming the file when it is missing, empty, truncated, not a
            checkpoint, of a newer format, or lacks the state dict.
    """
    path = checkpoint_path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: checkpoint not found")
    if path.stat().st_size == 0:
        raise DatasetError(f"{path}: the checkpoint file is empty")
    try:
        checkpoint = torch.load(path, map_location=device, weights_only=True)
    except Exception as error:  # torch raises several types for damaged files
        # torch's own message can advise weights_only=False: not for files of unknown origin.
        raise DatasetError(
            f"{path}: cannot be read as a checkpoint of symlit.train (truncated, or another "
            f"format; {type(error).__name__})"
        ) from error
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise DatasetError(f"{path}: no 'state_dict' (expected a checkpoint of symlit.train)")
    version = checkpoint.get("symlit_format", 1)
    if not isinstance(version, int) or version > CHECKPOINT_FORMAT:
        raise DatasetError(
            f"{path}: checkpoint format {version!r}, written by a newer symlit (this one reads "
            f"formats up to {CHECKPOINT_FORMAT}: upgrade symlit)"
        )
    return checkpoint


def previous_checkpoint(path: str | Path) -> Path:
    """Where :class:`SafeCheckpointIO` keeps the save before ``path``'s last one
    (``last.ckpt`` -> ``last.prev.ckpt``)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


class SafeCheckpointIO(TorchCheckpointIO):
    """Lightning's checkpoint writer, with a save that cannot leave a checkpoint half
    written: each save goes to a temporary file beside the target, is flushed to disk,
    and only then takes the target's name; the target's previous save is kept as
    :func:`previous_checkpoint` until the next save is complete."""

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | Path, storage_options: Any | None = None
    ) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} takes no storage_options")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
        try:
            with partial.open("wb") as stream:
                torch.save(checkpoint, stream)
                stream.flush()
                os.fsync(stream.fileno())
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
        if path.exists():
            path.replace(previous_checkpoint(path))
        partial.replace(path)

    def remove_checkpoint(self, path: str | Path) -> None:
        super().remove_checkpoint(path)
        previous_checkpoint(path).unlink(missing_ok=True)


def read_resumable(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """The checkpoint to resume from at ``path``, or, where it cannot be read (cut short,
    deleted), the save before it (:func:`previous_checkpoint`), saying so.

    Returns:
        the file read and its checkpoint.

    Raises:
        DatasetError: naming ``path`` when neither can be read.
    """
    path = Path(path)
    try:
        return path, read_checkpoint(path)
    except DatasetError as error:
        previous = previous_checkpoint(path)
        try:
            checkpoint = read_checkpoint(previous)
        except DatasetError:
            raise error from None
        log.warning("%s; resuming from %s, the save before it", error, previous)
        return previous, checkpoint


def export_checkpoint(
    source: str | Path,
    out: str | Path,
    templates: Templates | None = None,
    input_settings: dict[str, Any] | None = None,
    **provenance: Any,
) -> dict[str, Any]:
    """Write the parts of a training checkpoint that detection needs (no optimizer or loop
    state) to ``out``, with ``provenance`` (command, commit, ...) and the source's SHA-256;
    written to a temporary file and renamed, so ``out`` is never half written. ``templates``
    (one row per class id) replace the checkpoint's class templates; ``input_settings``
    (e.g. ``{"depth_gap": 0.01}``, a sample setting it was trained with but did not store)
    are added to its ``input_config``.

    Returns:
        the exported dict.
    """
    checkpoint = read_checkpoint(source)
    exported = {key: checkpoint[key] for key in EXPORTED_KEYS if key in checkpoint}
    if templates is not None:
        exported["class_templates"] = {
            name: value.cpu() for name, value in templates.state().items()
        }
    if input_settings:
        exported["input_config"] = {**(exported.get("input_config") or {}), **input_settings}
    exported["symlit_format"] = CHECKPOINT_FORMAT
    digest = hashlib.sha256(checkpoint_path(source).read_bytes()).hexdigest()
    exported["provenance"] = {**provenance, "source_sha256": digest}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(f".{out.name}.partial-{os.getpid()}")
    torch.save(exported, partial)
    partial.replace(out)
    return exported


def load_module(
    ckpt_path: str | Path, device: torch.device | str = "cpu"
) -> tuple[SymmetryModule, dict[str, Any]]:
    """Rebuild a trained module from a checkpoint written by ``symlit.train``.

    Returns:
        the module (eval mode, on ``device``) and the sample settings it was trained with
        (``num_points``, ``crop_size``; empty for older checkpoints).
    """
    path = checkpoint_path(ckpt_path)
    checkpoint = read_checkpoint(path, device)
    config = checkpoint.get("model_config")
    if config is None:
        raise DatasetError(f"{path}: no 'model_config' (expected a checkpoint of symlit.train)")
    try:
        module: SymmetryModule = hydra.utils.instantiate(with_legacy_defaults(config))
        module.load_state_dict(checkpoint["state_dict"])
    except Exception as error:  # an unknown network class, or weights of another shape
        raise DatasetError(
            f"{path}: its weights do not fit the network its model_config describes "
            f"(another symlit version's checkpoint?): {str(error).splitlines()[0][:200]}"
        ) from error
    try:
        module.on_load_checkpoint(checkpoint)
    except ValueError as error:  # class templates of the wrong shape, or not finite
        raise DatasetError(f"{path}: {error}") from error
    priors = {
        "class_names": module.class_names,
        "planes_per_class": module.planes_per_class,
        "class_templates": module.class_templates,
    }
    missing = [name for name, value in priors.items() if value is None]
    if missing:
        log.info(
            "%s holds no %s (symlit.evaluate takes the class priors from the split's classes)",
            path,
            ", ".join(missing),
        )
    return module.to(device).eval(), checkpoint.get("input_config") or {}

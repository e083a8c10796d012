"""Train the symmetry detector.

    python -m symlit.train [experiment=stage1|stage2] [data=synth|ycb] [data.root=DIR] \
        [model=small|densefusion] [trainer.max_epochs=N] [key=value ...]

Writes, in the run folder (``outputs/<task>/runs/<time>``): TensorBoard logs, checkpoints
(``checkpoints/last.ckpt``, rewritten after every validation and every 100 steps, and
``checkpoints/best.ckpt``), and ``metrics.json`` with the best checkpoint's validation
metrics. ``ckpt_path=RUN/checkpoints/last.ckpt`` resumes a run where it stopped, inside
an epoch too (the same batches as uninterrupted); its checkpoints and TensorBoard logs
go on in RUN, its ``metrics.json`` (with ``resumed_from``) in the new run folder.
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import Any

import hydra
import lightning as L
from hydra.core.hydra_config import HydraConfig
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig, OmegaConf

from symlit.callbacks import StageSwitch
from symlit.checkpoints import read_checkpoint, read_resumable
from symlit.errors import (
    ConfigError,
    DatasetError,
    exit_on_bad_input,
    instantiate,
    is_integer,
    require,
)
from symlit.paths import CONFIG_PATH

log = logging.getLogger(__name__)


def check_run_config(cfg: DictConfig) -> None:
    """Raise a :class:`ConfigError` naming the key when the run cannot train anything."""
    steps = cfg.trainer.get("max_steps", -1)
    if is_integer(steps) and steps > 0:
        return
    epochs = cfg.trainer.get("max_epochs")
    require(
        is_integer(epochs) and epochs >= 1,
        "trainer.max_epochs",
        epochs,
        "an integer >= 1 (or trainer.max_steps > 0)",
    )


def check_finite(metrics: dict[str, float], checkpoint: str | None) -> None:
    """Raise a :class:`ConfigError` naming the non-finite validation figures: a run whose
    losses diverged writes no ``metrics.json`` and exits with an error, not 0."""
    bad = {key: value for key, value in metrics.items() if not math.isfinite(value)}
    if bad:
        names = ", ".join(f"{key} = {value}" for key, value in sorted(bad.items()))
        raise ConfigError(
            f"validation of {checkpoint or 'the last weights'}: {names} (expected finite "
            "figures; the training diverged: lower model.optimizer.lr or check the data); "
            "metrics.json not written"
        )


def check_resumable(checkpoint: dict[str, Any], cfg: DictConfig) -> None:
    """Raise a :class:`ConfigError` when the checkpoint's run has already trained all of
    ``trainer.max_epochs`` (resuming it would train nothing)."""
    progress = checkpoint.get("loops", {}).get("fit_loop", {}).get("epoch_progress", {})
    done = progress.get("current", {}).get("processed", 0)
    epochs, steps = cfg.trainer.get("max_epochs"), cfg.trainer.get("max_steps", -1)
    if (steps is None or steps < 0) and is_integer(epochs) and done >= epochs:
        raise ConfigError(
            f"ckpt_path={cfg.ckpt_path}: its run finished all {done} of trainer.max_epochs = "
            f"{epochs} epochs; nothing to resume (raise trainer.max_epochs to train on)"
        )


def train(cfg: DictConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """Instantiate everything from ``cfg``, fit, validate the best checkpoint.

    Returns:
        the metrics written to ``metrics.json`` and the objects (datamodule, model, trainer).
    """
    check_run_config(cfg)
    # Damaged checkpoints are named before any data is rendered or prepared.
    init_state = read_checkpoint(cfg.init_from) if cfg.init_from else None
    resume_dir, resume_from = None, None
    if cfg.ckpt_path:
        resume_from, state = read_resumable(cfg.ckpt_path)
        check_resumable(state, cfg)
        # The resumed run's checkpoints go on in its own folder: its best score and best
        # checkpoint carry on (a new folder would make Lightning drop them).
        resume_dir = resume_from.resolve().parent
        log.info("resuming %s: checkpoints continue in %s", resume_from, resume_dir)
    L.seed_everything(cfg.seed, workers=True)
    datamodule = instantiate(cfg.data)
    model = instantiate(
        cfg.model,
        pr_metric=instantiate(cfg.metric),
        inference=instantiate(cfg.inference),
    )
    model.model_config = OmegaConf.to_container(cfg.model, resolve=True)
    model.input_config = {"num_points": cfg.data.num_points, "crop_size": cfg.data.crop_size}
    if cfg.data.get("depth_gap") is not None:  # its samples' points: evaluated the same way
        model.input_config["depth_gap"] = cfg.data.depth_gap
    model.holdout_classes = list(cfg.data.get("holdout_classes") or [])
    if init_state is not None:
        model.load_state_dict(init_state["state_dict"])
        log.info("initialised weights from %s", cfg.init_from)
    callbacks = [
        instantiate(c, dirpath=str(resume_dir))
        if resume_dir is not None and str(c.get("_target_", "")).endswith("ModelCheckpoint")
        else instantiate(c)
        for c in cfg.callbacks.values()
    ]
    logger_dir = {}
    run_logs = cfg.logger is not None and "save_dir" in cfg.logger
    if resume_dir is not None and resume_dir.name == "checkpoints" and run_logs:
        # The resumed run's curves go on in the run's own logs (its checkpoints' folder).
        logger_dir = {"save_dir": str(resume_dir.parent)}
    logger = instantiate(cfg.logger, **logger_dir)
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=logger)
    trainer.fit(model, datamodule=datamodule, ckpt_path=resume_from)

    checkpoint = next(
        (c for c in callbacks if isinstance(c, ModelCheckpoint) and c.monitor is not None), None
    )
    switch = next((c for c in callbacks if isinstance(c, StageSwitch)), None)
    best = checkpoint.best_model_path if checkpoint is not None else ""
    # The run's switch step: validating the best checkpoint restores the callback's state
    # as it was then (before the switch, if the best checkpoint is from stage one).
    switch_step = None if switch is None else switch.switched_at_step
    results = trainer.validate(model, datamodule=datamodule, ckpt_path=best or None)
    metrics: dict[str, Any] = {key: float(value) for key, value in results[0].items()}
    check_finite(metrics, str(resume_from or best))
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    metrics["stage_switch_step"] = switch_step
    # Relative to the run folder, so that a moved or copied run stays valid (a resumed run's
    # checkpoints are in the folder of the run it resumed: "../<run>/checkpoints/...").
    metrics["best_ckpt"] = (
        os.path.relpath(Path(best).resolve(), run_dir.resolve()) if best else None
    )
    metrics["resumed_from"] = str(resume_from.resolve()) if resume_from else None
    metrics["global_step"] = trainer.global_step
    if trainer.is_global_zero:
        (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        log.info("metrics: %s", json.dumps(metrics))
    return metrics, {"datamodule": datamodule, "model": model, "trainer": trainer}


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def main(cfg: DictConfig) -> float | None:
    # Only symlit's own input errors: a ValueError from deep inside training keeps its traceback.
    metrics, _ = exit_on_bad_input(lambda: train(cfg), (DatasetError, ConfigError))
    return metrics.get("val/quality")  # the value a sweeper optimises


if __name__ == "__main__":
    main()

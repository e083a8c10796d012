"""`StageSwitch`: move training from stage one (on-plane only) to stage two (+ normals).

The paper starts stage two "when we ascertain the stability of point predictions". Here
that is a rule on a monitored, logged metric (by default the validation on-plane AUROC),
checked after every validation:

- ``mode="stable"``: switch once the metric has reached ``min_value`` and has not improved
  by more than ``min_delta`` over the last ``patience`` checks, or after ``max_epochs``
  (fractions allowed: 0.5 is halfway through the first epoch) at the latest;
- ``mode="epoch"`` / ``mode="step"``: switch at a fixed epoch or global step.

The stage lives in the LightningModule (``pl_module.stage``); the callback's state (stage,
history, the step it switched at) is saved in checkpoints and restored on resume.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import ProgressBar

from symlit.errors import ConfigError
from symlit.progress import ProgressLog

log = logging.getLogger(__name__)


class StageSwitch(L.Callback):
    """Switch ``pl_module.stage`` from 1 to 2 when the criterion holds.

    Args:
        mode: ``stable``, ``epoch`` or ``step``.
        monitor: logged metric watched in ``stable`` mode.
        higher_is_better: direction of improvement of ``monitor``.
        min_value: the metric must be at least this good before switching.
        min_delta: smallest change that counts as improvement.
        patience: checks without improvement that make the metric stable.
        max_epochs: in ``stable`` mode, switch after this many epochs at the latest (a
            fraction counts training batches; None: never).
        switch_epoch: epoch to switch at in ``epoch`` mode.
        switch_step: global step to switch at in ``step`` mode.
        start_stage: 1 (two-stage schedule) or 2 (start with normals, e.g. from a stage-one
            checkpoint).
        final_stage: 1 trains stage one only (the switch never fires).
        strict: in ``stable`` mode, stop the run with a :class:`ConfigError` when
            ``monitor`` was not logged by a validation (False: warn and go on).

    Every decision is taken by all ranks together: stage two starts on every rank as
    soon as one rank's criterion holds (as Lightning's ``EarlyStopping`` stops).

    The values come from ``conf/callbacks/stage_switch.yaml``; none is defaulted here.
    """

    def __init__(
        self,
        *,
        mode: str,
        monitor: str,
        higher_is_better: bool,
        min_value: float,
        min_delta: float,
        patience: int,
        max_epochs: float | None,
        switch_epoch: int | None,
        switch_step: int | None,
        start_stage: int,
        final_stage: int,
        strict: bool,
    ) -> None:
        if mode not in ("stable", "epoch", "step"):
            raise ValueError(f"StageSwitch mode must be stable, epoch or step, got {mode!r}")
        if mode == "epoch" and switch_epoch is None:
            raise ValueError("StageSwitch mode=epoch needs switch_epoch")
        if mode == "step" and switch_step is None:
            raise ValueError("StageSwitch mode=step needs switch_step")
        self.mode = mode
        self.monitor = monitor
        self.sign = 1.0 if higher_is_better else -1.0
        self.min_value = min_value
        self.min_delta = min_delta
        self.patience = patience
        self.max_epochs = max_epochs
        self.switch_epoch = switch_epoch
        self.switch_step = switch_step
        self.final_stage = final_stage
        self.strict = strict
        self.stage = start_stage
        self.switched_at_step: int | None = None
        self.history: list[float] = []

    # --- the criterion, testable without a trainer ---------------------------------------

    def is_stable(self) -> bool:
        """Whether the monitored history satisfies the ``stable`` rule."""
        if len(self.history) <= self.patience:
            return False
        latest = self.sign * self.history[-1]
        if latest < self.sign * self.min_value:
            return False
        best_before = max(self.sign * v for v in self.history[: -self.patience])
        best_recent = max(self.sign * v for v in self.history[-self.patience :])
        return best_recent - best_before <= self.min_delta

    # --- Lightning hooks -----------------------------------------------------------------

    def _apply(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        pl_module.stage = self.stage

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._apply(trainer, pl_module)

    def _switch(self, trainer: L.Trainer, pl_module: L.LightningModule, why: str) -> None:
        self.stage = 2
        self.switched_at_step = trainer.global_step
        self._apply(trainer, pl_module)
        log.info(
            "stage two starts at step %d, epoch %d (%s)",
            trainer.global_step,
            trainer.current_epoch,
            why,
        )

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self.stage >= self.final_stage:
            return
        if self.mode == "step" and trainer.global_step >= self.switch_step:
            self._switch(trainer, pl_module, f"step {self.switch_step} reached")
        elif self.mode == "stable" and self.max_epochs is not None:
            per_epoch = trainer.num_training_batches
            fraction = batch_idx / per_epoch if math.isfinite(per_epoch) and per_epoch else 0.0
            if trainer.current_epoch + fraction >= self.max_epochs:
                self._switch(trainer, pl_module, f"no stability after {self.max_epochs} epochs")

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        if (
            self.mode == "epoch"
            and self.stage < self.final_stage
            and trainer.current_epoch >= self.switch_epoch
        ):
            self._switch(trainer, pl_module, f"epoch {self.switch_epoch} reached")

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or self.mode != "stable" or self.stage >= self.final_stage:
            return
        value = trainer.callback_metrics.get(self.monitor)
        if value is None:
            logged = ", ".join(sorted(trainer.callback_metrics)) or "none"
            message = (
                "callbacks.stage_switch.monitor: expected a metric the validation logs "
                f"({logged}), got {self.monitor!r}"
            )
            if self.strict:
                raise ConfigError(message)
            log.warning("StageSwitch: %s; cannot judge stability", message)
            stable = False
        else:
            self.history.append(float(value))
            stable = self.is_stable()
        # Every rank switches when one does (the stage must agree for the gradients).
        if trainer.strategy.reduce_boolean_decision(stable, all=False):
            why = f"stable at {float(value):.4f}" if stable else "stable on another rank"
            self._switch(trainer, pl_module, f"{self.monitor} {why}")

    def state_dict(self) -> dict[str, Any]:
        return {
            "stage": self.stage,
            "switched_at_step": self.switched_at_step,
            "history": list(self.history),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.stage = state_dict["stage"]
        self.switched_at_step = state_dict["switched_at_step"]
        self.history = list(state_dict["history"])


class EpochLog(ProgressBar):
    """Progress without a terminal: a line now and then within each training epoch and
    prediction (:class:`symlit.progress.ProgressLog`), and one per epoch with the logged
    metrics.

    A :class:`ProgressBar`, so that Lightning adds no bar of its own.
    """

    def __init__(self) -> None:
        super().__init__()
        self._enabled = True
        self._log: ProgressLog | None = None

    def disable(self) -> None:
        self._enabled = False

    def enable(self) -> None:
        self._enabled = True

    def _start(self, trainer: L.Trainer, description: str, total: float) -> None:
        shown = self._enabled and trainer.is_global_zero
        known = int(total) if math.isfinite(total) else None
        self._log = ProgressLog(description, known) if shown else None

    def _step(self) -> None:
        if self._log is not None:
            self._log.step()

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._start(trainer, f"epoch {trainer.current_epoch}", trainer.num_training_batches)

    def on_train_batch_end(self, trainer: L.Trainer, *args: Any) -> None:
        self._step()

    def on_predict_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._start(trainer, "Predicting", sum(trainer.num_predict_batches))

    def on_predict_batch_end(self, trainer: L.Trainer, *args: Any) -> None:
        self._step()

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or not trainer.is_global_zero or not self._enabled:
            return
        shown = {
            key: float(value)
            for key, value in sorted(trainer.callback_metrics.items())
            if key.startswith(("val/", "train/loss")) or key == "stage"
        }
        text = ", ".join(f"{key} {value:.4g}" for key, value in shown.items())
        print(f"epoch {trainer.current_epoch} step {trainer.global_step}: {text}", flush=True)


def progress_bar() -> L.Callback:
    """A rich progress bar on a terminal, else :class:`EpochLog` (no bar flooding logs)."""
    import sys

    from lightning.pytorch.callbacks import RichProgressBar

    return RichProgressBar() if sys.stdout.isatty() else EpochLog()

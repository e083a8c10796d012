"""Callbacks that tests add to real training runs through Hydra overrides."""

from __future__ import annotations

import os
import signal

import lightning as L


class KillAtStep(L.Callback):
    """``kill -9`` of the run's own process once ``step`` optimiser steps are done: a kill
    at an exact point of an epoch, with nothing flushed or closed."""

    def __init__(self, step: int) -> None:
        self.step = step

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if trainer.global_step >= self.step:
            os.kill(os.getpid(), signal.SIGKILL)

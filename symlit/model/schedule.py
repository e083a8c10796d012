"""Learning-rate schedules stepped once per optimiser step."""

from __future__ import annotations

import math

import torch
from torch.optim.lr_scheduler import LambdaLR


def warmup_cosine(
    optimizer: torch.optim.Optimizer,
    total_steps: int,
    warmup_steps: int = 0,
    final_factor: float = 0.0,
) -> LambdaLR:
    """Linear warm-up from 0 to the optimiser's learning rate over ``warmup_steps``, then a
    cosine decay to ``final_factor`` times it at ``total_steps``.

    A run too short for the ramp (a few-step test or sweep) ramps over a tenth of its steps
    instead, so that the same configuration serves short and full runs.

    Args:
        optimizer: its learning rate is the peak.
        total_steps: optimiser steps of the whole run (the trainer's
            ``estimated_stepping_batches``).
        warmup_steps: steps of the linear ramp (at most a tenth of ``total_steps``).
        final_factor: learning rate at the last step, as a fraction of the peak.
    """
    if total_steps < 1 or warmup_steps < 0:
        raise ValueError(
            f"warmup_cosine needs total_steps >= 1 and warmup_steps >= 0, got {total_steps} "
            f"and {warmup_steps}"
        )
    if not 0.0 <= final_factor <= 1.0:
        raise ValueError(f"final_factor must lie in [0, 1], got {final_factor}")
    warmup_steps = min(warmup_steps, total_steps // 10)

    def factor(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / warmup_steps
        progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
        return final_factor + (1 - final_factor) * 0.5 * (1 + math.cos(math.pi * progress))

    return LambdaLR(optimizer, factor)

"""How fast this machine is right now, printed beside a benchmark's figures.

This VM's speed varies up to twice with nothing else running (its memory-bound work far
more than its matrix products), so a figure means little without the state it was taken
in. Used by the benchmark scripts beside it (``from machine import ...``).
"""

from __future__ import annotations

import statistics
import time

import torch


def matmul_rate(device: torch.device, dtype: torch.dtype, repeats: int = 10) -> float:
    """GFLOP/s of a 2048 x 2048 matmul (the median of ``repeats``)."""
    a = torch.randn(2048, 2048, device=device).to(dtype)
    b = torch.randn(2048, 2048, device=device).to(dtype)
    timings = []
    for _ in range(repeats + 2):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        a @ b
        if device.type == "cuda":
            torch.cuda.synchronize()
        timings.append(time.perf_counter() - start)
    return 2 * 2048**3 / statistics.median(timings[2:]) / 1e9


def memory_rate(repeats: int = 20) -> float:
    """GB/s read and written by ``x + 1`` over 4 M float32 on one CPU thread (median)."""
    x = torch.randn(4_000_000)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        timings = []
        for _ in range(repeats + 2):
            start = time.perf_counter()
            x + 1
            timings.append(time.perf_counter() - start)
    finally:
        torch.set_num_threads(threads)
    return 2 * x.numel() * 4 / statistics.median(timings[2:]) / 1e9


def machine_state() -> str:
    """One line: the CPU's float32 matmul rate and one thread's memory rate now."""
    rate = matmul_rate(torch.device("cpu"), torch.float32)
    return f"machine now: matmul {rate:.0f} GFLOP/s, memory {memory_rate():.1f} GB/s (one thread)"

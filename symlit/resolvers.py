"""OmegaConf resolvers used by symlit's configs (registered when symlit is imported)."""

from __future__ import annotations

from omegaconf import OmegaConf


def default_precision() -> str:
    """Lightning's ``precision`` for this machine: ``"bf16-mixed"`` where bfloat16 runs in
    hardware (a CUDA GPU that supports it, a CPU with AVX512-BF16 or AMX), else
    ``"32-true"`` (emulated bfloat16 is slower than float32).

    On the project's 2-core Xeon (AMX), bf16-mixed trains the small network 1.3 to 1.4 times
    faster (``benchmarks/bench_train.py``); its geometry stays in float32
    (:class:`symlit.model.SymmetryNet`).
    """
    import torch

    if torch.cuda.is_available():
        return "bf16-mixed" if torch.cuda.is_bf16_supported() else "32-true"
    if torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported():
        return "bf16-mixed"
    return "32-true"


def register_resolvers() -> None:
    """``${symlit.precision:}``: :func:`default_precision`."""
    if not OmegaConf.has_resolver("symlit.precision"):
        OmegaConf.register_new_resolver("symlit.precision", default_precision)

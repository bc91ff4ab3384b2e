"""The learner's arithmetic: exact fp32, or bf16 autocast where the processor multiplies bf16 in
hardware (AVX-512-BF16 or AMX on a CPU, bf16 support on a CUDA device).

Under bf16 autocast the matmuls and convolutions of the losses' forward passes run in bf16 with
fp32 accumulation; parameters, optimiser states, gradients and the ops autocast keeps in fp32
(softmax, log-softmax, the reductions of the losses) stay fp32.
"""

from __future__ import annotations

import contextlib

import torch

PRECISIONS = ("fp32", "bf16", "auto")


def bf16_supported(device_type: str) -> bool:
    """Whether ``device_type`` ("cpu" or "cuda") multiplies bf16 in hardware."""
    if device_type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()


def resolve_precision(precision: str, device_type: str) -> str:
    """``precision`` as it runs on ``device_type``: "fp32" or "bf16" ("auto": bf16 where
    supported). ValueError for an unknown name, or "bf16" where the hardware lacks it."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    supported = bf16_supported(device_type)
    if precision == "bf16" and not supported:
        raise ValueError(
            f"precision=bf16 needs a {device_type} with bf16 arithmetic (AVX-512-BF16 or AMX on "
            f"a CPU); this one has none: use precision=fp32 or auto"
        )
    return "bf16" if precision == "bf16" or (precision == "auto" and supported) else "fp32"


def autocast(precision: str, device_type: str) -> contextlib.AbstractContextManager:
    """The context the losses' forward passes run in for a resolved ``precision``."""
    if precision == "bf16":
        return torch.autocast(device_type, dtype=torch.bfloat16)
    return contextlib.nullcontext()

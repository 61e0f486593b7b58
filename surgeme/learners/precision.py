"""How the learner computes: in fp32, or in bf16 where the hardware has native bf16 (CPU or GPU).

``--precision auto`` means bf16 on a CPU with AVX-512 BF16 or AMX, or a GPU with bf16, else fp32: bf16
autocast keeps the weights, the optimiser and the loss in fp32 and runs convolutions and matrix products
in bf16, which the hardware does several times faster (docs/benchmarks.md has the numbers). Channels-last
memory (NHWC) is what oneDNN's bf16 convolutions want; ``auto`` turns it on with bf16 on a CPU, where the
benchmark shows it wins, and leaves it off otherwise.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes bf16 in hardware (not by emulation, which would be slower than fp32)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


@dataclass(frozen=True)
class Compute:
    """The resolved way of computing on one device."""

    device: torch.device
    dtype: torch.dtype
    channels_last: bool

    @property
    def precision(self) -> str:
        return "bf16" if self.dtype == torch.bfloat16 else "fp32"

    def autocast(self):
        """bf16 autocast on the device, or nothing for fp32."""
        if self.dtype == torch.float32:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.dtype)

    def describe(self) -> dict:
        return {"precision": self.precision, "channels_last": self.channels_last, "device": str(self.device)}


def resolve(device: torch.device, precision: str = "auto", channels_last: str = "auto") -> Compute:
    """The computing a run's ``precision`` and ``channels_last`` settings mean on ``device``."""
    bf16 = precision == "bf16" or (precision == "auto" and native_bf16(device))
    dtype = torch.bfloat16 if bf16 else torch.float32
    last = channels_last == "on" or (channels_last == "auto" and bf16 and device.type == "cpu")
    return Compute(device, dtype, last)

"""The flow quantisation's forms agree: stored, centred and dequantised, in numpy and torch, fp32 and bf16."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import torch

from surgeme.store.format import FLOW_OFFSET
from surgeme.store.quantise import (
    CENTRE_BIT,
    centred,
    dequantise,
    dequantise_flow,
    dequantise_into,
    quantise_flow,
)


def test_flow_round_trips_through_stored_and_centred_forms():
    flow = np.random.default_rng(0).uniform(-40, 40, size=(24, 32, 2)).astype(np.float32)
    stored = quantise_flow(flow)
    assert stored.dtype == np.uint16 and stored.shape == (48, 32)
    planes = stored.reshape(2, 24, 32)
    from_stored = (planes ^ CENTRE_BIT).view(np.int16)
    np.testing.assert_array_equal(from_stored, (planes.astype(np.int32) - FLOW_OFFSET).astype(np.int16))
    np.testing.assert_array_equal(centred(flow), from_stored)
    pixels = dequantise(torch.from_numpy(centred(flow)))
    assert pixels.dtype == torch.float32
    np.testing.assert_array_equal(pixels.numpy(), dequantise_flow(planes))
    assert np.abs(pixels.numpy() - flow.transpose(2, 0, 1)).max() <= 1 / 128 + 1e-5


def test_dequantising_into_bf16_is_the_fp32_pixels_cast():
    values = torch.randint(
        -32768, 32768, (4, 50, 12, 16), dtype=torch.int16, generator=torch.Generator().manual_seed(0)
    )
    for memory in (torch.contiguous_format, torch.channels_last):
        out = torch.empty(values.shape, dtype=torch.bfloat16, memory_format=memory)
        fast = dequantise_into(out, values)
        assert fast is out
        assert torch.equal(fast, dequantise(values).to(torch.bfloat16))


def test_the_module_imports_neither_torch_nor_cv2():
    """Ingest workers import it: torch would cost them seconds each."""
    code = "import sys, surgeme.store.quantise; print(sorted({'torch', 'cv2'} & set(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"

"""``srlfd.nn.unit_pixels``: the low-precision fast path gives exactly the values of the float32 path."""

from __future__ import annotations

import pytest
import torch

from srlfd.nn import ConvEncoder, unit_pixels

LOW = [torch.bfloat16, torch.float16]


@pytest.mark.parametrize("dtype", LOW)
def test_every_uint8_value_matches_the_cast_of_the_float32_quotient(dtype):
    pixels = torch.arange(256, dtype=torch.uint8).repeat(64)  # long enough for the vectorised kernel
    with torch.autocast("cpu", dtype=dtype):
        fast = unit_pixels(pixels)
    assert fast.dtype == dtype
    assert torch.equal(fast, (pixels.float() / 255.0).to(dtype))


def test_float32_outside_autocast_and_strides_kept():
    frames = torch.randint(0, 256, (3, 8, 8, 3), dtype=torch.uint8)
    chw = frames.permute(0, 3, 1, 2)  # channels-last strides, as ConvEncoder passes them
    out = unit_pixels(chw)
    assert out.dtype == torch.float32 and out.stride() == chw.stride()
    assert torch.equal(out, chw.float() / 255.0)


def test_float_input_is_not_divided_in_place():
    floats = torch.full((2, 3, 4, 4), 255.0)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = unit_pixels(floats)
    assert torch.equal(floats, torch.full((2, 3, 4, 4), 255.0)), "the caller's tensor changed"
    assert out.dtype == torch.float32 and torch.equal(out, torch.ones(2, 3, 4, 4))


def test_conv_encoder_under_bf16_autocast_is_unchanged_bit_for_bit():
    phi = ConvEncoder(latent_dim=8)
    frames = torch.randint(0, 256, (16, 64, 64, 3), dtype=torch.uint8)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = phi(frames)
        reference = phi.fc(phi.conv(frames.permute(0, 3, 1, 2).float() / 255.0))
    assert got.dtype == torch.bfloat16
    assert torch.equal(got, reference)

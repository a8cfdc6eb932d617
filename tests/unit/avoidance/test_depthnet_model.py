"""Shapes, dtypes and structure of the depth network."""

from __future__ import annotations

import pytest
import torch

from avoidance.depthnet.errors import DepthNetConfigError
from avoidance.depthnet.model import (
    GRN,
    ConvLayer,
    DepthNet,
    LWALayer,
    preset_config,
)


@pytest.mark.parametrize("decoder", ["lwa", "conv"])
@pytest.mark.parametrize(("w", "h"), [(160, 120), (320, 240)])
def test_output_shape_dtype_and_positive(decoder: str, w: int, h: int) -> None:
    torch.manual_seed(0)
    net = DepthNet(preset_config("small", decoder)).eval()  # type: ignore[arg-type]
    with torch.inference_mode():
        d, norm, scale = net.forward_parts(torch.rand(2, 3, h, w))
    assert d.shape == (2, 1, h, w)
    assert d.dtype == torch.float32
    assert torch.all(d > 0)
    assert torch.all((norm > 0) & (norm < 1))
    assert scale.shape == (2, 1, 1, 1)
    # initial scale is the configured one
    assert torch.allclose(scale, torch.full_like(scale, 40.0))


def test_stem_is_4x4_stride_4_and_four_stages() -> None:
    net = DepthNet(preset_config("small"))
    stem = net.encoder.downsample[0][0]
    assert isinstance(stem, torch.nn.Conv2d)
    assert stem.kernel_size == (4, 4) and stem.stride == (4, 4)
    feats = net.encoder(torch.rand(1, 3, 128, 160))
    assert [f.shape[-1] for f in feats] == [40, 20, 10, 5]


def test_decoder_kinds() -> None:
    lwa = DepthNet(preset_config("small", "lwa"))
    conv = DepthNet(preset_config("small", "conv"))
    assert all(isinstance(m, LWALayer) for m in lwa.layers)
    assert all(isinstance(m, ConvLayer) for m in conv.layers)
    first = lwa.layers[0].dw1
    assert first.kernel_size == (7, 7) and first.groups == first.in_channels


def test_grn_with_zero_params_is_identity() -> None:
    x = torch.randn(2, 5, 6, 8)
    assert torch.equal(GRN(8)(x), x)


def test_unknown_preset_named_in_error() -> None:
    with pytest.raises(DepthNetConfigError, match="huge"):
        preset_config("huge")


def test_base_is_larger_than_small() -> None:
    n_small = sum(p.numel() for p in DepthNet(preset_config("small")).parameters())
    n_base = sum(p.numel() for p in DepthNet(preset_config("base")).parameters())
    assert n_base > 2 * n_small

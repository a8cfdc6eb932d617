"""The depth network of the paper (§III-A, Fig. 2), in plain torch.

Encoder: ConvNeXt V2 (Woo et al. 2023): a 4x4 stride-4 stem, four stages of ConvNeXt V2 blocks
(7x7 depthwise conv, LayerNorm, 1x1 expansion, GELU, Global Response Normalisation, 1x1
projection, residual), 2x2 stride-2 downsampling between stages.

Decoder: a PPM head (Zhao et al., PSPNet) on the stride-32 features, then three up-sampling
steps to stride 4, each adding a 1x1-projected skip connection from the encoder and applying a
decoder layer, then a small prediction head and bilinear up-sampling to the input size.

Decoder layer, two kinds (to test the paper's cost claim):

* ``"lwa"`` — the light-weight attention layer of Fig. 2(c). The paper gives only its cost,
  f_t^our = CHW(2K1^2 + 1.5K^2 + 2.5C + 0.5) + 2CHW, and the text "7x7 depthwise conv first".
  Our reading: a = BN(pw1x1(dw3x3(BN(dw7x7(x))))), out = x * sigmoid(a) + x. The 7x7 and 3x3 are
  depthwise (K1^2 and K^2 terms), the 1x1 pointwise C->C conv is the only channel mixing (the
  2.5C term), and the final multiply + add is the 2CHW term.
* ``"conv"`` — the conventional layer of Fig. 2(b) (GLPDepth-style): a = ReLU(BN(conv3x3(x)))
  with a full C->C 3x3 conv (the CHW K^2 2.5C term), out = x * sigmoid(a) + x. The same sigmoid gate
  is used in both so only the convolutions differ.

Scaling block: the paper says only that it lets one model learn from data sets with different
maximum depths (GLPDepth/NewCRFs multiply a sigmoid by a fixed 80 m). Our reading: the head
predicts a *normalised* depth in (0, 1) per pixel (sigmoid), and a per-image scale s (metres) is
regressed from the globally pooled stride-32 features: depth = s * sigmoid(logits).  s is
``exp`` of a linear output clamped to [min_scale_m, max_scale_m], initialised at init_scale_m.

Input: float tensor N x 3 x H x W, RGB in [0, 1] (normalised inside the model). Output: depth in
metres, N x 1 x H x W. Any H, W >= 32 work (features are resized to the skip's size, so sizes
that are not multiples of 32, e.g. 120, are fine).
"""

from __future__ import annotations

import math
from typing import Literal

import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field, model_validator
from torch import Tensor, nn

from avoidance.depthnet.errors import DepthNetConfigError

DecoderKind = Literal["lwa", "conv"]

_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


class DepthNetConfig(BaseModel):
    """Architecture of a :class:`DepthNet` (stored with every checkpoint)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    dims: tuple[int, int, int, int] = Field(description="channels of the four encoder stages")
    depths: tuple[int, int, int, int] = Field(description="ConvNeXt V2 blocks per stage")
    decoder_channels: int = Field(gt=0, description="channels C of every decoder layer")
    decoder: DecoderKind = Field(default="lwa", description="'lwa' (Fig. 2c) or 'conv' (Fig. 2b)")
    ppm_scales: tuple[int, ...] = Field(default=(1, 2, 3, 6), description="PPM pooling grid sizes")
    min_scale_m: float = Field(default=1.0, gt=0, description="lower clamp of the per-image scale")
    max_scale_m: float = Field(default=500.0, gt=0, description="upper clamp of the per-image scale")
    init_scale_m: float = Field(default=40.0, gt=0, description="initial per-image scale")

    @model_validator(mode="after")
    def _check(self) -> DepthNetConfig:
        if any(d <= 0 for d in self.dims) or any(d <= 0 for d in self.depths):
            raise ValueError(f"dims and depths must be positive, got {self.dims}, {self.depths}")
        if not self.min_scale_m <= self.init_scale_m <= self.max_scale_m:
            raise ValueError(
                "need min_scale_m <= init_scale_m <= max_scale_m, got "
                f"{self.min_scale_m}, {self.init_scale_m}, {self.max_scale_m}"
            )
        return self


_PRESETS: dict[str, DepthNetConfig] = {
    # Default: fits the 2-core CPU budget (both 160x120 rig images in one batch).
    "small": DepthNetConfig(dims=(24, 48, 96, 192), depths=(2, 2, 4, 2), decoder_channels=48),
    # Larger option: ConvNeXt V2-Atto widths, decoder C = 64 (the paper's example).
    "base": DepthNetConfig(dims=(40, 80, 160, 320), depths=(2, 2, 6, 2), decoder_channels=64),
}


def preset_config(name: str, decoder: DecoderKind = "lwa") -> DepthNetConfig:
    """The named size preset ('small' default, 'base' larger) with the given decoder kind."""
    try:
        cfg = _PRESETS[name]
    except KeyError:
        raise DepthNetConfigError(
            f"unknown depthnet preset {name!r}; expected one of {sorted(_PRESETS)}"
        ) from None
    return cfg.model_copy(update={"decoder": decoder})


class LayerNorm2d(nn.Module):
    """LayerNorm over channels of an N x C x H x W tensor."""

    def __init__(self, channels: int, eps: float = 1e-6) -> None:
        super().__init__()
        self.ln = nn.LayerNorm(channels, eps=eps)

    def forward(self, x: Tensor) -> Tensor:
        return self.ln(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


class GRN(nn.Module):
    """Global Response Normalisation of ConvNeXt V2 (channels-last input N x H x W x C)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.zeros(1, 1, 1, channels))
        self.beta = nn.Parameter(torch.zeros(1, 1, 1, channels))

    def forward(self, x: Tensor) -> Tensor:
        gx = torch.linalg.vector_norm(x, ord=2, dim=(1, 2), keepdim=True)
        nx = gx / (gx.mean(dim=-1, keepdim=True) + 1e-6)
        return self.gamma * (x * nx) + self.beta + x


class ConvNeXtV2Block(nn.Module):
    """dw7x7 -> LN -> 1x1 (4C) -> GELU -> GRN -> 1x1 (C), residual."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.dwconv = nn.Conv2d(channels, channels, 7, padding=3, groups=channels)
        self.norm = nn.LayerNorm(channels, eps=1e-6)
        self.pw1 = nn.Linear(channels, 4 * channels)
        self.act = nn.GELU()
        self.grn = GRN(4 * channels)
        self.pw2 = nn.Linear(4 * channels, channels)

    def forward(self, x: Tensor) -> Tensor:
        y = self.dwconv(x).permute(0, 2, 3, 1)
        y = self.pw2(self.grn(self.act(self.pw1(self.norm(y)))))
        return x + y.permute(0, 3, 1, 2)


class ConvNeXtV2Encoder(nn.Module):
    """Four-stage ConvNeXt V2 encoder; returns the features at strides 4, 8, 16, 32."""

    def __init__(self, dims: tuple[int, ...], depths: tuple[int, ...]) -> None:
        super().__init__()
        self.downsample = nn.ModuleList(
            [nn.Sequential(nn.Conv2d(3, dims[0], 4, stride=4), LayerNorm2d(dims[0]))]
        )
        for i in range(3):
            self.downsample.append(
                nn.Sequential(LayerNorm2d(dims[i]), nn.Conv2d(dims[i], dims[i + 1], 2, stride=2))
            )
        self.stages = nn.ModuleList(
            [nn.Sequential(*[ConvNeXtV2Block(dims[i]) for _ in range(depths[i])]) for i in range(4)]
        )

    def forward(self, x: Tensor) -> list[Tensor]:
        feats: list[Tensor] = []
        for down, stage in zip(self.downsample, self.stages, strict=True):
            x = stage(down(x))
            feats.append(x)
        return feats


class LWALayer(nn.Module):
    """Light-weight attention layer (Fig. 2c): depthwise 7x7 first. See the module docstring."""

    def __init__(self, channels: int, k1: int = 7, k: int = 3) -> None:
        super().__init__()
        self.dw1 = nn.Conv2d(channels, channels, k1, padding=k1 // 2, groups=channels, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.dw2 = nn.Conv2d(channels, channels, k, padding=k // 2, groups=channels, bias=False)
        self.pw = nn.Conv2d(channels, channels, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x: Tensor) -> Tensor:
        a = self.bn2(self.pw(self.dw2(self.bn1(self.dw1(x)))))
        return x * torch.sigmoid(a) + x


class ConvLayer(nn.Module):
    """Conventional decoder layer (Fig. 2b): full 3x3 conv, BN, ReLU, gate, residual."""

    def __init__(self, channels: int, k: int = 3) -> None:
        super().__init__()
        self.conv = nn.Conv2d(channels, channels, k, padding=k // 2, bias=False)
        self.bn = nn.BatchNorm2d(channels)

    def forward(self, x: Tensor) -> Tensor:
        a = F.relu(self.bn(self.conv(x)))
        return x * torch.sigmoid(a) + x


class PPMHead(nn.Module):
    """Pyramid pooling module: pooled branches at several grid sizes, concatenated, fused."""

    def __init__(self, in_channels: int, out_channels: int, scales: tuple[int, ...]) -> None:
        super().__init__()
        branch = max(out_channels // 2, 8)
        self.scales = scales
        self.branches = nn.ModuleList(
            [
                nn.Sequential(nn.Conv2d(in_channels, branch, 1), nn.ReLU(inplace=True))
                for _ in scales
            ]
        )
        self.proj = nn.Conv2d(in_channels, out_channels, 1)
        self.fuse = nn.Sequential(
            nn.Conv2d(out_channels + branch * len(scales), out_channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: Tensor) -> Tensor:
        size = x.shape[-2:]
        outs = [self.proj(x)]
        for s, br in zip(self.scales, self.branches, strict=True):
            y = br(F.adaptive_avg_pool2d(x, s))
            outs.append(F.interpolate(y, size=size, mode="bilinear", align_corners=False))
        return self.fuse(torch.cat(outs, dim=1))


class ScalingBlock(nn.Module):
    """Per-image depth scale (metres) from globally pooled features; see the module docstring."""

    def __init__(self, in_channels: int, cfg: DepthNetConfig) -> None:
        super().__init__()
        self.fc1 = nn.Linear(in_channels, 64)
        self.fc2 = nn.Linear(64, 1)
        self.log_init = math.log(cfg.init_scale_m)
        self.reset_output()
        self.log_min = math.log(cfg.min_scale_m)
        self.log_max = math.log(cfg.max_scale_m)

    def reset_output(self) -> None:
        """Start at the configured initial scale, whatever the input."""
        nn.init.zeros_(self.fc2.weight)
        nn.init.constant_(self.fc2.bias, self.log_init)

    def forward(self, x: Tensor) -> Tensor:
        g = x.mean(dim=(2, 3))
        log_s = self.fc2(F.gelu(self.fc1(g))).clamp(self.log_min, self.log_max)
        return log_s.exp().view(-1, 1, 1, 1)


class DepthNet(nn.Module):
    """Encoder + PPM + skip connections + decoder layers + scaling block."""

    def __init__(self, cfg: DepthNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c = cfg.decoder_channels
        self.mean: Tensor
        self.std: Tensor
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.encoder = ConvNeXtV2Encoder(cfg.dims, cfg.depths)
        self.ppm = PPMHead(cfg.dims[3], c, cfg.ppm_scales)
        self.skips = nn.ModuleList([nn.Conv2d(cfg.dims[i], c, 1) for i in (2, 1, 0)])
        layer: type[nn.Module] = LWALayer if cfg.decoder == "lwa" else ConvLayer
        self.layers = nn.ModuleList([layer(c) for _ in range(3)])
        self.head = nn.Sequential(
            nn.Conv2d(c, c // 2, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(c // 2, 1, 1)
        )
        self.scaling = ScalingBlock(cfg.dims[3], cfg)
        self.apply(_init_weights)
        self.scaling.reset_output()

    def forward(self, rgb01: Tensor) -> Tensor:
        """N x 3 x H x W RGB in [0, 1] -> N x 1 x H x W depth in metres (> 0)."""
        return self.forward_parts(rgb01)[0]

    def forward_parts(self, rgb01: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(depth_m, normalised depth in (0, 1), per-image scale_m of shape N x 1 x 1 x 1)."""
        x = (rgb01 - self.mean) / self.std
        f1, f2, f3, f4 = self.encoder(x)
        y = self.ppm(f4)
        for skip_feat, proj, layer in zip((f3, f2, f1), self.skips, self.layers, strict=True):
            y = F.interpolate(y, size=skip_feat.shape[-2:], mode="bilinear", align_corners=False)
            y = layer(y + proj(skip_feat))
        logits = F.interpolate(
            self.head(y), size=rgb01.shape[-2:], mode="bilinear", align_corners=False
        )
        norm = torch.sigmoid(logits)
        scale = self.scaling(f4)
        return norm * scale, norm, scale


def _init_weights(m: nn.Module) -> None:
    if isinstance(m, nn.Conv2d | nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)

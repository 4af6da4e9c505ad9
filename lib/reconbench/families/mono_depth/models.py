"""Mono-depth family models: Grid LSTM with digit / depth / addition heads, and the CNN baselines.

Contracts (every model of a task has the same forward):

    digits:    model(images (B, 1, H, W) in [0, 1]) -> logits (B, 10)
    depth:     model(rgb (B, 3, H, W) in [0, 1]) -> log-depth (B, 1, H, W) (metres: exp of it)
    addition:  model(tokens (B, T) long) -> logits (B, T, VOCAB)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import nn
import torch.nn.functional as F

from reconbench.families.mono_depth.grid_lstm import GridLSTM, GridLSTMConfig, check_patch, patchify


def n_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# ----------------------------------------------------------------------------- digits

@dataclass
class GridDigitsOptions:
    grid: GridLSTMConfig = field(default_factory=GridLSTMConfig)
    patch: int = 2               # p x p input patches (the seed: 2 or 4)
    width: int = 512             # the ReLU layer before the softmax (the seed: 4096)
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.patch < 1 or self.width < 1:
            raise ValueError(f"patch and width must be >= 1, got {self.patch}, {self.width}")


class GridLSTMDigits(nn.Module):
    """3-LSTM over p x p patches; all cells' last-layer (h, m) concatenated -> ReLU(width) -> 10 logits."""

    def __init__(self, opts: GridDigitsOptions, size: int = 8, channels: int = 1):
        super().__init__()
        check_patch(size, size, opts.patch)
        self.opts, self.size = opts, size
        self.encoder = GridLSTM(channels * opts.patch**2, opts.grid, spatial=2)
        cells = (size // opts.patch) ** 2
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(cells * self.encoder.out_features, opts.width), nn.ReLU(),
                                  nn.Dropout(opts.dropout), nn.Linear(opts.width, 10))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(patchify(images, self.opts.patch)))


@dataclass
class LeNetOptions:
    channels: tuple[int, int] = (16, 32)
    width: int = 128
    dropout: float = 0.0


class LeNet(nn.Module):
    """LeNet-style: conv3-ReLU-pool, conv3-ReLU-pool, FC-ReLU, FC (sized for 8x8 digits)."""

    def __init__(self, opts: LeNetOptions, size: int = 8, channels: int = 1):
        super().__init__()
        c1, c2 = opts.channels
        if size % 4:
            raise ValueError(f"LeNet needs an image side divisible by 4, got {size}")
        self.net = nn.Sequential(
            nn.Conv2d(channels, c1, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(c1, c2, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Flatten(), nn.Linear(c2 * (size // 4) ** 2, opts.width), nn.ReLU(), nn.Dropout(opts.dropout),
            nn.Linear(opts.width, 10))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.net(images)


# ----------------------------------------------------------------------------- depth

@dataclass
class GridDepthOptions:
    grid: GridLSTMConfig = field(default_factory=GridLSTMConfig)
    patch: int = 4               # p x p patches; one depth value per pixel of the patch is decoded
    refine_channels: int = 8     # the refinement conv over [coarse log-depth, RGB] (full resolution: keep it small)
    init_depth: float = 2.0      # metres: the output starts near this depth (set to the training median)

    def __post_init__(self) -> None:
        if self.patch < 1 or self.refine_channels < 1 or not self.init_depth > 0:
            raise ValueError("patch and refine_channels must be >= 1 and init_depth > 0, got "
                             f"{self.patch}, {self.refine_channels}, {self.init_depth}")


class Refine(nn.Module):
    """Residual refinement: log-depth (B,1,H,W) + rgb (B,3,H,W) -> log-depth (B,1,H,W)."""

    def __init__(self, channels: int):
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(4, channels, 3, padding=1), nn.ReLU(),
                                 nn.Conv2d(channels, channels, 3, padding=1), nn.ReLU(),
                                 nn.Conv2d(channels, 1, 3, padding=1))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, logd: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
        return logd + self.net(torch.cat([logd, rgb], 1))


class GridLSTMDepth(nn.Module):
    """3-LSTM over p x p RGB patches -> p*p log-depths per cell -> pixel shuffle -> refinement conv."""

    def __init__(self, opts: GridDepthOptions):
        super().__init__()
        self.opts = opts
        p = opts.patch
        self.encoder = GridLSTM(3 * p * p, opts.grid, spatial=2)
        self.decode = nn.Linear(self.encoder.out_features, p * p)
        nn.init.constant_(self.decode.bias, math.log(opts.init_depth))
        self.refine = Refine(opts.refine_channels)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        p = self.opts.patch
        f = self.encoder(patchify(rgb, p))                             # (B, H/p, W/p, F)
        logd = self.decode(f).permute(0, 3, 1, 2)                      # (B, p*p, H/p, W/p)
        return self.refine(F.pixel_shuffle(logd, p), rgb)              # (B, 1, H, W)


@dataclass
class EigenOptions:
    """Eigen, Puhrsch & Fergus 2014, scaled down: a coarse global net (convs + FC over the whole image)
    predicts depth at 1/4 resolution; a fine net refines it from local image features."""

    coarse_channels: tuple[int, int, int] = (16, 32, 32)
    coarse_fc: int = 48          # the global FC layer (the paper: 4096); 48: ~the Grid LSTM's parameters at 64x48
    fine_channels: int = 32      # the paper: 63 (+1 coarse channel)
    init_depth: float = 2.0


class EigenDepth(nn.Module):
    """Coarse (global) + fine (local) depth network; output upsampled bilinearly to the input size."""

    def __init__(self, opts: EigenOptions, height: int, width: int):
        super().__init__()
        if height % 8 or width % 8:
            raise ValueError(f"EigenDepth needs image sides divisible by 8, got {width}x{height}")
        self.opts, self.h4, self.w4 = opts, height // 4, width // 4
        a, b, c = opts.coarse_channels
        self.coarse = nn.Sequential(
            nn.Conv2d(3, a, 5, stride=2, padding=2), nn.ReLU(), nn.MaxPool2d(2),           # 1/4
            nn.Conv2d(a, b, 5, padding=2), nn.ReLU(), nn.MaxPool2d(2),                     # 1/8
            nn.Conv2d(b, c, 3, padding=1), nn.ReLU(),
            nn.Conv2d(c, c, 3, padding=1), nn.ReLU(),
            nn.Flatten(), nn.Linear(c * (height // 8) * (width // 8), opts.coarse_fc), nn.ReLU(), nn.Dropout(0.0),
            nn.Linear(opts.coarse_fc, self.h4 * self.w4))
        nn.init.zeros_(self.coarse[-1].weight)
        nn.init.constant_(self.coarse[-1].bias, math.log(opts.init_depth))
        f = opts.fine_channels
        self.fine1 = nn.Sequential(nn.Conv2d(3, f, 9, stride=2, padding=4), nn.ReLU(), nn.MaxPool2d(2))  # 1/4
        self.fine2 = nn.Sequential(nn.Conv2d(f + 1, f, 5, padding=2), nn.ReLU(), nn.Conv2d(f, 1, 5, padding=2))
        nn.init.zeros_(self.fine2[-1].weight)
        nn.init.zeros_(self.fine2[-1].bias)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        B, _, H, W = rgb.shape
        coarse = self.coarse(rgb).reshape(B, 1, self.h4, self.w4)
        fine = coarse + self.fine2(torch.cat([self.fine1(rgb), coarse], 1))
        return F.interpolate(fine, size=(H, W), mode="bilinear", align_corners=False)


# ----------------------------------------------------------------------------- 15-digit addition

@dataclass
class AdditionOptions:
    hidden: int = 64
    layers: int = 2              # the stacked LSTM: 2 layers (the seed); the Grid LSTM: its depth
    tie_depth: bool = True       # Grid LSTM only (the paper's tied 2-LSTM)
    cell_output: str = "paper"


class GridLSTMAddition(nn.Module):
    """2-LSTM (time x depth): tokens embedded into the depth h of the first layer, logits from the top."""

    def __init__(self, opts: AdditionOptions, vocab: int):
        super().__init__()
        cfg = GridLSTMConfig(hidden=opts.hidden, layers=opts.layers, directions=1, tie_depth=opts.tie_depth,
                             cell_output=opts.cell_output)
        self.embed = nn.Embedding(vocab, opts.hidden)
        self.encoder = GridLSTM(opts.hidden, cfg, spatial=1)
        self.out = nn.Linear(self.encoder.out_features, vocab)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.out(self.encoder(self.embed(tokens)))


class StackedLSTMAddition(nn.Module):
    """The seed's baseline: a stacked (2-layer) LSTM over the same tokens."""

    def __init__(self, opts: AdditionOptions, vocab: int):
        super().__init__()
        self.embed = nn.Embedding(vocab, opts.hidden)
        self.lstm = nn.LSTM(opts.hidden, opts.hidden, num_layers=opts.layers, batch_first=True)
        self.out = nn.Linear(opts.hidden, vocab)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.out(self.lstm(self.embed(tokens))[0])


# ----------------------------------------------------------------------------- build by name

DEPTH_OPTIONS = {"grid_lstm": GridDepthOptions, "eigen": EigenOptions}
DIGIT_OPTIONS = {"grid_lstm": GridDigitsOptions, "lenet": LeNetOptions}
ADDITION_MODELS = {"grid_lstm": GridLSTMAddition, "stacked_lstm": StackedLSTMAddition}


def build_depth(model: str, options: dict | None, height: int, width: int) -> nn.Module:
    """A depth model by name with its options (a dict of its options dataclass) for height x width inputs."""
    from reconbench.config import from_dict

    if model not in DEPTH_OPTIONS:
        raise ValueError(f"unknown depth model {model!r}; valid: {sorted(DEPTH_OPTIONS)}")
    opts = from_dict(DEPTH_OPTIONS[model], dict(options or {}), f"options of depth model {model!r}")
    if model == "grid_lstm":
        check_patch(height, width, opts.patch)
        return GridLSTMDepth(opts)
    return EigenDepth(opts, height, width)


def build_digits(model: str, options: dict | None, size: int = 8) -> nn.Module:
    from reconbench.config import from_dict

    if model not in DIGIT_OPTIONS:
        raise ValueError(f"unknown digits model {model!r}; valid: {sorted(DIGIT_OPTIONS)}")
    opts = from_dict(DIGIT_OPTIONS[model], dict(options or {}), f"options of digits model {model!r}")
    return GridLSTMDigits(opts, size) if model == "grid_lstm" else LeNet(opts, size)


def build_addition(model: str, options: dict | None, vocab: int) -> nn.Module:
    from reconbench.config import from_dict

    if model not in ADDITION_MODELS:
        raise ValueError(f"unknown addition model {model!r}; valid: {sorted(ADDITION_MODELS)}")
    return ADDITION_MODELS[model](from_dict(AdditionOptions, dict(options or {}), f"options of {model!r}"), vocab)

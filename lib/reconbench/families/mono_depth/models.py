"""Mono-depth family models: Grid LSTM with digit / depth / addition heads, and the CNN baselines.

Contracts (every model of a task has the same forward):

    digits:    model(images (B, 1, H, W) in [0, 1]) -> logits (B, 10)
    depth:     model(rgb (B, 3, H, W) in [0, 1]) -> log-depth (B, 1, H, W) (metres: exp of it)
    addition:  model(tokens (B, T) long) -> logits (B, T, VOCAB)
"""

from __future__ import annotations

import math
import torch
from torch import nn
import torch.nn.functional as F

from reconbench.families.mono_depth.grid_lstm import GridLSTM, check_patch, patchify
from reconbench.families.mono_depth.registry import (MODELS, AdditionOptions, EigenOptions, GridDepthOptions,
                                                     GridDigitsOptions, GridLSTMConfig, LeNetOptions, MonoDims,
                                                     ENCODER_TAPS, PretrainedDepthOptions)


# ----------------------------------------------------------------------------- digits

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
        # channels-last: oneDNN's convolutions with so few channels are 2-3x faster in NHWC (forward
        # and backward; benchmarks/bench_mono_depth.py), the same function up to float rounding
        x = torch.cat([logd, rgb], 1).contiguous(memory_format=torch.channels_last)
        return logd + self.net(x).contiguous()


class GridLSTMDepth(nn.Module):
    """3-LSTM over p x p RGB patches -> p*p log-depths per cell -> pixel shuffle -> refinement conv."""

    def __init__(self, opts: GridDepthOptions, init_depth: float = 2.0):
        super().__init__()
        self.opts = opts
        p = opts.patch
        self.encoder = GridLSTM(3 * p * p, opts.grid, spatial=2)
        self.decode = nn.Linear(self.encoder.out_features, p * p)
        nn.init.constant_(self.decode.bias, math.log(init_depth))
        self.refine = Refine(opts.refine_channels)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        p = self.opts.patch
        f = self.encoder(patchify(rgb, p))                             # (B, H/p, W/p, F)
        logd = self.decode(f).permute(0, 3, 1, 2)                      # (B, p*p, H/p, W/p)
        return self.refine(F.pixel_shuffle(logd, p), rgb)              # (B, 1, H, W)


class EigenDepth(nn.Module):
    """Coarse (global) + fine (local) depth network; output upsampled bilinearly to the input size."""

    def __init__(self, opts: EigenOptions, height: int, width: int, init_depth: float = 2.0):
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
        nn.init.constant_(self.coarse[-1].bias, math.log(init_depth))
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


class PretrainedDepth(nn.Module):
    """Frozen VGG16 -> context over relu4_3 (conv or Grid LSTM) -> fused with relu3_3 at 1/4 -> log-depth,
    bilinearly upsampled and refined with the RGB at full resolution.

    forward(rgb (B, 3, H, W) in [0, 1]) -> log-depth (B, 1, H, W); `decode(f3, f4, rgb)` is the trained part
    alone, on the encoder's maps f3 (B, 256, H/4, W/4) and f4 (B, 512, H/8, W/8), so training can read them
    from the dataset's feature cache instead of running the encoder every step.
    """

    def __init__(self, opts: PretrainedDepthOptions, height: int, width: int, init_depth: float = 2.0):
        super().__init__()
        if height % 8 or width % 8:
            raise ValueError(f"pretrained_depth needs image sides divisible by 8, got {width}x{height}")
        from reconbench.pretrained import vgg16_features

        # held in a list, not as a submodule: frozen weights stay out of state_dict, the optimiser and
        # the parameter count (every checkpoint would otherwise carry 30 MB of ImageNet weights)
        self._encoder = [vgg16_features()]
        self.opts, c = opts, opts.width
        self.proj4, self.proj3 = nn.Conv2d(512, c, 1), nn.Conv2d(256, c, 1)
        if opts.context == "conv":
            layers: list[nn.Module] = []
            for _ in range(opts.conv_layers):
                layers += [nn.Conv2d(c, c, 3, padding=1), nn.ReLU()]
            self.context = nn.Sequential(*layers)
        else:
            self.context = GridLSTM(c, opts.grid, spatial=2)
            self.context_out = nn.Linear(self.context.out_features, c)
        self.fuse = nn.Sequential(nn.Conv2d(2 * c, c, 3, padding=1), nn.ReLU(), nn.Conv2d(c, 1, 3, padding=1))
        nn.init.zeros_(self.fuse[-1].weight)
        nn.init.constant_(self.fuse[-1].bias, math.log(init_depth))
        self.refine = Refine(opts.refine_channels)

    def encode(self, rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """rgb (B, 3, H, W) -> the frozen encoder's (relu3_3, relu4_3) maps, without gradients."""
        enc = self._encoder[0].to(rgb.device)
        with torch.no_grad():
            f = enc(rgb, taps=ENCODER_TAPS)
        return f["relu3_3"], f["relu4_3"]

    def decode(self, f3: torch.Tensor, f4: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.proj4(f4))
        if self.opts.context == "conv":
            x = self.context(x)
        else:
            x = self.context_out(self.context(x.permute(0, 2, 3, 1))).permute(0, 3, 1, 2)
        x = F.interpolate(x, size=f3.shape[-2:], mode="bilinear", align_corners=False)
        logd = self.fuse(torch.cat([x, F.relu(self.proj3(f3))], 1))
        logd = F.interpolate(logd, size=rgb.shape[-2:], mode="bilinear", align_corners=False)
        return self.refine(logd, rgb)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        return self.decode(*self.encode(rgb), rgb)


# ----------------------------------------------------------------------------- 15-digit addition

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


# ----------------------------------------------------------------------------- builders (registry.MODELS)

def build_grid_digits(opts: GridDigitsOptions, dims: MonoDims | None) -> nn.Module:
    return GridLSTMDigits(opts, (dims or MonoDims()).digit_size)


def build_lenet(opts: LeNetOptions, dims: MonoDims | None) -> nn.Module:
    return LeNet(opts, (dims or MonoDims()).digit_size)


def build_grid_addition(opts: AdditionOptions, dims: MonoDims | None) -> nn.Module:
    return GridLSTMAddition(opts, (dims or MonoDims()).vocab)


def build_stacked_lstm(opts: AdditionOptions, dims: MonoDims | None) -> nn.Module:
    return StackedLSTMAddition(opts, (dims or MonoDims()).vocab)


def build_grid_depth(opts: GridDepthOptions, dims: MonoDims | None) -> nn.Module:
    dims = dims or MonoDims()
    check_patch(dims.height, dims.width, opts.patch)
    return GridLSTMDepth(opts, dims.init_depth)


def build_eigen(opts: EigenOptions, dims: MonoDims | None) -> nn.Module:
    dims = dims or MonoDims()
    return EigenDepth(opts, dims.height, dims.width, dims.init_depth)


def build_pretrained_depth(opts: PretrainedDepthOptions, dims: MonoDims | None) -> nn.Module:
    dims = dims or MonoDims()
    return PretrainedDepth(opts, dims.height, dims.width, dims.init_depth)


DEPTH_MODELS = {"grid_lstm": "grid_lstm_depth", "eigen": "eigen", "pretrained": "pretrained_depth"}
DIGIT_MODELS = {"grid_lstm": "grid_lstm_digits", "lenet": "lenet"}
ADDITION_MODELS = {"grid_lstm": "grid_lstm_addition", "stacked_lstm": "stacked_lstm"}


def _create(table: dict[str, str], kind: str, model: str, options: dict | None, dims: MonoDims) -> nn.Module:
    if model not in table:
        raise ValueError(f"unknown {kind} model {model!r}; valid: {sorted(table)}")
    return MODELS[table[model]].create(options, dims)


def build_depth(model: str, options: dict | None, height: int, width: int, init_depth: float = 2.0) -> nn.Module:
    """A depth model by short name ("grid_lstm" | "eigen" | "pretrained") and options dict, for height x width inputs."""
    return _create(DEPTH_MODELS, "depth", model, options, MonoDims(height, width, init_depth))


def build_digits(model: str, options: dict | None, size: int = 8) -> nn.Module:
    return _create(DIGIT_MODELS, "digits", model, options, MonoDims(digit_size=size))


def build_addition(model: str, options: dict | None, vocab: int = 13) -> nn.Module:
    return _create(ADDITION_MODELS, "addition", model, options, MonoDims(vocab=vocab))

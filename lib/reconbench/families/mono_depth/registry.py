"""The mono-depth family's models as data: options dataclasses, the registry, a run's config, data dims.

Pure data (no torch): params are parsed against it when they load, so a misspelt option or an unknown
model fails before anything trains. The networks are in models.py / grid_lstm.py, imported only when a
model is built. Three tasks share the registry, told apart by `input_kind`:

    digits  (8x8 grey digits -> 10 logits):            grid_lstm_digits, lenet
    tokens  (15-digit addition, tokens -> logits):     grid_lstm_addition, stacked_lstm
    rgb     (RGB (B,3,H,W) -> log-depth (B,1,H,W)):    grid_lstm_depth, eigen, pretrained_depth
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reconbench.families.base import ModelSpec, RunConfig, lazy

KERNELS = ("wavefront", "cell")
MULTIDIR = ("sequential", "parallel")
CELL_OUTPUTS = ("paper", "seed")


@dataclass
class GridLSTMConfig:
    """Options of one Grid LSTM encoder (shared by the digit, depth and addition models)."""

    hidden: int = 32                 # cells per block (the seed: 100)
    layers: int = 4                  # layers along depth (parallel mode: groups of `directions` scans)
    directions: int = 4              # corners scanned: 1, 2 or 4 on 2-D grids, 1 or 2 on sequences
    multidir: str = "sequential"     # "sequential" | "parallel"
    priority: bool = False           # depth LSTM sees the new spatial h' (priority dimension)
    tie_depth: bool = False          # one block's weights shared by every layer
    cell_output: str = "paper"       # "paper": h' = g_o*tanh(m');  "seed": h' = tanh(g_o*m')
    kernel: str = "wavefront"        # "wavefront" | "cell" (reference)
    forget_bias: float = 1.0

    def __post_init__(self) -> None:
        if self.hidden < 1 or self.layers < 1:
            raise ValueError(f"hidden and layers must be >= 1, got {self.hidden}, {self.layers}")
        if self.directions not in (1, 2, 4):
            raise ValueError(f"directions must be 1, 2 or 4, got {self.directions}")
        if self.multidir not in MULTIDIR:
            raise ValueError(f"multidir must be one of {list(MULTIDIR)}, got {self.multidir!r}")
        if self.cell_output not in CELL_OUTPUTS:
            raise ValueError(f"cell_output must be one of {list(CELL_OUTPUTS)}, got {self.cell_output!r}")
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {list(KERNELS)}, got {self.kernel!r}")




@dataclass
class GridDigitsOptions:
    grid: GridLSTMConfig = field(default_factory=GridLSTMConfig)
    patch: int = 2               # p x p input patches (the seed: 2 or 4)
    width: int = 512             # the ReLU layer before the softmax (the seed: 4096)
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.patch < 1 or self.width < 1:
            raise ValueError(f"patch and width must be >= 1, got {self.patch}, {self.width}")




@dataclass
class LeNetOptions:
    channels: tuple[int, int] = (16, 32)
    width: int = 128
    dropout: float = 0.0




@dataclass
class GridDepthOptions:
    grid: GridLSTMConfig = field(default_factory=GridLSTMConfig)
    patch: int = 4               # p x p patches; one depth value per pixel of the patch is decoded
    refine_channels: int = 8     # the refinement conv over [coarse log-depth, RGB] (full resolution: keep it small)

    def __post_init__(self) -> None:
        if self.patch < 1 or self.refine_channels < 1:
            raise ValueError(f"patch and refine_channels must be >= 1, got {self.patch}, {self.refine_channels}")




@dataclass
class EigenOptions:
    """Eigen, Puhrsch & Fergus 2014, scaled down: a coarse global net (convs + FC over the whole image)
    predicts depth at 1/4 resolution; a fine net refines it from local image features."""

    coarse_channels: tuple[int, int, int] = (16, 32, 32)
    coarse_fc: int = 48          # the global FC layer (the paper: 4096); 48: ~the Grid LSTM's parameters at 64x48
    fine_channels: int = 32      # the paper: 63 (+1 coarse channel)




CONTEXTS = ("conv", "grid_lstm")
ENCODER_TAPS = ("relu3_3", "relu4_3")   # the frozen VGG16 maps pretrained_depth reads: 1/4 and 1/8 of the input


@dataclass
class PretrainedDepthOptions:
    """A frozen ImageNet VGG16 encoder (reconbench.pretrained; relu3_3 at 1/4, relu4_3 at 1/8 of the input)
    under a trained context module and decoder, in the manner of Eigen & Fergus 2015 (a pretrained encoder,
    depth predicted coarse to fine). `context` asks the seed's question on equal features: "conv" (3x3
    convolutions over the relu4_3 map) or "grid_lstm" (the seed's multi-directional Grid LSTM over its cells)."""

    context: str = "conv"
    width: int = 32                  # channels the features are projected to (context and decoder)
    conv_layers: int = 2             # context "conv": 3x3 conv + ReLU layers
    grid: GridLSTMConfig = field(default_factory=lambda: GridLSTMConfig(hidden=32, layers=2))  # context "grid_lstm"
    refine_channels: int = 8         # the full-resolution refinement over [log-depth, RGB]
    feature_cache: bool = True       # train on dataset@mono_depth's cached encoder features (data.pretrained_features)

    def __post_init__(self) -> None:
        if self.context not in CONTEXTS:
            raise ValueError(f"context must be one of {list(CONTEXTS)}, got {self.context!r}")
        if min(self.width, self.conv_layers, self.refine_channels) < 1:
            raise ValueError(f"width, conv_layers and refine_channels must be >= 1, got {self.width}, "
                             f"{self.conv_layers}, {self.refine_channels}")


@dataclass
class AdditionOptions:
    hidden: int = 64
    layers: int = 2              # the stacked LSTM: 2 layers (the seed); the Grid LSTM: its depth
    tie_depth: bool = True       # Grid LSTM only (the paper's tied 2-LSTM)
    cell_output: str = "paper"


def check_patch(height: int, width: int, p: int) -> None:
    """A clear error for a patch size that does not tile an image of height x width."""
    if p < 1:
        raise ValueError(f"patch size must be >= 1, got {p}")
    if p > min(height, width):
        raise ValueError(f"patch size {p} is larger than the image ({width}x{height}); use a patch <= "
                         f"{min(height, width)}")
    if height % p or width % p:
        raise ValueError(f"image size {width}x{height} is not divisible by the patch size {p}; resize the "
                         f"images (options width/height) to multiples of {p}")


LOSSES = ("si_log", "l1")


@dataclass
class MonoDims:
    """Data shapes models are built for (saved in each run.json)."""

    height: int = 48             # depth input size
    width: int = 64
    init_depth: float = 2.0      # metres: depth models start here (the training split's median depth)
    digit_size: int = 8
    vocab: int = 13              # addition tokens: 10 digits, '+', '=', blank


_M = "reconbench.families.mono_depth.models"
MODELS: dict[str, ModelSpec] = {
    "grid_lstm_digits": ModelSpec("grid_lstm_digits", "3-LSTM over p x p patches, multi-directional layers, "
                                  "ReLU + softmax head", lazy(f"{_M}:build_grid_digits"), GridDigitsOptions,
                                  "digits", "class"),
    "lenet": ModelSpec("lenet", "LeNet-style CNN (2 conv + pool, 2 FC)", lazy(f"{_M}:build_lenet"), LeNetOptions,
                       "digits", "class"),
    "grid_lstm_addition": ModelSpec("grid_lstm_addition", "2-LSTM (time x depth), tied weights along depth",
                                    lazy(f"{_M}:build_grid_addition"), AdditionOptions, "tokens", "tokens"),
    "stacked_lstm": ModelSpec("stacked_lstm", "stacked LSTM (the seed's 2-layer baseline)",
                              lazy(f"{_M}:build_stacked_lstm"), AdditionOptions, "tokens", "tokens"),
    "grid_lstm_depth": ModelSpec("grid_lstm_depth", "3-LSTM over RGB patches, per-patch depth, pixel shuffle, "
                                 "refinement conv", lazy(f"{_M}:build_grid_depth"), GridDepthOptions, "rgb", "depth",
                                 losses=LOSSES),
    "eigen": ModelSpec("eigen", "Eigen et al. 2014 multi-scale CNN (coarse global + fine local)",
                       lazy(f"{_M}:build_eigen"), EigenOptions, "rgb", "depth", losses=LOSSES),
    "pretrained_depth": ModelSpec("pretrained_depth", "frozen ImageNet VGG16 encoder + conv or Grid LSTM context + "
                                  "coarse-to-fine decoder (Eigen & Fergus 2015 style)", lazy(f"{_M}:build_pretrained_depth"),
                                  PretrainedDepthOptions, "rgb", "depth", losses=LOSSES),
}


@dataclass
class MonoRunConfig(RunConfig):
    """One run: `mono_depth.models.<run>: {model, train, options, device, loss}`; `loss` (depth runs:
    "si_log" | "l1") is ignored by the digit and addition runs (cross-entropy)."""

    model: str = "grid_lstm_depth"
    loss: str = "si_log"

    @classmethod
    def registry(cls) -> dict[str, ModelSpec]:
        return MODELS

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {list(LOSSES)}, got {self.loss!r}")

    @property
    def task(self) -> str:
        return self.spec.input_kind

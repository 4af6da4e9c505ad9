"""The MVS family's models as data: each model's options dataclass and its registry entry.

Pure data (no torch): params are parsed against it when they load, so a misspelt option or an unknown
model fails before anything trains. The networks are in models.py / plane_sweep.py and imported only
when a model is built. Adding a model: its options dataclass and one `MODELS` entry here, its network in
models.py, and a run in params.yaml (`mvs.models`).

Every model's forward has one signature (the MVS family contract)::

    model(images (B,V,3,H,W) in [0,1], intrinsics (B,V,3,3) at (H,W), extrinsics (B,V,4,4)
          world-to-camera, depth_min (B,), depth_max (B,)) -> dict

with at least `depth` (B,H,W) and `confidence` (B,H,W) in [0,1] at full sample resolution, plus
model-specific entries that its loss in `losses.py` reads. View 0 is the reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reconbench.families.base import ModelSpec, RunConfig, lazy


@dataclass
class PlaneSweepOptions:
    """The classical baseline (plane_sweep.py)."""

    num_depth: int = 48          # D planes (the learned models default to 48 too)
    window: int = 5              # NCC patch side (odd)
    best_k: int = 0              # aggregate the best k source costs per plane; 0 = mean over all sources
    temperature: float = 0.1     # of the softmax turning costs into the confidence
    min_texture: float = 0.01    # reference patch std (intensity in [0,1]) below which confidence = 0
    eps: float = 1e-4            # added to the NCC variances

    def __post_init__(self) -> None:
        if self.num_depth < 3:
            raise ValueError(f"num_depth must be >= 3 (the sub-hypothesis fit needs neighbours), got {self.num_depth}")
        if self.window < 1 or self.window % 2 == 0:
            raise ValueError(f"window must be a positive odd number, got {self.window}")
        if self.best_k < 0 or self.temperature <= 0:
            raise ValueError(f"need best_k >= 0 and temperature > 0, got {self.best_k}, {self.temperature}")


@dataclass
class MVSNetOptions:
    num_depth: int = 48          # D fronto-parallel hypotheses, uniform in depth over [depth_min, depth_max]
    feat_base: int = 8           # channels of the first feature layer (MVSNet: 8)
    feat_out: int = 16           # feature channels C at 1/4 resolution (MVSNet: 32)
    reg_base: int = 8            # channels of the 3D U-Net's first level (MVSNet: 8)
    refine: bool = True          # depth-residual refinement network
    refine_channels: int = 16    # MVSNet: 32
    refine_resolution: str = "full"   # "full": on the upsampled depth | "cost": at the cost volume's (MVSNet: 1/4)
    feature_scale: int = 4       # cost volume at 1/feature_scale resolution (MVSNet: 4; 1 = full, for the benchmark)

    def __post_init__(self) -> None:
        if self.num_depth < 2:
            raise ValueError(f"num_depth must be >= 2, got {self.num_depth}")
        if self.refine_resolution not in ("full", "cost"):
            raise ValueError(f"refine_resolution must be 'full' or 'cost', got {self.refine_resolution!r}")
        if self.feature_scale not in (1, 2, 4):
            raise ValueError(f"feature_scale must be 1, 2 or 4, got {self.feature_scale}")


REFINEMENTS = ("none", "learned", "variational")


@dataclass
class RMVSNetOptions:
    """R-MVSNet (Yao et al. 2019). The defaults are this project's variant (MVSNet features, no conv
    before the GRUs, the cost not negated, a learned refinement, two-hot labels and a sub-hypothesis
    expectation); `paper` below lists the options of the published network."""

    num_depth: int = 48
    # hypotheses while training (0: num_depth). The paper trains at D = 128 and tests at 512 over the
    # same range: the GRUs share weights along depth, so D is free at test time; fewer training slices
    # make a step cheaper (time per step is about linear in D). Off by default: trained at 24 and tested
    # at 48 on the tabletops, both R-MVSNet runs scored far worse than at 48 throughout (README)
    train_num_depth: int = 0
    feat_base: int = 8
    feat_out: int = 16
    gru_channels: list[int] = field(default_factory=lambda: [16, 4, 2])   # R-MVSNet: 16, 4, 2
    features: str = "mvsnet"     # "mvsnet": MVSNet's 8-layer tower | "unet": the paper's 2D U-Net (UNetDS2GN)
    pre_conv: bool = False       # a 2D conv (feat_out -> gru_channels[0]) before the stacked GRUs (paper: yes)
    negate_cost: bool = False    # regularise -C, the paper's sign (a good match is a large input)
    sampling: str = "depth"      # hypotheses uniform in "depth" | "inverse_depth" (paper, for deep scenes)
    refine: str = "learned"      # "none" | "learned" (MVSNet's residual net) | "variational" (paper)
    refine_channels: int = 16
    refine_weight: float = 1.0   # weight of the L1 loss on the learned refined depth beside cross-entropy
    subhypothesis_window: int = 1   # depth = expectation over the WTA hypothesis +- this many (0 = plain WTA)
    label: str = "two_hot"       # cross-entropy target: "nearest" hypothesis (R-MVSNet) | "two_hot" (sub-interval)
    # Adam steps of the variational refinement (at test time only) and their size in units of the depth
    # range: benchmarks/bench_mvs_variational.py measured WTA-quantised toy depth 3.12 mm -> 1.23 mm MAE at
    # 10 steps of 0.001, and a drift back past the start by 50 (the energy's minimum is not the truth)
    variational_iters: int = 10
    variational_lr: float = 0.001
    # smoothness weight against the photometric (1 - ZNCC) term, on squared depth steps in units of the
    # depth range: per-pixel depths otherwise chase texture aliasing (measured on the test plane: 10 made
    # the error worse, 1000 halved it)
    variational_smooth: float = 1000.0
    variational_sigma: float = 1.0         # colour scale of the bilateral weights (L1 over RGB in [0,1])

    def __post_init__(self) -> None:
        if self.num_depth < 2:
            raise ValueError(f"num_depth must be >= 2, got {self.num_depth}")
        if self.train_num_depth != 0 and self.train_num_depth < 2:
            raise ValueError(f"train_num_depth must be 0 (= num_depth) or >= 2, got {self.train_num_depth}")
        if self.label not in ("nearest", "two_hot"):
            raise ValueError(f"label must be 'nearest' or 'two_hot', got {self.label!r}")
        if self.subhypothesis_window < 0:
            raise ValueError(f"subhypothesis_window must be >= 0, got {self.subhypothesis_window}")
        if not self.gru_channels:
            raise ValueError("gru_channels must list at least one GRU layer")
        if self.features not in ("mvsnet", "unet"):
            raise ValueError(f"features must be 'mvsnet' or 'unet', got {self.features!r}")
        if self.sampling not in ("depth", "inverse_depth"):
            raise ValueError(f"sampling must be 'depth' or 'inverse_depth', got {self.sampling!r}")
        if self.refine not in REFINEMENTS:
            raise ValueError(f"refine must be one of {REFINEMENTS}, got {self.refine!r}")
        if self.variational_iters < 0 or self.variational_lr <= 0 or self.variational_sigma <= 0:
            raise ValueError("need variational_iters >= 0, variational_lr > 0 and variational_sigma > 0")

    @classmethod
    def paper(cls, **overrides) -> "RMVSNetOptions":
        """The published network's choices (sizes as given, or overridden)."""
        return cls(**{"features": "unet", "pre_conv": True, "negate_cost": True, "refine": "variational",
                      "subhypothesis_window": 0, "label": "nearest", **overrides})


@dataclass
class CasMVSNetOptions:
    """A cascade of cost volumes at 1/4, 1/2 and full resolution (CasMVSNet: 48, 32, 8 hypotheses
    with interval ratios 4, 2, 1 of the finest interval (depth_max - depth_min) / num_depth, i.e.
    `num_depth: 192, hypotheses: [48, 32, 8], interval_ratios: [4, 2, 1]`; the defaults are smaller)."""

    num_depth: int = 48                                                   # finest-interval count over the range
    hypotheses: list[int] = field(default_factory=lambda: [16, 8, 4])     # per stage, coarse to fine
    interval_ratios: list[float] = field(default_factory=lambda: [3.0, 1.5, 0.75])
    feat_base: int = 8
    reg_base: int = 8
    stage_weights: list[float] = field(default_factory=lambda: [0.5, 1.0, 2.0])
    # each stage's L1 against the ground truth at "full" resolution (its depth upsampled) or at the
    # "stage"'s own resolution (the GT nearest-sampled down to it: the paper)
    loss_resolution: str = "full"

    def __post_init__(self) -> None:
        if self.loss_resolution not in ("full", "stage"):
            raise ValueError(f"loss_resolution must be 'full' or 'stage', got {self.loss_resolution!r}")
        n = len(self.hypotheses)
        if n < 1 or n > 3 or len(self.interval_ratios) != n or len(self.stage_weights) != n:
            raise ValueError(f"hypotheses, interval_ratios and stage_weights need the same length 1..3 "
                             f"(one per stage), got {self.hypotheses}, {self.interval_ratios}, {self.stage_weights}")
        if any(d < 2 for d in self.hypotheses):
            raise ValueError(f"every stage needs >= 2 hypotheses, got {self.hypotheses}")
        # stage 1 must span the whole range: hypotheses[0] * interval_ratios[0] finest intervals == num_depth
        if abs(self.hypotheses[0] * self.interval_ratios[0] - self.num_depth) > 1e-6:
            raise ValueError(
                f"stage 1 must cover the depth range: hypotheses[0] * interval_ratios[0] = "
                f"{self.hypotheses[0]} * {self.interval_ratios[0]} = {self.hypotheses[0] * self.interval_ratios[0]:g} "
                f"but num_depth = {self.num_depth}; choose num_depth divisible by interval_ratios[0] and set "
                f"hypotheses[0] = num_depth / interval_ratios[0]")



MODELS: dict[str, ModelSpec] = {
    "plane_sweep": ModelSpec("plane_sweep", "fronto-parallel plane sweep, windowed NCC, winner-take-all (no learning)",
                             lazy("reconbench.families.mvs.plane_sweep:build"), PlaneSweepOptions,
                             "views", "depth", learned=False),
    "mvsnet": ModelSpec("mvsnet", "2D CNN features, variance cost volume, 3D U-Net, soft-argmin, refinement",
                        lazy("reconbench.families.mvs.models:MVSNet.build"), MVSNetOptions, "views", "depth"),
    "rmvsnet": ModelSpec("rmvsnet", "MVSNet cost, stacked conv-GRU regularisation along depth, cross-entropy",
                         lazy("reconbench.families.mvs.models:RMVSNet.build"), RMVSNetOptions, "views", "depth"),
    "casmvsnet": ModelSpec("casmvsnet", "cascade of cost volumes at 1/4, 1/2, 1 resolution with narrowing ranges",
                           lazy("reconbench.families.mvs.models:CasMVSNet.build"), CasMVSNetOptions, "views",
                           "depth"),
}


@dataclass
class ModelRunConfig(RunConfig):
    """One model run of the MVS family: `mvs.models.<run name>: {model, train, options, device}`;
    `options` becomes the model's options dataclass above."""

    model: str = "mvsnet"

    @classmethod
    def registry(cls) -> dict[str, ModelSpec]:
        return MODELS

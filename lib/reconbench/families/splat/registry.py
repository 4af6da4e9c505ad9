"""The splat family's models as data: options dataclasses and registry entries (no torch here).

- `teacher2d`: the teacher ViT (patch 8, 64x64) pretrained on a 2D task, single views: semantic
  segmentation of the procedural classes plus depth. Stands in for DINOv3.
- `splatnet`: the feed-forward model (posed context views -> per-pixel Gaussians), with the
  backbone `frozen` / `full` / `lora`; `init_from` starts a run from another splatnet run (the
  teacher branch) and `freeze_reg_head` keeps its H_reg fixed, as the seed's student does.
- `per_scene`: per-scene optimised Gaussians (Feature-3DGS-like baseline), not learned: it is
  optimised at evaluation time on each test scene's context views.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reconbench.families.base import ModelSpec, RunConfig, lazy

MODES = ("frozen", "full", "lora")


@dataclass
class Teacher2DOptions:
    dim: int = 128
    depth: int = 6
    heads: int = 4
    decoder_width: int = 32
    depth_weight: float = 1.0      # L1 depth term next to the segmentation cross-entropy

    def __post_init__(self) -> None:
        if self.dim % self.heads or self.depth < 4:
            raise ValueError(f"teacher2d: dim {self.dim} must divide by heads {self.heads}, depth >= 4 (got {self.depth})")


@dataclass
class SplatNetOptions:
    mode: str = "lora"
    rank: int = 8
    teacher: str = "teacher"       # the teacher2d run whose weights the backbone starts from
    init_from: str = ""            # a splatnet run whose decoder / heads / tokens this run starts from
    freeze_reg_head: bool = False  # H_reg fixed (the student branch)
    window: int = 4                # W views per cross-view window
    intra_layers: int = 2          # L_s
    n_local: int = 2
    decoder_width: int = 32
    sem_dim: int = 8
    ins_dim: int = 8
    reg_dim: int = 32
    gaussian_stride: int = 2       # one Gaussian per stride x stride context pixels
    scale_max: float = 0.03        # Gaussian scale <= scale_max x depth
    depth_min: float = 0.1
    depth_max: float = 3.0
    context: int = 2               # the fewest context views of a training episode
    context_max: int = 0           # the most (0: = context); each step draws its count uniformly in
                                   # [context, context_max] from the step's seeded generator
    targets: int = 2               # target views rendered per episode
    tile_size: int = 8             # rasterizer tile edge (px)
    w_rgb: float = 1.0
    w_dssim: float = 0.2
    w_depth: float = 0.5
    w_ray: float = 0.2
    w_sem: float = 0.2
    w_ins: float = 0.05
    w_align: float = 0.05
    w_reg: float = 0.2

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"splatnet: mode {self.mode!r}; valid: {', '.join(MODES)}")
        if self.context < 1:
            raise ValueError(f"splatnet: context {self.context}: a view count must be >= 1")
        if self.context_max and self.context_max < self.context:
            raise ValueError(f"splatnet: context_max {self.context_max} < context {self.context} (the range is "
                             "[context, context_max]; 0 = context)")
        if self.window > self.longest:
            raise ValueError(f"splatnet: window {self.window} is larger than the longest context sequence "
                             f"({self.longest} views): cross-view attention would be global in every layer; "
                             "set window < context_max")
        if self.rank < 1 or self.targets < 1 or self.gaussian_stride < 1:
            raise ValueError("splatnet: rank, targets and gaussian_stride must be >= 1")
        if not 0 < self.depth_min < self.depth_max:
            raise ValueError(f"splatnet: need 0 < depth_min < depth_max, got {self.depth_min}, {self.depth_max}")


    @property
    def longest(self) -> int:
        """The most context views a training step sees."""
        return max(self.context, self.context_max)


INITS = ("pose", "depth")


@dataclass
class PerSceneOptions:
    """The per-scene baseline. Fair by default: it gets what the feed-forward model gets at test time, the
    context views' RGB and cameras. `init: depth` (Gaussians from the ground-truth context depth, the SfM-point
    stand-in) and `labels: true` (the context class masks as a loss) give it inputs the feed-forward model
    does not have: an oracle reference, labelled so in the report."""

    steps: int = 150               # optimisation steps per test scene (on its context views only)
    lr: float = 0.01
    stride: int = 2                # one Gaussian per stride x stride context pixels (at least)
    max_gaussians: int = 4096      # the stride grows until V (S / stride)^2 fits (0: no cap): a time budget
    init: str = "pose"             # "pose": on each pixel's ray at the z-depth of the point nearest to all
                                   # context optical axes (cameras only); "depth": at the ground-truth depth
    labels: bool = False           # cross-entropy against the context class masks (w_sem); else no semantics
    views_per_step: int = 2        # context views rendered per step (a random subset; 3DGS renders one)
    curve: list[int] = field(default_factory=list)   # steps at which the targets are also scored (time curve)
    scale: float = 0.01            # initial scale x depth
    opacity: float = 0.5
    w_dssim: float = 0.2
    w_sem: float = 0.2
    tile_size: int = 8

    def __post_init__(self) -> None:
        if self.steps < 0 or self.lr <= 0 or self.stride < 1 or self.views_per_step < 1 or self.max_gaussians < 0:
            raise ValueError("per_scene: need steps >= 0, lr > 0, stride >= 1, views_per_step >= 1, max_gaussians >= 0")
        if self.init not in INITS:
            raise ValueError(f"per_scene: init {self.init!r}; valid: {', '.join(INITS)}")
        if any(not 0 <= c <= self.steps for c in self.curve):
            raise ValueError(f"per_scene: curve steps {self.curve} must lie in [0, steps={self.steps}]")

    def stride_for(self, views: int, size: int) -> int:
        """The Gaussian stride for `views` context views of size x size (`max_gaussians`)."""
        s = self.stride
        while self.max_gaussians and s < size and views * (-(-size // s)) ** 2 > self.max_gaussians:
            s += 1
        return s

    @property
    def fair(self) -> bool:
        """Same inputs as the feed-forward model (RGB + cameras of the context views)."""
        return self.init == "pose" and not self.labels


MODELS: dict[str, ModelSpec] = {
    "teacher2d": ModelSpec("teacher2d", "small ViT (patch 8, 64x64) pretrained on 2D segmentation + depth",
                           lazy("reconbench.families.splat.models:build_teacher"), Teacher2DOptions,
                           input_kind="image", output_kind="segmentation+depth"),
    "splatnet": ModelSpec("splatnet", "feed-forward Gaussians from posed views (teacher-student, LoRA)",
                          lazy("reconbench.families.splat.models:build_splatnet"), SplatNetOptions,
                          input_kind="posed_views", output_kind="gaussians"),
    "per_scene": ModelSpec("per_scene", "per-scene optimised Gaussians on the context views (Feature-3DGS-like)",
                           lazy("reconbench.families.splat.models:build_per_scene"), PerSceneOptions,
                           input_kind="posed_views", output_kind="gaussians", learned=False),
}


@dataclass
class SplatRunConfig(RunConfig):
    @classmethod
    def registry(cls) -> dict[str, ModelSpec]:
        return MODELS

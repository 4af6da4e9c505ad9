"""Typed config of the mono-depth family (params.yaml section `mono_depth`).

    mono_depth:
      rooms:    {...}   RoomConfig: the procedural indoor rooms dataset@mono_depth renders
      data:     {...}   DataConfig: depth sample size, splits by scene, which ingested scenes are used
      digits:   {...}   DigitsConfig (scikit-learn's bundled 8x8 digits)
      addition: {...}   AdditionConfig (15-digit addition)
      models:   {<run>: {model, train, options, device, loss}}   MonoRunConfig per run (registry.py)
      eval:     {...}   EvalConfig

Field defaults are the `default` (CPU) profile; `profiles/tiny.yaml` and `profiles/large.yaml` hold the
tiny and large overrides.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reconbench.families.mono_depth.registry import MonoRunConfig, check_patch
from reconbench.synthetic.room import RoomConfig


@dataclass
class DataConfig:
    """Depth samples (dataset@mono_depth). Splits are by scene: the last `*_test` scenes of each sorted
    procedural set test, the `*_val` before them validate, the rest train. The tabletop test scenes are
    the MVS family's (same rule, same counts), so both families are scored on identical views."""

    height: int = 48
    width: int = 64
    room_test: int = 2
    room_val: int = 1
    tabletop_kind: str = "synthetic_tabletop"
    tabletop_test: int = 2
    tabletop_val: int = 1
    train_kinds: list[str] = field(default_factory=lambda: ["synthetic_ring"])  # other ingested scenes: train only
    real_kind: str = "rgbd"             # ingested real RGB-D frames: a test set, never trained on
    min_valid_share: float = 0.05       # a frame with less valid depth than this is skipped (logged)
    max_depth: float = 10.0             # depth above this (m) counts as unknown
    color_jitter: float = 0.0           # training frames: brightness x exp(U(-j, j)), each channel x exp(U(-j/4, j/4))
    # store the frozen ImageNet VGG16's maps of every training frame (and its mirror) once, for the
    # pretrained_depth runs with options.feature_cache (train_features_vgg16.npz)
    pretrained_features: bool = False
    # real RGB-D sources partly trained on: frame k (natural name order) of such a source trains unless
    # k % real_holdout_every == 0; the held-out frames stay in the `real` test split
    real_train_sources: list[str] = field(default_factory=list)
    real_holdout_every: int = 3

    def __post_init__(self) -> None:
        if not 0.0 <= self.color_jitter <= 1.0:
            raise ValueError(f"mono_depth.data.color_jitter must be in [0, 1], got {self.color_jitter}")
        if self.height < 8 or self.width < 8:
            raise ValueError(f"depth samples must be >= 8 px per side, got {self.width}x{self.height}")
        if min(self.room_test, self.room_val, self.tabletop_test, self.tabletop_val) < 0:
            raise ValueError("room_test, room_val, tabletop_test and tabletop_val must be >= 0")
        if self.real_holdout_every < 2:
            raise ValueError(f"mono_depth.data.real_holdout_every must be >= 2 (1 would hold out every frame), "
                             f"got {self.real_holdout_every}")
        if not 0.0 <= self.min_valid_share < 1.0:
            raise ValueError(f"min_valid_share must be in [0, 1), got {self.min_valid_share}")


@dataclass
class DigitsConfig:
    test_fraction: float = 0.2
    seed: int = 0
    max_shift: int = -1                 # pixels; -1 = the seed's 0-4 px on 28 px scaled to 8 px (1)

    def __post_init__(self) -> None:
        if not 0.0 < self.test_fraction < 1.0:
            raise ValueError(f"digits.test_fraction must be in (0, 1), got {self.test_fraction}")


@dataclass
class AdditionConfig:
    digits: int = 15
    n_test: int = 100
    seed: int = 0


@dataclass
class EvalConfig:
    min_depth: float = 0.05             # valid ground truth: min_depth < g <= max_depth (metres)
    max_depth: float = 10.0
    # depth = geometric mean of the frame's and its mirror's (mirrored back) prediction, for every model
    flip_average: bool = False
    bench_batch: int = 16               # ms_per_sample / peak_mem_mb: inference at the data size, fresh process
    bench_runs: int = 3
    bench_threads: int = 1
    figure_views: int = 3
    # real frames scored by NYU Depth v2's protocol (Eigen crop, depth in (1e-3, 10] m, predictions clamped):
    # fnmatch patterns of scene names
    nyu_protocol: list[str] = field(default_factory=lambda: ["nyu_frames_*", "rgbd_real_nyu"])
    bootstrap: int = 2000               # resamples of the frames for each 95% interval


def _default_models() -> dict[str, MonoRunConfig]:
    return {"lenet": MonoRunConfig(model="lenet")}


@dataclass
class MonoDepthConfig:
    rooms: RoomConfig = field(default_factory=RoomConfig)
    data: DataConfig = field(default_factory=DataConfig)
    digits: DigitsConfig = field(default_factory=DigitsConfig)
    addition: AdditionConfig = field(default_factory=AdditionConfig)
    models: dict[str, MonoRunConfig] = field(default_factory=_default_models)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        for name, run in self.models.items():
            if run.model == "grid_lstm_depth":
                try:
                    check_patch(self.data.height, self.data.width, run.options.patch)
                except ValueError as e:
                    raise ValueError(f"run {name!r}: {e} (mono_depth.data height/width)") from e
            if run.model == "pretrained_depth" and run.options.feature_cache and not self.data.pretrained_features:
                raise ValueError(f"run {name!r}: options.feature_cache needs mono_depth.data.pretrained_features: "
                                 "true (the dataset stage stores the encoder's features), or set feature_cache: false")
            if run.model in ("eigen", "pretrained_depth") and (self.data.height % 8 or self.data.width % 8):
                raise ValueError(f"run {name!r}: the {run.model} model needs mono_depth.data height and width divisible "
                                 f"by 8, got {self.data.width}x{self.data.height}")

"""Typed config of the splat family (params.yaml section `splat`).

    splat:
      data:   {...}   DataConfig: image size, splits, context / target views, real scenes
      models: {<run>: {model, train, options}}   SplatRunConfig per run (registry.py)
      eval:   {...}   EvalConfig: view counts of the Table-1 study, probe, timing

Field defaults are the `default` (CPU) profile; `profiles/tiny.yaml` and `profiles/large.yaml` hold the
tiny and large overrides.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reconbench.families.splat.registry import SplatRunConfig


@dataclass
class DataConfig:
    image_size: int = 64           # every view is resized to image_size x image_size (K scaled per axis)
    val_scenes: int = 1            # tabletop scenes from the end of the sorted list: val, then test
    test_scenes: int = 2
    real_scenes: list[str] = field(default_factory=lambda: ["fountain_p11", "temple_sparse_ring"])
    poses_source: str = "gt"       # real scenes: "gt" cameras or the poses stage's "sfm" estimate

    def __post_init__(self) -> None:
        if self.image_size < 16 or self.image_size % 8:
            raise ValueError(f"splat data.image_size must be a multiple of 8 (patch) and >= 16, got {self.image_size}")
        if self.val_scenes < 0 or self.test_scenes < 1:
            raise ValueError("splat data: need val_scenes >= 0 and test_scenes >= 1")
        if self.poses_source not in ("gt", "sfm"):
            raise ValueError(f"splat data.poses_source must be 'gt' or 'sfm', got {self.poses_source!r}")


@dataclass
class EvalConfig:
    views: list[int] = field(default_factory=lambda: [2, 4, 8, 16])  # context views (the seed's Table 1)
    targets: int = 2               # held-out target views per test scene
    episodes: int = 2              # context/target draws per test scene
    probe_steps: int = 150         # linear probe on the frozen backbone (2D, single views)
    probe_lr: float = 0.05
    # real frames no model saw (mOSD tabletop: rgb/, labels/), read by path at evaluation time (relative to the
    # repo root); "" or a missing folder: the real-image forgetting probe is skipped with one log line
    probe_frames: str = "../shared/data/rgbd_osd_tabletop"
    probe_bootstrap: int = 500     # resamples over frames for the intervals
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.views:
            raise ValueError("splat eval: views is empty; list the context-view counts to score, e.g. [2, 4, 8, 16]")
        if min(self.views) < 1:
            raise ValueError(f"splat eval: views {self.views}: a view count of {min(self.views)}; every count must be >= 1")
        if self.targets < 1 or self.episodes < 1:
            raise ValueError("splat eval: targets and episodes must be >= 1")


def _default_models() -> dict[str, SplatRunConfig]:
    return {"teacher": SplatRunConfig(model="teacher2d")}


@dataclass
class SplatConfig:
    data: DataConfig = field(default_factory=DataConfig)
    models: dict[str, SplatRunConfig] = field(default_factory=_default_models)
    eval: EvalConfig = field(default_factory=EvalConfig)

    @property
    def poses_source(self) -> str:
        return self.data.poses_source

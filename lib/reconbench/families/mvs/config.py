"""Typed config of the MVS family (section `mvs`: `params/mvs.yaml`, merged with the `tabletop` it shares
with ingest in params.yaml).

    mvs:
      tabletop: {...}      TabletopConfig: the procedural scenes (also the options of the ingest
                           source of kind `synthetic_tabletop`; keep the two in step)
      data:     {...}      DataConfig: samples, view selection, splits, real scenes
      models:   {<run>: {model, train, options}}   ModelRunConfig per run (registry.py)
      fusion:   {...}      FusionConfig
      eval:     {...}      EvalConfig

Field defaults are the `default` (CPU) profile; `profiles/tiny.yaml` and `profiles/large.yaml` hold the
tiny and large overrides.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reconbench.families.base import check_run_names
from reconbench.families.mvs.registry import ModelRunConfig
from reconbench.synthetic.tabletop import TabletopConfig


@dataclass
class ViewSelectionConfig:
    """MVSNet's view-selection score s(i, j) = sum over sparse points p seen by both views of G(theta_ij(p)),
    theta the angle between the rays from the two camera centres to p, and
    G(theta) = exp(-(theta - theta0)^2 / (2 sigma^2)), sigma = sigma1 if theta <= theta0 else sigma2 (degrees)."""

    theta0_deg: float = 5.0
    sigma1_deg: float = 1.0
    sigma2_deg: float = 10.0
    min_score: float = 1e-3      # a source whose score is below this does not overlap: skipped, logged
    sparse_points: int = 3000    # synthetic scenes: points drawn from the GT depth maps as the "sparse" cloud


@dataclass
class DataConfig:
    """How samples are built (dataset@mvs). The hypothesis count D is each model's option (`num_depth`):
    a sample carries the depth range, and every model spreads its own D planes over it."""

    n_src: int = 2                      # N source views per sample (V = N + 1)
    height: int = 96                    # training resolution at which synthetic samples are stored
    width: int = 128
    size_multiple: int = 32             # every stored H, W is a multiple of this (networks downsample)
    depth_margin: float = 0.05          # the depth range is widened by this share on both sides
    depth_percentiles: tuple[float, float] = (1.0, 99.0)   # of the reference's GT depth / visible sparse points
    val_scenes: int = 1                 # tabletop scenes (from the end of the sorted list) for validation
    test_scenes: int = 2                # ... and for testing; the rest train
    neighbors: int = 6                  # neighbour views stored per reference for fusion
    real_scenes: list[str] = field(default_factory=lambda: ["fountain_p11", "herzjesu_p8", "temple_sparse_ring"])
    real_long_side: int = 256           # real scenes are stored with this long side (rounded to size_multiple)
    stereo_scenes: list[str] = field(default_factory=lambda: ["cones"])   # rectified pairs (kind middlebury_stereo)
    stereo_width: int = 224             # the rectified pair is stored at this width (height keeps the aspect)
    poses_source: str = "gt"            # "gt": scene cameras; "sfm": data/poses/<scene>/cameras.parquet
    max_triangulated: int = 20000       # real scenes: cap on points triangulated from the GT cameras
    view_selection: ViewSelectionConfig = field(default_factory=ViewSelectionConfig)

    def __post_init__(self) -> None:
        if self.n_src < 1:
            raise ValueError(f"n_src must be >= 1, got {self.n_src}")
        for name in ("height", "width", "real_long_side", "stereo_width"):
            v = getattr(self, name)
            if v < self.size_multiple or v % self.size_multiple:
                raise ValueError(f"{name}={v} must be a positive multiple of size_multiple={self.size_multiple}")
        if self.poses_source not in ("gt", "sfm"):
            raise ValueError(f"poses_source must be 'gt' or 'sfm', got {self.poses_source!r}")
        lo, hi = self.depth_percentiles
        if not 0 <= lo < hi <= 100:
            raise ValueError(f"depth_percentiles must satisfy 0 <= lo < hi <= 100, got {self.depth_percentiles}")


@dataclass
class FusionConfig:
    """Geometric-consistency depth fusion (MVSNet / Gipuma style)."""

    min_consistent: int = 2      # K: a pixel needs at least K consistent neighbour views
    reproj_px: float = 1.0       # forward-backward reprojection error below this (pixels)
    rel_depth: float = 0.01      # relative depth difference below this
    min_confidence: float = 0.3  # per-pixel confidence threshold
    neighbors: int = 6           # neighbour views checked per reference (best by view-selection score)

    def __post_init__(self) -> None:
        if self.min_consistent < 0 or self.reproj_px <= 0 or self.rel_depth <= 0:
            raise ValueError("fusion: need min_consistent >= 0, reproj_px > 0, rel_depth > 0")
        if not 0 <= self.min_confidence <= 1:
            raise ValueError(f"fusion: min_confidence must be in [0, 1], got {self.min_confidence}")


@dataclass
class EvalConfig:
    """evaluate@mvs: metric parameters (scene units: metres)."""

    spacing: float = 0.002                # thinning radius (DTU: the fused cloud only) or grid cell (both clouds)
    thinning: str = "radius"              # "radius": DTU's procedure (metrics.points.prepare_clouds) | "grid"
    # distances >= this are excluded from acc/comp (DTU: `< max_dist`). DTU's 20 mm is ~100 pixel footprints
    # at its 1600 x 1200 px; at the default 128 x 96 px one footprint is ~5 mm, so 20 mm (4 footprints) would
    # drop every hole wider than 4 px from completeness: the default is 50 mm (~10 footprints, as real_outlier_px)
    outlier_cut: float = 0.05
    cut_sensitivity: list[float] = field(default_factory=list)   # further cuts scored for the report's table
    fscore_tau: float = 0.005
    depth_thresholds: list[float] = field(default_factory=lambda: [0.002, 0.004, 0.008])
    gt_points: int = 600000               # points sampled from the GT mesh (those seen by a view are kept)
    gt_visibility_tol: float = 0.01       # relative depth tolerance of that visibility test
    batch_size: int = 4
    figure_views: int = 3                 # reference/depth/error/confidence figures per model
    # real scenes differ in scale (fountain ~10 m, temple ~0.1 m): their spacing, outlier cut and F-score
    # tau are given in pixel footprints (median depth / focal length of the stored views)
    real_spacing_px: float = 1.0
    real_outlier_px: float = 10.0
    real_tau_px: float = 2.0
    bench_runs: int = 3                   # timed forward passes per model for sec_per_view / peak_mem_mb
    bench_height: int = 192               # the one fixed resolution (and V = n_src + 1) of the benchmark
    bench_width: int = 256
    bench_threads: int = 1
    render_scale: float = 2.0             # fused clouds are splatted into a reference camera this much larger

    def __post_init__(self) -> None:
        if self.spacing < 0 or self.outlier_cut <= 0 or self.fscore_tau <= 0 or any(c <= 0 for c in self.cut_sensitivity):
            raise ValueError("eval: need spacing >= 0, outlier_cut > 0, fscore_tau > 0, cut_sensitivity > 0")
        if self.thinning not in ("radius", "grid"):
            raise ValueError(f"mvs.eval.thinning must be 'radius' (DTU's procedure) or 'grid', got {self.thinning!r}")


def _default_models() -> dict[str, ModelRunConfig]:
    return {"plane_sweep": ModelRunConfig(model="plane_sweep")}


@dataclass
class MVSConfig:
    tabletop: TabletopConfig = field(default_factory=TabletopConfig)
    data: DataConfig = field(default_factory=DataConfig)
    models: dict[str, ModelRunConfig] = field(default_factory=_default_models)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        check_run_names(self.models, "models")

    @property
    def poses_source(self) -> str:
        """Which cameras real scenes use ("gt" | "sfm"); read by the family stage runner."""
        return self.data.poses_source


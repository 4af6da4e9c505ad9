"""Typed config of the volumetric family (params section `volumetric`), seed 003.

params.yaml's `volumetric` section is the source of truth for every profile (its `models` runs
are sized for the CPU budget); field defaults here are what a missing key falls back to. One `VolumetricConfig` describes a whole run of the family:
the tree generator, the renderer, the dataset, every trained model and the evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reconbench.families.base import check_run_names
from reconbench.families.volumetric.registry import LossOptions, ModelRunConfig
from reconbench.synthetic.trees import SPECIES, RenderConfig, ScanSimConfig, TreeGenConfig  # noqa: F401 (the generator's own configs)
from reconbench.training import TrainConfig

@dataclass
class DataConfig:
    """The D2D / D3D samples (dataset@volumetric).

    grid:           voxels per side G (seed: 64 and 128; the CPU default is 32)
    grid_extent:    side of the voxel cube in unit-cube units, centred on the tree's bounding cylinder
                    (a 0.6 tree in a 0.66 cube leaves a voxel of margin at 32^3 and gives the tree
                    the whole grid instead of 60% of it)
    views_per_tree: views used per tree, evenly spaced over the ring (24 = all of the seed's views)
    d2d_input:      M2D input channels: "rgb" (3), "depth" (1) or "rgbd" (4)
    d3d_input:      tree the partial grid is carved from: "leafy" (seed's occluded setting) or "leafless"
    target:         ground-truth grid: "skeleton" (bark only, the seed's target) or "full" (bark + leaves)
    splits:         share of trees per split; no tree is in two splits
    n_points:       surface points sampled from the leafless tree per sample (seed: 1000)
    image_size:     side of the D2D input image in pixels (crop of the render around the voxel cube)
    depth_size:     side in pixels of the depth image the D3D input is carved from (the same crop of
                    the seed's 90 degree camera; ~5 rays per voxel side at 32^3 so thin twigs are hit)
    shard_size:     samples per .npz array shard
    export_binvox:  also write each sample's grids as .binvox (an export format, not read back)
    scan:           the scan-like D3D inputs (simulated laser scans, ScanSimConfig); runs read them with
                    `input: scan`
    """

    grid: int = 32
    grid_extent: float = 0.66
    views_per_tree: int = 6
    d2d_input: str = "rgb"
    d3d_input: str = "leafy"
    target: str = "skeleton"
    splits: dict[str, float] = field(default_factory=lambda: {"train": 0.7, "val": 0.15, "test": 0.15})
    n_points: int = 1000
    image_size: int = 64
    depth_size: int = 160
    shard_size: int = 256
    export_binvox: bool = False
    scan: ScanSimConfig = field(default_factory=ScanSimConfig)

    def __post_init__(self) -> None:
        if self.grid < 8:
            raise ValueError(f"grid must be >= 8 voxels per side, got {self.grid}")
        if self.d2d_input not in ("rgb", "depth", "rgbd"):
            raise ValueError(f"d2d_input must be 'rgb', 'depth' or 'rgbd', got {self.d2d_input!r}")
        if self.d3d_input not in ("leafy", "leafless"):
            raise ValueError(f"d3d_input must be 'leafy' or 'leafless', got {self.d3d_input!r}")
        if self.target not in ("skeleton", "full"):
            raise ValueError(f"target must be 'skeleton' or 'full', got {self.target!r}")
        if set(self.splits) != {"train", "val", "test"} or any(v < 0 for v in self.splits.values()) \
                or abs(sum(self.splits.values()) - 1) > 1e-6:
            raise ValueError(f"splits must give non-negative shares for exactly train/val/test summing to 1, "
                             f"got {self.splits}")
        if not 0.3 <= self.grid_extent <= 1.0:
            raise ValueError(f"grid_extent must be in [0.3, 1.0] (the cube lies inside the unit cube), "
                             f"got {self.grid_extent}")
        if self.views_per_tree < 1 or self.n_points < 1 or self.image_size < 16 or self.depth_size < 16:
            raise ValueError("views_per_tree and n_points must be >= 1, image_size and depth_size >= 16")

    @property
    def image_channels(self) -> int:
        return {"rgb": 3, "depth": 1, "rgbd": 4}[self.d2d_input]


@dataclass
class RealTreesConfig:
    """Sim-to-real rows: laser scans completed by the synthetic-trained M3D runs.

    source: the ingest source (kind `pointcloud`) whose scenes hold the scans (data/scenes/<source>_*)
    runs:   the model runs (keys of `models`, partial-grid input) that complete the scans, one row each
    (the scans are viewed with data.scan.hpr_factor, as the simulated scans are)
    """

    enabled: bool = True
    source: str = "trees_real"
    runs: list[str] = field(default_factory=lambda: ["m3d_s_wbce"])


@dataclass
class EvalConfig:
    """evaluate@volumetric.

    thresholds:    the seed's fixed thresholds, reported in every table
    sweep:         [start, stop, step] of the fine threshold sweep for curves and calibration
    fscore_tau:    F-score distance for point / mesh outputs, in grid-cube units ([0, 1]^3)
    emd_points:    points per cloud for the (exact, POT) EMD metric
    dcd_alpha:     alpha of the density-aware Chamfer metric, on plain distances in grid-cube units
                   (the point losses' default, ~ 1 / typical point spacing)
    n_figure_trees: test samples drawn in the qualitative figure
    batch_size:    inference batch size
    """

    thresholds: list[float] = field(default_factory=lambda: [0.3, 0.4, 0.5, 0.55])
    sweep: list[float] = field(default_factory=lambda: [0.05, 0.95, 0.025])
    fscore_tau: float = 0.02
    emd_points: int = 500
    dcd_alpha: float = 40.0
    n_figure_trees: int = 4
    batch_size: int = 16
    real_trees: RealTreesConfig = field(default_factory=RealTreesConfig)

    def __post_init__(self) -> None:
        if not self.dcd_alpha > 0:
            raise ValueError(f"volumetric.eval.dcd_alpha must be > 0, got {self.dcd_alpha}")


def _run(model: str, loss: str, steps: int, image: str = "leafy", lr: float = 2e-3, **kw) -> ModelRunConfig:
    return ModelRunConfig(model=model, loss=loss, image=image, **kw,
                          train=TrainConfig(steps=steps, batch_size=8, lr=lr, checkpoint_every=50,
                                            val_every=50, log_every=10))


def default_runs() -> dict[str, ModelRunConfig]:
    """Every rendered-input run the seed's studies need, keyed by run name, with the equal budget of params.yaml's
    default profile (100 steps of batch 8 each); the scan-input run needs data.scan.enabled, so it is in
    params.yaml only."""
    return {
        "m3d_s_wbce": _run("m3d_s", "wbce", 100),
        "m3d_s_bce": _run("m3d_s", "bce", 100),
        "m3d_s_f1": _run("m3d_s", "f1", 100),
        "m3d_s_hybrid": _run("m3d_s", "hybrid", 100),
        "m3d_ns_wbce": _run("m3d_ns", "wbce", 100),
        "m3d_d_wbce": _run("m3d_d", "wbce", 100),
        "m2d_voxel_leafy": _run("m2d_voxel", "wbce", 100, "leafy", 1e-3),
        "m2d_voxel_leafy_bce": _run("m2d_voxel", "bce", 100, "leafy", 1e-3),
        "m2d_voxel_leafless": _run("m2d_voxel", "wbce", 100, "leafless", 1e-3),
        "m2d_points": _run("m2d_points", "chamfer", 100, "leafless", 1e-3),
        "m2d_points_emd": _run("m2d_points", "emd", 100, "leafless", 1e-3),
        "m2d_points_dcd": _run("m2d_points", "dcd", 100, "leafless", 1e-3, loss_options=LossOptions(dcd_alpha=10.0)),
        "m2d_mesh": _run("m2d_mesh", "chamfer", 100, "leafless", 1e-3),
    }


def check_equal_budgets(models: dict[str, ModelRunConfig]) -> None:
    """The studies compare runs of the same output kind (voxel runs in studies 1-3; point and mesh decoders
    with each other): those must train for the same steps at the same batch size, or a verdict would favour
    the run with more budget. Raises ValueError naming the runs and their budgets."""
    groups: dict[str, dict[str, tuple[int, int]]] = {}
    for name, run in models.items():
        kind = "voxel" if run.spec.output_kind == "voxel" else "points/mesh"
        groups.setdefault(kind, {})[name] = (run.train.steps, run.train.batch_size)
    for kind, budgets in groups.items():
        if len(set(budgets.values())) > 1:
            listed = ", ".join(f"{n}: {s} steps x batch {b}" for n, (s, b) in sorted(budgets.items()))
            raise ValueError(f"models: the {kind} runs are compared in one study but have unequal budgets "
                             f"({listed}); give them the same train.steps and train.batch_size")


@dataclass
class VolumetricConfig:
    trees: TreeGenConfig = field(default_factory=TreeGenConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    data: DataConfig = field(default_factory=DataConfig)
    models: dict[str, ModelRunConfig] = field(default_factory=default_runs)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        check_run_names(self.models, "models")
        check_equal_budgets(self.models)
        rt = self.eval.real_trees
        if rt.enabled:
            if not rt.runs:
                raise ValueError("eval.real_trees.runs is empty; list the runs that complete the scans or set "
                                 "eval.real_trees.enabled: false")
            for name in rt.runs:
                if name not in self.models:
                    raise ValueError(f"eval.real_trees.runs: {name!r} is not a configured run; configured runs: "
                                     f"{sorted(self.models)}")
                if self.models[name].spec.input_kind != "partial":
                    raise ValueError(f"eval.real_trees.runs: {name!r} is an image model; scans need a partial-grid "
                                     f"(M3D) run")
        scan_runs = sorted(n for n, r in self.models.items() if r.input == "scan")
        if scan_runs and not self.data.scan.enabled:
            raise ValueError(f"models {scan_runs} read input: scan but data.scan.enabled is false; enable it or "
                             f"give them input: render")

"""Typed config of the volumetric family (params section `volumetric`), seed 003.

params.yaml's `volumetric` section is the source of truth for every profile (its `models` runs
are sized for the CPU budget); field defaults here are what a missing key falls back to. One `VolumetricConfig` describes a whole run of the family:
the tree generator, the renderer, the dataset, every trained model and the evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reconbench.families.volumetric.registry import ModelRunConfig
from reconbench.training import TrainConfig

SPECIES = ("olive", "maple", "walnut", "pine", "linden")


@dataclass
class TreeGenConfig:
    """Procedural trees (reconbench.synthetic.trees), in place of the seed's Blender/Grove plugin.

    n_trees:       trees generated (split by tree into train/val/test by the dataset stage)
    species:       presets used, cycled over trees so every species is equally represented
    flushes:       [min, max] growth flushes per tree (seed: 3-7), drawn uniformly per tree
    prune_height:  lateral branches starting below this share of the tree height are removed (seed: 0.4)
    scale:         the tree's largest extent (height or crown diameter) in the unit cube (seed: 0.6)
    bark_sides:    sides of each tapered-cylinder segment of the bark mesh
    leaf_density:  multiplier on the species' leaves per outer-twig node (1 = the preset's foliage)
    max_segments:  cap on skeleton segments per tree (keeps meshes and voxelisation bounded)
    seed_offset:   added to the global seed, so a second tree set can be drawn without changing `seed`
    """

    n_trees: int = 150
    species: list[str] = field(default_factory=lambda: list(SPECIES))
    flushes: list[int] = field(default_factory=lambda: [3, 7])
    prune_height: float = 0.4
    scale: float = 0.6
    bark_sides: int = 6
    leaf_density: float = 1.0
    max_segments: int = 2500
    seed_offset: int = 0

    def __post_init__(self) -> None:
        bad = sorted(set(self.species) - set(SPECIES))
        if bad or not self.species:
            raise ValueError(f"species {bad or self.species} unknown/empty; valid species: {list(SPECIES)}")
        if len(self.flushes) != 2 or not 1 <= self.flushes[0] <= self.flushes[1]:
            raise ValueError(f"flushes must be [min, max] with 1 <= min <= max, got {self.flushes}")
        if not 0 < self.scale <= 1:
            raise ValueError(f"scale must be in (0, 1] so the tree fits the unit cube, got {self.scale}")
        if not 0 <= self.prune_height < 1:
            raise ValueError(f"prune_height must be in [0, 1), got {self.prune_height}")
        if self.n_trees < 1 or self.bark_sides < 3:
            raise ValueError(f"n_trees must be >= 1 and bark_sides >= 3 (got {self.n_trees}, {self.bark_sides})")


@dataclass
class RenderConfig:
    """Camera ring around the tree (seed: 24 views, 15 degrees apart, 1.5 m, 90 degree FOV).

    image_size: square render size in pixels for the scene images written by ingest and for the
                depth image the D3D input is carved from (high enough that every voxel is hit by
                several rays; the D2D network input is resized to `data.image_size`)
    light:      direction the light comes from (world, z up) for the Lambert shading of the RGB images
    """

    n_views: int = 24
    view_step_deg: float = 15.0
    distance: float = 1.5
    fov_deg: float = 90.0
    image_size: int = 128
    light: list[float] = field(default_factory=lambda: [0.4, -0.6, 0.7])

    def __post_init__(self) -> None:
        if self.n_views < 1 or self.image_size < 8:
            raise ValueError(f"n_views must be >= 1 and image_size >= 8 (got {self.n_views}, {self.image_size})")
        if not 10 <= self.fov_deg < 170 or self.distance <= 0.9:
            raise ValueError(f"fov_deg must be in [10, 170) and distance > 0.9 (outside the unit cube), "
                             f"got {self.fov_deg}, {self.distance}")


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
    """Sim-to-real row: laser scans completed by the synthetic-trained M3D model.

    source:     the ingest source (kind `pointcloud`) whose scenes hold the scans (data/scenes/<source>_*)
    run:        the model run (a key of `models`) that completes the scans
    hpr_factor: open3d hidden-point-removal radius = hpr_factor * camera distance (larger keeps more)
    """

    enabled: bool = True
    source: str = "trees_real"
    run: str = "m3d_s_wbce"
    hpr_factor: float = 100.0


@dataclass
class EvalConfig:
    """evaluate@volumetric.

    thresholds:    the seed's fixed thresholds, reported in every table
    sweep:         [start, stop, step] of the fine threshold sweep for curves and calibration
    fscore_tau:    F-score distance for point / mesh outputs, in grid-cube units ([0, 1]^3)
    emd_points:    points per cloud for the (exact, POT) EMD metric
    n_figure_trees: test samples drawn in the qualitative figure
    batch_size:    inference batch size
    """

    thresholds: list[float] = field(default_factory=lambda: [0.3, 0.4, 0.5, 0.55])
    sweep: list[float] = field(default_factory=lambda: [0.05, 0.95, 0.025])
    fscore_tau: float = 0.02
    emd_points: int = 500
    n_figure_trees: int = 4
    batch_size: int = 16
    real_trees: RealTreesConfig = field(default_factory=RealTreesConfig)


def _run(model: str, loss: str, steps: int, image: str = "leafy", lr: float = 2e-3) -> ModelRunConfig:
    return ModelRunConfig(model=model, loss=loss, image=image,
                          train=TrainConfig(steps=steps, batch_size=8, lr=lr, checkpoint_every=50,
                                            val_every=50, log_every=10))


def default_runs() -> dict[str, ModelRunConfig]:
    """Every run the seed's three studies need, keyed by run name, with the step counts of params.yaml's
    default profile (the main run M3D-S + WBCE gets 200 steps, every study run 80)."""
    return {
        "m3d_s_wbce": _run("m3d_s", "wbce", 200),
        "m3d_s_bce": _run("m3d_s", "bce", 80),
        "m3d_s_f1": _run("m3d_s", "f1", 80),
        "m3d_s_hybrid": _run("m3d_s", "hybrid", 80),
        "m3d_ns_wbce": _run("m3d_ns", "wbce", 80),
        "m3d_d_wbce": _run("m3d_d", "wbce", 80),
        "m2d_voxel_leafy": _run("m2d_voxel", "wbce", 80, "leafy", 1e-3),
        "m2d_voxel_leafless": _run("m2d_voxel", "wbce", 80, "leafless", 1e-3),
        "m2d_points": _run("m2d_points", "chamfer", 80, "leafless", 1e-3),
        "m2d_mesh": _run("m2d_mesh", "chamfer", 80, "leafless", 1e-3),
    }


@dataclass
class VolumetricConfig:
    trees: TreeGenConfig = field(default_factory=TreeGenConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    data: DataConfig = field(default_factory=DataConfig)
    models: dict[str, ModelRunConfig] = field(default_factory=default_runs)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        if self.eval.real_trees.enabled and self.eval.real_trees.run not in self.models:
            raise ValueError(f"eval.real_trees.run {self.eval.real_trees.run!r} is not a configured run; "
                             f"configured runs: {sorted(self.models)}")

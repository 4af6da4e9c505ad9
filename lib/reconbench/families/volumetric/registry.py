"""The volumetric family's models as data (seed 003): options, data dims, losses and registry entries.

Pure data (no torch): params are parsed against it when they load, so a misspelt model option, loss
option or an unknown model / loss pairing fails before anything trains. The networks are in models.py
(imported when a model is built), the losses in losses.py. Adding a model: its options dataclass (or an
existing one) and one `MODELS` entry here, its builder in models.py, a run in params.yaml.

Input kinds: "partial" (the (G,G,G) partial grid, M3D) or "image" (the (C,S,S) view, M2D);
output kinds: "voxel" (G^3 logits), "points" (P x 3) or "mesh" (template vertices).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reconbench.families.base import ModelSpec, RunConfig, lazy

VOXEL_LOSSES = ("bce", "wbce", "f1", "masked_l1", "hybrid")
POINT_LOSSES = ("chamfer", "emd", "dcd")


@dataclass
class M3DOptions:
    """3D encoder-decoder (seed 4.2). `widths[i]` channels at level i, each level 1/2 the resolution.

    widths:           encoder channels per level (seed, large profile: [64, 128, 256]); the grid size
                      must be a multiple of 2**len(widths) (the network's stride)
    convs_per_level:  3x3x3 convolutions per block (seed: 1; 2 with batch norm trains far better here)
    batch_norm:       BatchNorm3d after every convolution
    one_hot:          encode the input {free 0, unknown 0.5, occupied 1} as three indicator channels
                      instead of one scalar channel (the seed feeds the scalar)
    deep_extra_levels / deep_extra_convs: what M3D-D adds to the same widths (another level at twice
                      the last width, and more convolutions per block); ignored by m3d_s and m3d_ns
    """

    widths: list[int] = field(default_factory=lambda: [16, 32, 64])
    convs_per_level: int = 2
    batch_norm: bool = True
    one_hot: bool = True
    deep_extra_levels: int = 1
    deep_extra_convs: int = 1

    def __post_init__(self) -> None:
        if not self.widths or any(w < 1 for w in self.widths):
            raise ValueError(f"widths must be a non-empty list of positive ints, got {self.widths}")
        if self.convs_per_level < 1 or self.deep_extra_levels < 0 or self.deep_extra_convs < 0:
            raise ValueError("convs_per_level must be >= 1 and deep_extra_* >= 0")


@dataclass
class M2DOptions:
    """ResNet18 image encoder -> latent -> fully connected decoder (seed 4.1).

    base_width:     channels of the first ResNet stage (ResNet18: 64; stages use 1x, 2x, 4x, 8x)
    latent:         size of the latent vector (seed: 512)
    hidden:         decoder hidden layer widths after the latent (seed: [1024, 2048, 4096, 4096, 8096])
    n_vertices_subdiv: icosphere subdivisions of the mesh template (2 -> 162 vertices, 320 faces)
    template_radius: radius of the template sphere in grid-cube units, centred at (0.5, 0.5, 0.5)
    """

    base_width: int = 32
    latent: int = 512
    hidden: list[int] = field(default_factory=lambda: [512, 1024])
    n_vertices_subdiv: int = 2
    template_radius: float = 0.3

    def __post_init__(self) -> None:
        if self.base_width < 1 or self.latent < 1 or any(h < 1 for h in self.hidden):
            raise ValueError("base_width, latent and hidden widths must be positive")


@dataclass(frozen=True)
class Dims:
    """Data shapes a model is built for (read from the dataset, saved with the model)."""

    grid: int                 # G of the (G, G, G) voxel grids
    image_channels: int = 3   # C of the (C, S, S) images
    image_size: int = 64      # S
    n_points: int = 1000      # P of the (P, 3) ground-truth points


@dataclass
class LossOptions:
    """Options of the losses (params `volumetric.models.<run>.loss_options`).

    pos_weight:    WBCE weight of occupied voxels relative to free ones; 0 = from the occupancy
                   frequency f of the training targets: ((1 - f) / f) ** weight_power
    weight_power:  1 = the full inverse-frequency ratio, 0.5 = its square root (a moderate weight,
                   which keeps probabilities calibrated enough to threshold)
    f1_weight:     weight of the soft-F1 term in the hybrid loss (hybrid = WBCE + f1_weight * F1 loss)
    dcd_alpha:     density-aware Chamfer temperature alpha (Wu et al. 2021 use 1000 on squared
                   distances of unit-scale shapes; here on plain distances, so ~ 1 / typical spacing)
    mesh_edge_weight: weight of the mean squared edge length regulariser of the mesh decoder
    """

    pos_weight: float = 0.0
    weight_power: float = 0.5
    f1_weight: float = 1.0
    dcd_alpha: float = 40.0
    mesh_edge_weight: float = 0.1

    def __post_init__(self) -> None:
        if self.pos_weight < 0 or self.weight_power < 0 or self.f1_weight < 0:
            raise ValueError("pos_weight, weight_power and f1_weight must be >= 0")
        if self.dcd_alpha <= 0:
            raise ValueError("dcd_alpha must be > 0")


def _entry(name: str, summary: str, options: type, input_kind: str, output_kind: str) -> ModelSpec:
    losses = VOXEL_LOSSES if output_kind == "voxel" else POINT_LOSSES
    return ModelSpec(name, summary, lazy(f"reconbench.families.volumetric.models:{name}"), options,
                     input_kind, output_kind, losses=losses)


MODELS: dict[str, ModelSpec] = {
    "m3d_s": _entry("m3d_s", "M3D-S: 3D conv encoder-decoder with skip connections (seed M64S)",
                    M3DOptions, "partial", "voxel"),
    "m3d_ns": _entry("m3d_ns", "M3D-NS: the same without skip connections (seed M64NS)",
                     M3DOptions, "partial", "voxel"),
    "m3d_d": _entry("m3d_d", "M3D-D: deeper, one more level and more convolutions per block (seed M64D)",
                    M3DOptions, "partial", "voxel"),
    "m2d_voxel": _entry("m2d_voxel", "M2D voxel: ResNet18 -> FC decoder -> G^3 occupancy",
                        M2DOptions, "image", "voxel"),
    "m2d_points": _entry("m2d_points", "M2D points: ResNet18 -> FC decoder -> P x 3 points",
                         M2DOptions, "image", "points"),
    "m2d_mesh": _entry("m2d_mesh", "M2D mesh: ResNet18 -> FC decoder -> offsets of a fixed icosphere template",
                       M2DOptions, "image", "mesh"),
}


@dataclass
class ModelRunConfig(RunConfig):
    """One trained run of the family: params `volumetric.models.<run_name>`.

    model:   a key of MODELS
    loss:    one of the model's losses (VOXEL_LOSSES for voxel outputs, POINT_LOSSES for points/meshes)
    image:   which view the M2D models see: "leafy" or "leafless" (ignored by M3D, which reads `partial`)
    input:   which D3D input an M3D model reads: "render" (carved from the rendered depth image, the seed's
             setting) or "scan" (a simulated laser scan seen from the view, data.scan; its target is the
             voxelised full scan, as on the real scans)
    train:   the generic training loop's config
    options: the model's options (M3DOptions or M2DOptions), typed when params load
    loss_options: LossOptions, typed when params load
    device:  "auto" (CUDA when available, else CPU), "cpu" or "cuda"
    """

    model: str = "m3d_s"
    loss: str = "wbce"
    image: str = "leafy"
    input: str = "render"
    loss_options: LossOptions = field(default_factory=LossOptions)
    device: str = "auto"

    @classmethod
    def registry(cls) -> dict[str, ModelSpec]:
        return MODELS

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.image not in ("leafy", "leafless"):
            raise ValueError(f"image must be 'leafy' or 'leafless', got {self.image!r}")
        spec = MODELS[self.model]
        if self.input not in ("render", "scan"):
            raise ValueError(f"input must be 'render' or 'scan', got {self.input!r}")
        if self.input == "scan" and spec.input_kind != "partial":
            raise ValueError(f"input: scan is a partial-grid input; {self.model} reads images (use input: render)")
        if self.loss not in spec.losses:
            raise ValueError(f"loss {self.loss!r} does not fit {self.model} ({spec.output_kind} output); "
                             f"use one of {list(spec.losses)}")

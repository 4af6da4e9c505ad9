"""Typed config of the reconstruct stages (params.yaml section `reconstruct`).

    reconstruct:
      long_side: 384                 views are downscaled to this long side (rounded to 32 px) for depth
      ...

Which sources get a stage is dvc.yaml's `vars.reconstruct_sources`; a source the active profile does not
ingest gets a manifest saying so, not an error.
"""

from __future__ import annotations

from dataclasses import dataclass

# Source kinds that are captures (a user's photos, posed sets, RGB-D frames, point clouds); the procedural
# benchmark kinds and the rectified stereo pair are not reconstructed.
CAPTURE_KINDS = ("images", "strecha", "middlebury_mvs", "colmap", "rgbd", "pointcloud")


@dataclass
class ReconstructConfig:
    long_side: int = 320            # depth maps at this long side (multiple of 32), the scene's images downscaled
    max_views: int = 40             # views beyond this are subsampled evenly (time)
    n_src: int = 2                  # source views per reference
    num_depth: int = 48             # plane-sweep hypotheses
    window: int = 7                 # plane-sweep NCC window
    learned: bool = True            # also run the best learned MVS model (data/models/mvs) when one is trained
    min_views: int = 3              # fewer registered views: no multi-view products (monocular fallback)
    # fusion (reconbench.families.mvs.fusion)
    min_consistent: int = 2
    reproj_px: float = 1.0
    rel_depth: float = 0.01
    min_confidence: float = 0.2
    # mesh: open3d screened Poisson, vertices whose density is below this quantile trimmed
    poisson_depth: int = 8
    density_quantile: float = 0.08
    max_mesh_points: int = 120000   # the fused cloud is voxel-thinned to at most this many points for meshing
    # RGB-D frames: TSDF
    tsdf_voxel: float = 0.02        # metres
    tsdf_trunc: float = 0.08
    tsdf_max_depth: float = 6.0
    # Gaussians (gaussians.ply, 3DGS layout) from the fused cloud, and novel views along a camera path
    splat_max_gaussians: int = 50000   # fused points beyond this are subsampled (seeded) before becoming Gaussians
    splat_opacity: float = 0.9      # every Gaussian's opacity (not fitted; high, so the unfitted surface is closed)
    novel_frames: int = 24          # frames of the path through the input cameras (PNG each, and one MP4)
    novel_long_side: int = 192      # their long side in pixels (rounded to even sizes; render time ~ pixels)
    novel_fps: int = 12
    # novel views from the splat family's trained model (reconstruct.splat_views): its best run by validation PSNR
    splat_family: bool = True
    splat_context: int = 2          # input views per prediction (the family evaluates 2, 4, 8, 16)
    splat_held_out: int = 12        # input views (spread) re-rendered from their neighbours for the held-out check

    def __post_init__(self) -> None:
        if self.long_side < 32 or self.long_side % 32:
            raise ValueError(f"reconstruct.long_side must be a positive multiple of 32, got {self.long_side}")
        if self.n_src < 1 or self.num_depth < 3 or self.window < 1 or self.window % 2 == 0:
            raise ValueError("reconstruct: need n_src >= 1, num_depth >= 3 and an odd window")
        if not 0 <= self.density_quantile < 1:
            raise ValueError(f"reconstruct.density_quantile must be in [0, 1), got {self.density_quantile}")
        if self.splat_max_gaussians < 2 or not 0 < self.splat_opacity < 1:
            raise ValueError("reconstruct: need splat_max_gaussians >= 2 and 0 < splat_opacity < 1")
        if self.novel_frames < 2 or self.novel_long_side < 16 or self.novel_fps < 1:
            raise ValueError("reconstruct: need novel_frames >= 2, novel_long_side >= 16 and novel_fps >= 1")
        if self.splat_context < 1 or self.splat_held_out < 1:
            raise ValueError("reconstruct: need splat_context >= 1 and splat_held_out >= 1")
        if self.min_views < 2:
            raise ValueError(f"reconstruct.min_views must be >= 2, got {self.min_views}")

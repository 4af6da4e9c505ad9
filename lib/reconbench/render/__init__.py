"""Differentiable 3D Gaussian rasterizer shared by the families (pure PyTorch; gsplat on CUDA).

`rasterize(means, quats, scales, opacities, features, viewmats, Ks, width, height)` has gsplat's
shape of call and returns `(render [C,H,W,D], alpha [C,H,W,1], depth [C,H,W,1])`. gsplat is
imported only when the CUDA path runs. On the CPU, `RasterConfig.method` picks `pairs` (default: sparse
pixel-Gaussian pairs, depth chunks with early stop, analytic backward; `pairs.py`) or `tiles` (the dense
per-tile autograd reference; `raster.py`); the tests hold both to gsplat's PyTorch reference.
"""

from .projection import (Projected, camera_centres, covariance_3d, project_gaussians, quat_to_rotmat,
                         sh_to_rgb, tighten_radii, tile_grid)
from .pairs import composite_pairs, depth_order, pixel_windows
from .raster import Intersections, composite_tiles, isect_tiles
from .rasterize import RasterConfig, rasterize

__all__ = [
    "Intersections", "Projected", "RasterConfig", "camera_centres", "composite_pairs", "composite_tiles",
    "covariance_3d", "depth_order", "isect_tiles", "pixel_windows", "project_gaussians", "quat_to_rotmat",
    "rasterize", "sh_to_rgb", "tighten_radii", "tile_grid",
]

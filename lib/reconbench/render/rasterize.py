"""`rasterize`: gsplat's shape of call, pure PyTorch on the CPU, `gsplat.rasterization` on CUDA."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

from .projection import camera_centres, covariance_3d, project_gaussians, sh_to_rgb, tighten_radii, tile_grid
from .pairs import composite_pairs
from .raster import composite_tiles, isect_tiles

Backend = Literal["auto", "torch", "gsplat"]
Method = Literal["pairs", "tiles"]


@dataclass(frozen=True)
class RasterConfig:
    """Rasterizer settings; defaults are gsplat 1.5's.

    tile_size: tile edge in pixels. eps2d: added to the 2D covariance diagonal (low-pass filter,
    pixels^2). near_plane / far_plane: camera-z culling range. alpha_min / transmittance_min: the
    skip and early-stop thresholds of the compositing kernel. method (torch backend): `pairs` = the
    fast path (`pairs.composite_pairs`: sparse pixel-Gaussian pairs, depth chunks with early stopping,
    analytic backward), `tiles` = the reference (`raster.composite_tiles`: dense per-tile batches,
    autograd); same result. chunk: candidate pairs per depth chunk of `pairs` (None = automatic).
    budget: elements per tile batch of `tiles`.
    backend: `torch` (this file), `gsplat` (CUDA kernels), `auto` = gsplat when the tensors are on
    CUDA and gsplat's CUDA extension loads, else torch.
    """

    tile_size: int = 16
    eps2d: float = 0.3
    near_plane: float = 0.01
    far_plane: float = 1e10
    alpha_min: float = 1.0 / 255.0
    transmittance_min: float = 1e-4
    budget: int = 1 << 22
    backend: Backend = "auto"
    method: Method = "pairs"
    chunk: int | None = None


def _check(name: str, x: Tensor, shape: tuple) -> None:
    if x.dim() != len(shape) or any(s is not None and x.shape[i] != s for i, s in enumerate(shape)):
        want = "[" + ", ".join("?" if s is None else str(s) for s in shape) + "]"
        raise ValueError(f"rasterize: {name} has shape {list(x.shape)}, expected {want}")
    if not torch.isfinite(x).all():
        bad = int((~torch.isfinite(x)).sum())
        raise ValueError(f"rasterize: {name} has {bad} NaN/inf values; drop or fix those Gaussians/cameras first")


def _gsplat_cuda_available() -> bool:
    try:
        from gsplat.cuda._backend import _C  # noqa: F401  (compiled lazily; None without CUDA)
    except Exception:
        return False
    return _C is not None


def rasterize(
    means: Tensor,
    quats: Tensor,
    scales: Tensor,
    opacities: Tensor,
    features: Tensor,
    viewmats: Tensor,
    Ks: Tensor,
    width: int,
    height: int,
    sh_degree: int | None = None,
    backgrounds: Tensor | None = None,
    config: RasterConfig = RasterConfig(),
) -> tuple[Tensor, Tensor, Tensor]:
    """Render N 3D Gaussians into C pinhole cameras.

    means [N, 3], quats [N, 4] (w, x, y, z; any norm), scales [N, 3] (> 0, world units),
    opacities [N] in [0, 1], viewmats [C, 4, 4] world-to-camera (OpenCV axes), Ks [C, 3, 3].
    features: [N, D] or [C, N, D] channels composited as they are, or with `sh_degree` 0 or 1
    SH coefficients [N, (sh_degree + 1)^2, 3] evaluated per camera into RGB.
    backgrounds: optional [C, D] colour behind the Gaussians.
    Returns render [C, H, W, D], alpha [C, H, W, 1], depth [C, H, W, 1] = expected camera z
    (sum_i z_i w_i / alpha; 0 where nothing is hit).
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"rasterize: image size {width}x{height} has zero area; give width, height >= 1")
    N = means.shape[0] if means.dim() == 2 else -1
    _check("means", means, (None, 3))
    _check("quats", quats, (N, 4))
    _check("scales", scales, (N, 3))
    _check("opacities", opacities, (N,))
    _check("viewmats", viewmats, (None, 4, 4))
    C = viewmats.shape[0]
    _check("Ks", Ks, (C, 3, 3))
    if sh_degree is not None:
        if sh_degree not in (0, 1):
            raise ValueError(f"rasterize: sh_degree={sh_degree}; supported: 0, 1 (or None for plain features)")
        _check("features", features, (N, (sh_degree + 1) ** 2, 3))
    elif features.dim() == 2:
        _check("features", features, (N, None))
    else:
        _check("features", features, (C, N, None))
    if backgrounds is not None:
        _check("backgrounds", backgrounds, (C, 3 if sh_degree is not None else features.shape[-1]))

    backend = config.backend
    if backend == "auto":
        backend = "gsplat" if means.is_cuda and _gsplat_cuda_available() else "torch"
    if backend == "gsplat":
        return _rasterize_gsplat(means, quats, scales, opacities, features, viewmats, Ks, width, height,
                                 sh_degree, backgrounds, config)
    return _rasterize_torch(means, quats, scales, opacities, features, viewmats, Ks, width, height,
                            sh_degree, backgrounds, config)


def _rasterize_torch(means, quats, scales, opacities, features, viewmats, Ks, width, height,
                     sh_degree, backgrounds, cfg: RasterConfig):
    C, N = viewmats.shape[0], means.shape[0]
    proj = project_gaussians(means, covariance_3d(quats, scales), viewmats, Ks, width, height,
                             cfg.eps2d, cfg.near_plane, cfg.far_plane)
    op = opacities[None].expand(C, N)
    radii = tighten_radii(proj.radii, proj.cov2d, op, cfg.alpha_min)
    if sh_degree is not None:
        dirs = means[None] - camera_centres(viewmats)[:, None]  # [C, N, 3]
        feats = sh_to_rgb(features[None].expand(C, -1, -1, -1), dirs)
    elif features.dim() == 2:
        feats = features[None].expand(C, -1, -1)
    else:
        feats = features
    feats = torch.cat([feats, proj.depths[..., None]], dim=-1)  # depth rides as the last channel
    if cfg.method == "tiles":
        tw, th = tile_grid(width, height, cfg.tile_size)
        isects = isect_tiles(proj.means2d, radii, proj.depths, cfg.tile_size, tw, th)
        out, alpha = composite_tiles(isects, proj.means2d, proj.conics, op, feats, width, height, cfg.tile_size,
                                     cfg.alpha_min, cfg.transmittance_min, cfg.budget)
    elif cfg.method == "pairs":
        out, alpha = composite_pairs(proj.means2d, proj.conics, op, feats, radii, proj.depths, width, height,
                                     cfg.tile_size, cfg.alpha_min, cfg.transmittance_min, cfg.chunk)
    else:
        raise ValueError(f"rasterize: method={cfg.method!r}; supported: 'pairs', 'tiles'")
    render, depth = out[..., :-1], out[..., -1:] / alpha.clamp(min=1e-10)
    if backgrounds is not None:
        render = render + backgrounds[:, None, None, :] * (1.0 - alpha)
    return render, alpha, depth


def _rasterize_gsplat(means, quats, scales, opacities, features, viewmats, Ks, width, height,
                      sh_degree, backgrounds, cfg: RasterConfig):
    import gsplat  # optional: only the CUDA path needs it

    render, alpha, _meta = gsplat.rasterization(
        means, quats, scales, opacities, features, viewmats, Ks, width, height,
        near_plane=cfg.near_plane, far_plane=cfg.far_plane, eps2d=cfg.eps2d, sh_degree=sh_degree,
        tile_size=cfg.tile_size, backgrounds=None, render_mode="RGB+ED", packed=False,
    )
    render, depth = render[..., :-1], render[..., -1:]
    if backgrounds is not None:
        render = render + backgrounds[:, None, None, :] * (1.0 - alpha)
    return render, alpha, depth

"""Per-scene optimised Gaussian splatting (Feature-3DGS-like baseline) with the same rasterizer.

Gaussians start at the context views' depth (one per stride x stride pixels, the stand-in for the
SfM points 3DGS starts from), coloured by their pixel; positions, scales, rotations, opacities,
colours and per-Gaussian class logits are optimised on the context views only (L1 + D-SSIM, and
cross-entropy against the context class masks), then the target views are rendered.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from reconbench.render import RasterConfig, rasterize

from .. import losses as L
from .rays import camera_rays


def init_gaussians(imgs: Tensor, depth: Tensor, viewmats: Tensor, Ks: Tensor, stride: int, scale: float,
                   opacity: float, num_classes: int) -> dict[str, Tensor]:
    """imgs [V, 3, S, S], depth [V, 1, S, S] (NaN unknown) -> raw (unconstrained) parameters [M, *]."""
    S = imgs.shape[-1]
    o, d = camera_rays(viewmats, Ks, S, S)
    pts = (o + torch.nan_to_num(depth) * d)[:, :, ::stride, ::stride].permute(0, 2, 3, 1).reshape(-1, 3)
    z = depth[:, :, ::stride, ::stride].reshape(-1)
    rgb = imgs[:, :, ::stride, ::stride].permute(0, 2, 3, 1).reshape(-1, 3)
    ok = torch.isfinite(z) & (z > 0)
    if not bool(ok.any()):
        raise ValueError("per_scene: the context views have no valid depth to start Gaussians from")
    pts, z, rgb = pts[ok], z[ok], rgb[ok]
    n = len(z)
    return {"means": pts.clone(), "log_scales": torch.log(torch.clamp(scale * z, min=1e-5))[:, None].repeat(1, 3),
            "quats": torch.tensor([1.0, 0, 0, 0]).repeat(n, 1), "opacity_logits": torch.full((n,), float(torch.logit(torch.tensor(opacity)))),
            "rgb_logits": torch.logit(rgb.clamp(0.02, 0.98)), "sem": torch.zeros(n, num_classes)}


def activated(p: dict[str, Tensor]) -> dict[str, Tensor]:
    return {"means": p["means"], "scales": torch.exp(p["log_scales"]), "quats": p["quats"],
            "opacities": torch.sigmoid(p["opacity_logits"]), "rgb": torch.sigmoid(p["rgb_logits"]), "sem": p["sem"]}


def render(g: dict[str, Tensor], viewmats: Tensor, Ks: Tensor, S: int, tile_size: int) -> dict[str, Tensor]:
    """Activated Gaussians -> rgb [T, 3, S, S], alpha, depth [T, 1, S, S], sem_logits [T, K, S, S]."""
    feats = torch.cat([g["rgb"], g["sem"]], 1)
    out, alpha, depth = rasterize(g["means"], g["quats"], g["scales"], g["opacities"], feats, viewmats, Ks, S, S,
                                  config=RasterConfig(tile_size=tile_size))
    out = out.permute(0, 3, 1, 2)
    return {"rgb": out[:, :3], "sem_logits": out[:, 3:], "alpha": alpha.permute(0, 3, 1, 2), "depth": depth.permute(0, 3, 1, 2)}


def optimise(opts, imgs: Tensor, depth: Tensor, cls: Tensor, viewmats: Tensor, Ks: Tensor, num_classes: int,
             seed: int = 0) -> dict[str, Tensor]:
    """Fit Gaussians to the context views; returns the activated Gaussians (detached)."""
    torch.manual_seed(seed)
    S = imgs.shape[-1]
    params = {k: v.requires_grad_() for k, v in
              init_gaussians(imgs, depth, viewmats, Ks, opts.stride, opts.scale, opts.opacity, num_classes).items()}
    opt = torch.optim.Adam([{"params": [params["means"]], "lr": opts.lr * 0.1},
                            {"params": [v for k, v in params.items() if k != "means"], "lr": opts.lr}])
    labels = torch.where(cls == 255, torch.full_like(cls, 255), cls).long()
    for _ in range(opts.steps):
        out = render(activated(params), viewmats, Ks, S, opts.tile_size)
        loss = L.photometric(out["rgb"], imgs, opts.w_dssim)
        if opts.w_sem > 0:
            loss = loss + opts.w_sem * L.semantic(out["sem_logits"], labels)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return {k: v.detach() for k, v in activated(params).items()}

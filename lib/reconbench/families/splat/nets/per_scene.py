"""Per-scene optimised Gaussian splatting (Feature-3DGS-like baseline) with the same rasterizer.

Inputs, by default the feed-forward model's (the context views' RGB and cameras): one Gaussian per
stride x stride context pixel, on its ray at the z-depth of the focus point (the point nearest to all
context optical axes, `focus_point`), coloured by its pixel; positions, scales, rotations, opacities and
colours are optimised on the context views only (L1 + D-SSIM; `views_per_step` random context views per
step), then the target views are rendered. Oracle options: `init: depth` starts the Gaussians at the
ground-truth context depth (the SfM-point stand-in), `labels: true` adds per-Gaussian class logits and a
cross-entropy against the context class masks.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from reconbench.render import RasterConfig, rasterize

from .. import losses as L
from .rays import camera_rays


def focus_point(viewmats: Tensor) -> Tensor:
    """[3]: the least-squares point nearest to every camera's optical axis (viewmats [V, 4, 4], V >= 2;
    world-to-camera): argmin_x sum_v |(I - a_v a_v^T)(x - c_v)|^2 with centre c_v and axis a_v. A small
    pull (1e-6) towards the centres' mean keeps it defined for parallel axes.

    >>> import torch
    >>> vm = torch.eye(4).repeat(2, 1, 1)
    >>> vm[1, :3, :3] = torch.tensor([[0., 0, -1], [0, 1, 0], [1, 0, 0]])   # looks along -x from x = 1
    >>> vm[1, :3, 3] = -vm[1, :3, :3] @ torch.tensor([1.0, 0, 1])
    >>> [round(v, 3) for v in focus_point(vm).tolist()]                     # axes z (from 0) and -x meet
    [0.0, 0.0, 1.0]
    """
    R, t = viewmats[:, :3, :3].double(), viewmats[:, :3, 3].double()
    c = -torch.einsum("vji,vj->vi", R, t)
    a = R[:, 2]
    P = torch.eye(3, dtype=R.dtype) - a[:, :, None] * a[:, None, :]
    A = P.sum(0) + 1e-6 * torch.eye(3, dtype=R.dtype)
    b = torch.einsum("vij,vj->i", P, c) + 1e-6 * c.mean(0)
    return torch.linalg.solve(A, b).to(viewmats.dtype)


def pose_depth(viewmats: Tensor, S: int) -> Tensor:
    """[V, 1, S, S]: per view, the camera z of the focus point (a fronto-parallel plane through it)."""
    x = focus_point(viewmats)
    z = (viewmats[:, :3, :3] @ x + viewmats[:, :3, 3])[:, 2]
    if len(viewmats) < 2 or not bool((z > 0).any()):
        raise ValueError("per_scene: the context cameras' optical axes do not meet in front of them; init: pose "
                         "needs >= 2 views looking at one region")
    z = torch.where(z > 0, z, z[z > 0].median())   # a view with the point behind it: the others' median depth
    return z.view(-1, 1, 1, 1).expand(-1, 1, S, S).clone()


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
    """Activated Gaussians -> rgb [T, 3, S, S], alpha, depth [T, 1, S, S], sem_logits [T, K, S, S] (K = 0 for
    Gaussians fitted without labels)."""
    feats = torch.cat([g["rgb"], g["sem"]], 1)
    out, alpha, depth = rasterize(g["means"], g["quats"], g["scales"], g["opacities"], feats, viewmats, Ks, S, S,
                                  config=RasterConfig(tile_size=tile_size))
    out = out.permute(0, 3, 1, 2)
    return {"rgb": out[:, :3], "sem_logits": out[:, 3:], "alpha": alpha.permute(0, 3, 1, 2), "depth": depth.permute(0, 3, 1, 2)}


def optimise(opts, imgs: Tensor, depth: Tensor, cls: Tensor, viewmats: Tensor, Ks: Tensor, num_classes: int,
             seed: int = 0, callback=None) -> dict[str, Tensor]:
    """Fit Gaussians to the context views; returns the activated Gaussians (detached).

    depth is read only with `init: depth`, cls only with `labels: true`. callback(step, gaussians) is called
    after `step` steps for every step in opts.curve (the time it takes is the caller's to subtract).
    """
    torch.manual_seed(seed)
    S, V = imgs.shape[-1], len(imgs)
    start = depth if opts.init == "depth" else pose_depth(viewmats, S)
    params = {k: v.requires_grad_() for k, v in
              init_gaussians(imgs, start, viewmats, Ks, opts.stride_for(V, S), opts.scale, opts.opacity,
                             num_classes).items()}
    use_sem = opts.labels and opts.w_sem > 0
    if not use_sem:
        params.pop("sem")
    opt = torch.optim.Adam([{"params": [params["means"]], "lr": opts.lr * 0.1},
                            {"params": [v for k, v in params.items() if k != "means"], "lr": opts.lr}])
    labels = cls.long()
    gen = torch.Generator().manual_seed(seed)

    def current() -> dict[str, Tensor]:
        """The activated Gaussians now (detached); sem [M, 0] without labels (no semantics rendered)."""
        return {k: v.detach() for k, v in activated_any(params).items()}

    curve = set(opts.curve)
    if callback is not None and 0 in curve:
        callback(0, current())
    for step in range(opts.steps):
        idx = torch.randperm(V, generator=gen)[: min(opts.views_per_step, V)]
        out = render(activated_any(params), viewmats[idx], Ks[idx], S, opts.tile_size)
        loss = L.photometric(out["rgb"], imgs[idx], opts.w_dssim)
        if use_sem:
            loss = loss + opts.w_sem * L.semantic(out["sem_logits"], labels[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if callback is not None and step + 1 in curve:
            callback(step + 1, current())
    return current()


def activated_any(p: dict[str, Tensor]) -> dict[str, Tensor]:
    """`activated` for parameter sets with or without class logits (none: no semantic channels rendered)."""
    g = {"means": p["means"], "scales": torch.exp(p["log_scales"]), "quats": p["quats"],
         "opacities": torch.sigmoid(p["opacity_logits"]), "rgb": torch.sigmoid(p["rgb_logits"])}
    g["sem"] = p["sem"] if "sem" in p else p["rgb_logits"].new_zeros(len(p["means"]), 0)
    return g

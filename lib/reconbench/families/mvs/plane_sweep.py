"""Classical plane-sweep stereo (no learning): our CPU stand-in for COLMAP's dense stereo.

For D fronto-parallel planes of the reference camera, uniform in depth over [depth_min, depth_max],
every source image (grayscale) is warped onto the reference (the MVS family's differentiable
homography warp, modules.homography_warp). The matching cost of a plane at a pixel is
1 - NCC over a `window` x `window` patch, aggregated over the source views (mean, or the mean of the
best `best_k` sources, which tolerates occlusion); a source that does not see the point is left out.
Winner-take-all picks the plane of least cost; a parabola through the costs of its two neighbours
gives the sub-hypothesis offset. Confidence is the softmax(-cost / temperature) probability mass on
the winner and its two neighbours, set to 0 where the reference patch has almost no texture (its
standard deviation below `min_texture`), since NCC is meaningless there.

Same call signature as the learned models:
    model(images (B,V,3,H,W), intrinsics (B,V,3,3), extrinsics (B,V,4,4), depth_min (B,), depth_max (B,))
    -> {"depth" (B,H,W), "confidence" (B,H,W), "cost" (B,D,H,W)}
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from reconbench.families.mvs import modules as M
from reconbench.families.mvs.registry import PlaneSweepOptions


def to_gray(images: torch.Tensor) -> torch.Tensor:
    """(..., 3, H, W) RGB -> (..., 1, H, W) luma (Rec. 601 weights)."""
    w = torch.tensor([0.299, 0.587, 0.114], dtype=images.dtype, device=images.device).view(3, 1, 1)
    return (images * w).sum(dim=-3, keepdim=True)


def box_mean(x: torch.Tensor, window: int) -> torch.Tensor:
    """Mean over a window x window neighbourhood (edge-replicated): x (N, C, H, W) -> (N, C, H, W).

    Separable running sums (cumsum), so the cost does not grow with the window.
    """
    if window == 1:
        return x
    r = window // 2
    xp = F.pad(x, (r, r, r, r), mode="replicate")
    c = F.pad(xp.cumsum(-1), (1, 0))
    rows = c[..., window:] - c[..., :-window]                       # (N, C, H + 2r, W)
    c = F.pad(rows.cumsum(-2), (0, 0, 1, 0))
    return (c[..., window:, :] - c[..., :-window, :]) / (window * window)


def ncc_cost(ref: torch.Tensor, src: torch.Tensor, window: int, eps: float,
             ref_stats: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """1 - normalised cross-correlation over windows -> (N,1,H,W) in [0, 2].

    ref (N,1,H,W) or broadcastable to src (N,1,H,W); ref_stats = (window mean, window variance) of ref
    if already known (the reference is the same for every plane).
    """
    mr, vr = ref_stats if ref_stats is not None else (box_mean(ref, window), None)
    if vr is None:
        vr = box_mean(ref * ref, window) - mr * mr
    ms = box_mean(src, window)
    vs = box_mean(src * src, window) - ms * ms
    cov = box_mean(ref * src, window) - mr * ms
    ncc = cov / torch.sqrt(vr.clamp_min(0) * vs.clamp_min(0) + eps * eps)
    return 1.0 - ncc.clamp(-1, 1)


def subpixel_offset(c_minus: torch.Tensor, c0: torch.Tensor, c_plus: torch.Tensor) -> torch.Tensor:
    """Vertex of the parabola through (-1, c_minus), (0, c0), (1, c_plus), clamped to [-0.5, 0.5].

    >>> float(subpixel_offset(torch.tensor(1.0), torch.tensor(0.0), torch.tensor(1.0)))
    0.0
    >>> float(subpixel_offset(torch.tensor(2.25), torch.tensor(0.25), torch.tensor(0.25)))  # (x - 0.5)^2
    0.5
    """
    denom = c_minus - 2 * c0 + c_plus
    off = torch.where(denom > 1e-9, 0.5 * (c_minus - c_plus) / denom.clamp_min(1e-9), torch.zeros_like(c0))
    return off.clamp(-0.5, 0.5)


class PlaneSweep(nn.Module):
    """Fronto-parallel plane sweep with windowed NCC and winner-take-all (see module doc)."""

    def __init__(self, opt: PlaneSweepOptions):
        super().__init__()
        self.opt = opt

    def forward(self, images, intrinsics, extrinsics, depth_min, depth_max) -> dict[str, torch.Tensor]:
        M.check_shapes(images, intrinsics, extrinsics, depth_min, depth_max)
        o = self.opt
        B, V, _, H, W = images.shape
        D = o.num_depth
        gray = to_gray(images)                                           # (B,V,1,H,W)
        hyp = M.plane_hypotheses(depth_min, depth_max, D, H, W)          # (B,D,H,W)
        ref = gray[:, 0]                                                 # (B,1,H,W)
        mr = box_mean(ref, o.window)
        vr = box_mean(ref * ref, o.window) - mr * mr
        per_plane = lambda t: t.unsqueeze(1).expand(B, D, 1, H, W).reshape(B * D, 1, H, W)
        ref_d, stats = per_plane(ref), (per_plane(mr), per_plane(vr))
        costs, valid = [], []
        for j in range(1, V):
            both = torch.cat([gray[:, j], torch.ones_like(gray[:, j])], dim=1)      # image + coverage
            warped = M.homography_warp(both, intrinsics[:, 0], extrinsics[:, 0], intrinsics[:, j],
                                       extrinsics[:, j], hyp)                          # (B,2,D,H,W)
            src = warped[:, 0].reshape(B * D, 1, H, W)
            cover = box_mean(warped[:, 1].reshape(B * D, 1, H, W), o.window) > 0.999
            costs.append(ncc_cost(ref_d, src, o.window, o.eps, stats).reshape(B, D, H, W))
            valid.append(cover.reshape(B, D, H, W))
        cost = torch.stack(costs)                                        # (S,B,D,H,W)
        ok = torch.stack(valid)
        if o.best_k and o.best_k < V - 1:
            masked = torch.where(ok, cost, torch.full_like(cost, float("inf")))
            best, _ = masked.sort(dim=0)
            best = best[: o.best_k]
            n = torch.isfinite(best).sum(0)
            agg = torch.where(torch.isfinite(best), best, torch.zeros_like(best)).sum(0) / n.clamp_min(1)
        else:
            n = ok.sum(0)
            agg = (cost * ok).sum(0) / n.clamp_min(1)
        agg = torch.where(n > 0, agg, torch.full_like(agg, 2.0))         # seen by no source: worst cost
        idx = agg.argmin(dim=1, keepdim=True)                            # (B,1,H,W)
        lo, hi = (idx - 1).clamp(0, D - 1), (idx + 1).clamp(0, D - 1)
        c0, cm, cp = (torch.gather(agg, 1, k)[:, 0] for k in (idx, lo, hi))
        off = subpixel_offset(cm, c0, cp)
        off = torch.where((idx[:, 0] == 0) | (idx[:, 0] == D - 1), torch.zeros_like(off), off)
        step = ((depth_max - depth_min) / (D - 1))[:, None, None]
        depth = depth_min[:, None, None] + (idx[:, 0].to(images.dtype) + off) * step
        prob = torch.softmax(-agg / o.temperature, dim=1)
        padded = F.pad(prob, (0, 0, 0, 0, 1, 1))                         # zero planes at both ends
        conf = sum(torch.gather(padded, 1, idx + k)[:, 0] for k in range(3))  # mass on idx-1, idx, idx+1
        conf = torch.where(vr[:, 0].clamp_min(0).sqrt() < o.min_texture, torch.zeros_like(conf), conf)
        return {"depth": depth, "confidence": conf.clamp(0, 1), "cost": agg}


def build(options: PlaneSweepOptions, dims: Any = None) -> PlaneSweep:
    """The registry's builder."""
    return PlaneSweep(options)

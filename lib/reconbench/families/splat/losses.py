"""The seed's Eq. 8 terms, where their inputs exist here (LPIPS is left out of the training loss: a VGG16 pass
per rendered view would take most of the family's CPU budget; evaluation reports LPIPS-VGG).

Shapes: images and maps [B, C, H, W]; `valid` masks [B, 1, H, W] (bool). Every term is a mean,
so terms are comparable across image sizes; the training loss (`train.splat_loss`) sums them with the
weights of the run's options.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from reconbench.metrics.images import ssim_torch

from .nets.rays import project


def _masked_mean(x: Tensor, valid: Tensor | None) -> Tensor:
    if valid is None:
        return x.mean()
    v = valid.expand_as(x).to(x.dtype)
    return (x * v).sum() / v.sum().clamp(min=1.0)


def photometric(pred: Tensor, target: Tensor, dssim_weight: float = 0.2) -> Tensor:
    """L_rgb (Eq. 9 without LPIPS): mean |I^ - I| + w (1 - SSIM(I^, I)) / 2."""
    l1 = (pred - target).abs().mean()
    if dssim_weight == 0 or min(pred.shape[-2:]) < 11:
        return l1
    return l1 + dssim_weight * (1 - ssim_torch(pred, target)).mean() / 2


def depth_confidence(depth: Tensor, conf: Tensor, gt: Tensor, valid: Tensor, alpha: float = 0.2) -> Tensor:
    """L_depth (Eq. 10): mean over valid u of M |D - D_gt| - alpha log M, plus |grad D - grad D_gt|_1.

    The seed writes the log term with weight 1; with M > 1 and errors in metres that term would
    dominate, so it has weight `alpha` (DUSt3R's confidence loss does the same). Finite
    differences are scored where both pixels are valid.
    """
    err = (depth - torch.nan_to_num(gt)).abs()
    data = _masked_mean(conf * err - alpha * torch.log(conf), valid)
    g = torch.nan_to_num(gt)
    gx = valid[..., :, 1:] & valid[..., :, :-1]
    gy = valid[..., 1:, :] & valid[..., :-1, :]
    ex = ((depth[..., :, 1:] - depth[..., :, :-1]) - (g[..., :, 1:] - g[..., :, :-1])).abs()
    ey = ((depth[..., 1:, :] - depth[..., :-1, :]) - (g[..., 1:, :] - g[..., :-1, :])).abs()
    return data + _masked_mean(ex, gx) + _masked_mean(ey, gy)


def ray_loss(origin: Tensor, direction: Tensor, depth: Tensor, gt_origin: Tensor, gt_direction: Tensor,
             gt_depth: Tensor, valid: Tensor) -> Tensor:
    """L_ray (Eq. 11): |R - R_gt|_1 + |X^ - X_gt|_1, X = o + D d (valid pixels for the point term)."""
    r = (origin - gt_origin).abs().mean() + (direction - gt_direction).abs().mean()
    x = origin + depth * direction
    xg = gt_origin + torch.nan_to_num(gt_depth) * gt_direction
    return r + _masked_mean((x - xg).abs(), valid)


def semantic(logits: Tensor, labels: Tensor, ignore_index: int = 255) -> Tensor:
    """L_sem: cross-entropy of rendered class logits [B, K, H, W] against labels [B, H, W].

    The seed distils LSeg features with a cosine loss (Eq. 12); LSeg cannot be had here, and the
    procedural scenes carry exact classes, so the supervision is the classes themselves.
    """
    return F.cross_entropy(logits, labels.long(), ignore_index=ignore_index)


def instance_contrastive(feats: Tensor, instances: Tensor, n_samples: int = 256, generator: torch.Generator | None = None) -> Tensor:
    """L_ins (Eq. 13) on a sample of pixels: -log( mean_u [ mean_{u' in S(u)} s + mean_{u' not in S(u)} (1 - s) ] / 2 ).

    feats [B, D, H, W], instances [B, H, W] (0 = background counts as one instance);
    s = (1 + cos(F_u, F_u')) / 2 in [0, 1], so the bracket is in [0, 2] and the loss is >= 0, 0 when
    same-instance features are parallel and different ones opposite. (The seed sums raw cosine
    similarities, whose bracket can be <= 0 and has no log; the means and the map to [0, 1] fix that.)
    """
    B, D, H, W = feats.shape
    f = F.normalize(feats.permute(0, 2, 3, 1).reshape(B, H * W, D), dim=-1)
    ids = instances.reshape(B, H * W)
    n = min(n_samples, H * W)
    idx = torch.randperm(H * W, generator=generator)[:n]
    f, ids = f[:, idx], ids[:, idx]
    s = (1 + f @ f.transpose(1, 2)) / 2  # [B, n, n]
    same = (ids[:, :, None] == ids[:, None, :]).to(s.dtype)
    diff = 1 - same
    pos = (s * same).sum(-1) / same.sum(-1).clamp(min=1)
    neg = ((1 - s) * diff).sum(-1) / diff.sum(-1).clamp(min=1)
    has_neg = (diff.sum(-1) > 0).to(s.dtype)
    term = (pos + neg * has_neg + (1 - has_neg)) / 2
    return -torch.log(term.mean().clamp(min=1e-6))


def cross_view_alignment(points: Tensor, conf: Tensor, feats: Tensor, viewmats: Tensor, Ks: Tensor,
                         valid: Tensor | None = None) -> Tensor:
    """L_align (Eq. 7): sum over (u_s, u_t) in Q of M_us |F^us - F^{us->t}|_1, as a mean over Q.

    points [V, 3, H, W] predicted world points o + D d per view, conf [V, 1, H, W], feats
    [V, D, H, W] (f_sem and f_ins stacked), viewmats [V, 4, 4], Ks [V, 3, 3]. Each pixel of view s
    is projected into every other view t (u_s->t = P_t(X_us)); Q = pairs landing in front of t and
    between its pixel centres. F^{us->t} is bilinearly sampled. Occlusion is not tested (the seed does not either);
    the confidence weight is what down-weights bad correspondences.
    """
    V, D, H, W = feats.shape
    total, count = feats.new_zeros(()), feats.new_zeros(())
    pts = points.permute(0, 2, 3, 1)  # [V, H, W, 3]
    for s in range(V):
        for t in range(V):
            if s == t:
                continue
            uv, z = project(pts[s], viewmats[t], Ks[t])
            # between pixel centres of t, so the bilinear sample never mixes in padding
            inside = (z > 1e-3) & (uv[..., 0] >= 0.5) & (uv[..., 0] <= W - 0.5) & (uv[..., 1] >= 0.5) & (uv[..., 1] <= H - 0.5)
            if valid is not None:
                inside = inside & valid[s, 0]
            grid = torch.stack([uv[..., 0] / W * 2 - 1, uv[..., 1] / H * 2 - 1], -1)[None]
            sampled = F.grid_sample(feats[t : t + 1], grid, mode="bilinear", align_corners=False)[0]
            err = (feats[s] - sampled).abs().sum(0) * conf[s, 0]
            m = inside.to(err.dtype)
            total = total + (err * m).sum()
            count = count + m.sum()
    return total / count.clamp(min=1.0)


def feature_regularisation(rendered: Tensor, teacher: Tensor, valid: Tensor | None = None) -> Tensor:
    """L_reg (Eq. 2): mean over valid u of 1 - cos(F_reg^u, F_gt^u).

    rendered, teacher [B, D, H, W] (the teacher's feature map resized to the render). The seed's
    denominator prints L1 norms; with L1 norms the term is not a cosine and is not minimised by
    equal features, so the usual L2 cosine is used.
    """
    cos = F.cosine_similarity(rendered, teacher, dim=1, eps=1e-6)[:, None]
    return _masked_mean(1 - cos, valid)

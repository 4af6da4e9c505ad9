"""Losses of the learned MVS models. Each takes the model's output dict and the batch dict
(`depth_gt` (B,H,W) with NaN = unknown, `depth_min`, `depth_max` (B,)) and returns
(scalar loss, {metric: float}). Only pixels with finite ground truth inside the sample's depth
range count; a batch without any such pixel gives a zero loss (no gradient), not NaN.
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F

from reconbench.geometry import nearest_indices

Batch = dict[str, torch.Tensor]


def valid_mask(depth_gt: torch.Tensor, depth_min: torch.Tensor, depth_max: torch.Tensor) -> torch.Tensor:
    """(B,H,W) bool: finite ground truth within [depth_min, depth_max] of its sample."""
    lo, hi = depth_min[:, None, None], depth_max[:, None, None]
    return torch.isfinite(depth_gt) & (depth_gt >= lo) & (depth_gt <= hi)


def masked_l1(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """mean |pred - gt| over mask; pred, gt, mask (B,H,W). 0 (still a graph node) if the mask is empty."""
    diff = torch.where(mask, (pred - torch.nan_to_num(gt)).abs(), torch.zeros_like(pred))
    return diff.sum() / mask.sum().clamp(min=1)


def downsample_gt(depth_gt: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """(B,H,W) -> (B,h,w) by taking the full-resolution pixel nearest each low-res pixel centre
    (no averaging across depth edges, NaN stays NaN)."""
    B, H, W = depth_gt.shape
    ys = torch.as_tensor(nearest_indices(h, H), device=depth_gt.device)
    xs = torch.as_tensor(nearest_indices(w, W), device=depth_gt.device)
    return depth_gt[:, ys][:, :, xs]


def _metrics(depth: torch.Tensor, batch: Batch, mask: torch.Tensor) -> dict[str, float]:
    gt = torch.nan_to_num(batch["depth_gt"])
    n = mask.sum().clamp(min=1)
    err = torch.where(mask, (depth.detach() - gt).abs(), torch.zeros_like(gt))
    rel = torch.where(mask, err / gt.clamp(min=1e-9), torch.zeros_like(gt))
    return {"mae": float(err.sum() / n), "abs_rel": float(rel.sum() / n), "valid_share": float(mask.float().mean())}


def stage_l1(depth: torch.Tensor, batch: Batch) -> torch.Tensor:
    """Masked L1 of a depth map (B,h,w) at its own resolution: the ground truth nearest-sampled down to
    (h, w) (`downsample_gt`), its valid pixels only."""
    gt = downsample_gt(batch["depth_gt"], *depth.shape[-2:])
    return masked_l1(depth, gt, valid_mask(gt, batch["depth_min"], batch["depth_max"]))


def mvsnet_loss(out: dict[str, torch.Tensor], batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
    """MVSNet: L1 of the initial depth + L1 of the refined depth (once if there is no refinement);
    a refinement run at the cost volume's resolution is scored there (`depth_refined_lo`)."""
    mask = valid_mask(batch["depth_gt"], batch["depth_min"], batch["depth_max"])
    l_init = masked_l1(out["depth_init"], batch["depth_gt"], mask)
    loss = l_init
    if "depth_refined_lo" in out:
        loss = loss + stage_l1(out["depth_refined_lo"], batch)
    elif out["depth"] is not out["depth_init"]:
        loss = loss + masked_l1(out["depth"], batch["depth_gt"], mask)
    return loss, {"l1_init": float(l_init.detach()), **_metrics(out["depth"], batch, mask)}


def hypothesis_labels(depth_gt: torch.Tensor, hyp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Index of the hypothesis nearest the ground truth, and where it is valid.

    depth_gt (B,h,w), hyp (B,D,h,w) increasing along D (uniform or not) -> labels (B,h,w) long,
    valid (B,h,w) bool (finite ground truth within half the end interval beyond either end).
    """
    gt = torch.nan_to_num(depth_gt, nan=-1.0)
    idx = (hyp - gt[:, None]).abs().argmin(dim=1)
    lo, hi = hyp[:, 0], hyp[:, -1]
    valid = (torch.isfinite(depth_gt) & (depth_gt >= lo - (hyp[:, 1] - lo) / 2)
             & (depth_gt <= hi + (hi - hyp[:, -2]) / 2))
    return idx, valid


def two_hot_targets(depth_gt: torch.Tensor, hyp: torch.Tensor) -> torch.Tensor:
    """Target distribution over increasing hypotheses (uniform in depth or not) whose expectation is
    the ground truth: the mass split between the two hypotheses bracketing it by linear interpolation
    in depth (all of it on the end hypothesis outside the range). depth_gt (B,h,w), hyp (B,D,h,w) ->
    (B,D,h,w), rows sum to 1 (NaN ground truth gives an arbitrary row; mask it with
    hypothesis_labels' `valid`)."""
    D = hyp.shape[1]
    gt = torch.nan_to_num(depth_gt, nan=0.0)[:, None]                           # (B,1,h,w)
    lo = ((hyp <= gt).sum(dim=1, keepdim=True) - 1).clamp(0, D - 2)               # lower bracketing index
    d0, d1 = torch.gather(hyp, 1, lo), torch.gather(hyp, 1, lo + 1)
    frac = ((gt - d0) / (d1 - d0)).clamp(0, 1)
    target = torch.zeros_like(hyp)
    target.scatter_(1, lo, 1 - frac)
    target.scatter_add_(1, lo + 1, frac)
    return target


def rmvsnet_loss(out: dict[str, torch.Tensor], batch: Batch, refine_weight: float = 1.0, label: str = "nearest"
                 ) -> tuple[torch.Tensor, dict[str, float]]:
    """R-MVSNet: cross-entropy over depth hypotheses at cost-volume resolution + refine_weight * L1 of
    the refined depth. label "nearest": one-hot at the hypothesis nearest the ground truth (R-MVSNet);
    "two_hot": two_hot_targets, so the probabilities carry the depth below one interval and the
    local expectation around the winner (RMVSNet.subhypothesis_window) can read it."""
    logits, hyp = out["logits"], out["hypotheses"]
    gt_lo = downsample_gt(batch["depth_gt"], *logits.shape[-2:])
    labels, valid = hypothesis_labels(gt_lo, hyp)
    target = two_hot_targets(gt_lo, hyp) if label == "two_hot" else labels
    ce = F.cross_entropy(logits, target, reduction="none")
    ce = torch.where(valid, ce, torch.zeros_like(ce)).sum() / valid.sum().clamp(min=1)
    mask = valid_mask(batch["depth_gt"], batch["depth_min"], batch["depth_max"])
    loss = ce
    # only a learned refinement has a loss: the variational one (test time, no weights) is not trained
    if "depth_learned" in out and refine_weight > 0:
        # the refined depth is in scene units; divide by the range so both terms are O(1)
        span = (batch["depth_max"] - batch["depth_min"]).mean()
        loss = loss + refine_weight * masked_l1(out["depth"], batch["depth_gt"], mask) / span
    acc = ((logits.argmax(1) == labels) & valid).sum() / valid.sum().clamp(min=1)
    return loss, {"ce": float(ce.detach()), "label_acc": float(acc), **_metrics(out["depth"], batch, mask)}


def casmvsnet_loss(out: dict[str, torch.Tensor], batch: Batch, stage_weights=(0.5, 1.0, 2.0),
                   resolution: str = "full") -> tuple[torch.Tensor, dict[str, float]]:
    """CasMVSNet: sum over stages of weight_s * L1 of that stage's depth, upsampled to full size
    (resolution "full") or at the stage's own resolution against the GT sampled down to it ("stage",
    the paper's)."""
    mask = valid_mask(batch["depth_gt"], batch["depth_min"], batch["depth_max"])
    loss = 0.0
    parts = {}
    for s, wgt in enumerate(stage_weights, start=1):
        if resolution == "stage":
            l = stage_l1(out[f"depth_stage{s}_lo"], batch)
        else:
            l = masked_l1(out[f"depth_stage{s}"], batch["depth_gt"], mask)
        parts[f"l1_stage{s}"] = float(l.detach())
        loss = loss + wgt * l
    return loss, {**parts, **_metrics(out["depth"], batch, mask)}


def loss_for(model_name: str, options) -> Callable[[dict, Batch], tuple[torch.Tensor, dict[str, float]]]:
    """The loss of a registered model, bound to its options dataclass."""
    if model_name == "mvsnet":
        return mvsnet_loss
    if model_name == "rmvsnet":
        return lambda out, batch: rmvsnet_loss(out, batch, options.refine_weight, options.label)
    if model_name == "casmvsnet":
        return lambda out, batch: casmvsnet_loss(out, batch, tuple(options.stage_weights), options.loss_resolution)
    raise ValueError(f"model {model_name!r} has no loss (is it learned?); learned models: mvsnet, rmvsnet, casmvsnet")

"""Depth losses of the mono-depth family (a param per run: `si_log` or `l1`).

Both take the predicted log-depth (B, 1, H, W) or (B, H, W) and the ground truth depth (same
shape, metres, NaN = unknown); only pixels with finite ground truth > 0 count. An image (or a
batch) without any valid pixel contributes zero (a graph node, no gradient), never NaN.

    si_log (Eigen et al. 2014, eq. 4), per image over its n valid pixels, d = log pred - log gt:
        L = 1/n sum d^2 - lam/n^2 (sum d)^2          (lam = 0.5 as trained in the paper)
    then the mean over images with at least one valid pixel.
    l1:  mean |pred - gt| over all valid pixels of the batch (metres).
"""

from __future__ import annotations

import torch

LOSSES = ("si_log", "l1")


def depth_valid(gt: torch.Tensor) -> torch.Tensor:
    """Pixels a depth loss scores: finite ground truth > 0."""
    return torch.isfinite(gt) & (gt > 0)


def scale_invariant_log(log_pred: torch.Tensor, gt: torch.Tensor, lam: float = 0.5) -> torch.Tensor:
    """Eigen's scale-invariant log loss; log_pred, gt (B, ...) -> scalar.

    >>> g = torch.tensor([[1.0, 2.0, 4.0]])
    >>> float(scale_invariant_log(torch.log(3 * g), g, lam=1.0)) < 1e-12  # a global scale costs nothing
    True
    """
    mask = depth_valid(gt)
    d = torch.where(mask, log_pred - torch.log(torch.where(mask, gt, torch.ones_like(gt))), torch.zeros_like(log_pred))
    B = d.shape[0]
    d, mask = d.reshape(B, -1), mask.reshape(B, -1)
    n = mask.sum(1)
    has = n > 0
    nf = n.clamp(min=1).to(d.dtype)
    per_image = (d**2).sum(1) / nf - lam * d.sum(1) ** 2 / nf**2
    return (per_image * has).sum() / has.sum().clamp(min=1)


def l1_depth(log_pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """mean |exp(log_pred) - gt| over the batch's valid pixels -> scalar (metres)."""
    mask = depth_valid(gt)
    err = torch.where(mask, (torch.exp(log_pred) - torch.nan_to_num(gt)).abs(), torch.zeros_like(log_pred))
    return err.sum() / mask.sum().clamp(min=1)


def depth_loss(name: str, log_pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    if name == "si_log":
        return scale_invariant_log(log_pred, gt)
    if name == "l1":
        return l1_depth(log_pred, gt)
    raise ValueError(f"unknown depth loss {name!r}; valid: {list(LOSSES)}")

"""Semantic segmentation metrics from a confusion matrix over K classes.

With n_ij = number of pixels of ground-truth class i predicted as j (pixels whose ground truth is
`ignore_index` are dropped; predictions outside 0..K-1 count as wrong for every class):

    IoU_c  = n_cc / (sum_j n_cj + sum_i n_ic - n_cc)        (TP / (TP + FN + FP))
    Acc_c  = n_cc / sum_j n_cj                              (TP / (TP + FN), recall of class c)
    mIoU   = mean of IoU_c over classes present in the ground truth or the prediction
    mAcc   = mean of Acc_c over classes present in the ground truth
    pixel accuracy = sum_c n_cc / sum_ij n_ij

Accumulate one confusion matrix over a whole test set and score it once (the usual ADE20K /
ScanNet protocol), or score images one at a time and average; `SegScores` says which it holds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def confusion_matrix(pred, gt, num_classes: int, ignore_index: int | None = 255) -> np.ndarray:
    """(K, K+1) int64 matrix: rows ground truth, columns prediction; column K = invalid prediction.

    >>> confusion_matrix(np.array([0, 1, 1]), np.array([0, 1, 0]), 2)[:, :2].tolist()
    [[1, 1], [0, 1]]
    """
    pred, gt = np.asarray(pred), np.asarray(gt)
    if pred.shape != gt.shape:
        raise ValueError(f"segmentation: pred shape {pred.shape} != gt shape {gt.shape}")
    if num_classes < 1:
        raise ValueError(f"segmentation: num_classes must be >= 1, got {num_classes}")
    keep = np.ones(gt.shape, bool) if ignore_index is None else gt != ignore_index
    g, p = gt[keep].astype(np.int64), pred[keep].astype(np.int64)
    if g.size and (g.min() < 0 or g.max() >= num_classes):
        raise ValueError(f"segmentation: ground-truth labels outside 0..{num_classes - 1} (and not ignore_index={ignore_index})")
    p = np.where((p < 0) | (p >= num_classes), num_classes, p)
    return np.bincount(g * (num_classes + 1) + p, minlength=num_classes * (num_classes + 1)).reshape(
        num_classes, num_classes + 1
    )


@dataclass(frozen=True)
class SegScores:
    """mIoU, mAcc, pixel accuracy and the per-class IoU (NaN where a class is absent)."""

    miou: float
    macc: float
    pixel_acc: float
    iou: tuple[float, ...]


def scores(conf: np.ndarray) -> SegScores:
    """Scores of a (K, K+1) confusion matrix (formulas in the module docstring)."""
    K = conf.shape[0]
    tp = np.diag(conf[:, :K]).astype(np.float64)
    gt_count = conf.sum(1).astype(np.float64)
    pred_count = conf[:, :K].sum(0).astype(np.float64)
    union = gt_count + pred_count - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, tp / union, np.nan)
        acc = np.where(gt_count > 0, tp / gt_count, np.nan)
    total = conf.sum()
    return SegScores(
        miou=float(np.nanmean(iou)) if np.isfinite(iou).any() else float("nan"),
        macc=float(np.nanmean(acc)) if np.isfinite(acc).any() else float("nan"),
        pixel_acc=float(tp.sum() / total) if total else float("nan"),
        iou=tuple(float(v) for v in iou),
    )


def miou(pred, gt, num_classes: int, ignore_index: int | None = 255) -> float:
    """Mean IoU of one label map pair (or of stacked maps: any equal shapes)."""
    return scores(confusion_matrix(pred, gt, num_classes, ignore_index)).miou


def macc(pred, gt, num_classes: int, ignore_index: int | None = 255) -> float:
    """Mean per-class accuracy (recall) over the classes present in the ground truth."""
    return scores(confusion_matrix(pred, gt, num_classes, ignore_index)).macc

"""Voxel-grid metrics: IoU and F1 at a threshold, threshold sweeps, a calibrated threshold, masked variants.

Definitions (P = predicted occupied, G = ground-truth occupied, both boolean grids; an optional
mask M restricts both to the voxels where M is true, e.g. the unknown region of a partial input):

    IoU = |P and G| / |P or G|
    F1  = 2 TP / (2 TP + FP + FN)      with TP = |P and G|, FP = |P and not G|, FN = |G and not P|

A probability grid p becomes P = (p >= t) at threshold t (the seed's eq. 4.7). When P and G are
both empty (inside the mask) the prediction is perfect and IoU = F1 = 1.

Scores over a set of samples are the mean of the per-sample scores (every tree counts the same,
however many voxels it has); `pooled=True` sums TP/FP/FN over samples first instead.
"""

from __future__ import annotations

import numpy as np


def _check(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None) -> None:
    if pred.shape != gt.shape:
        raise ValueError(f"prediction shape {pred.shape} != ground-truth shape {gt.shape}")
    if mask is not None and mask.shape != gt.shape:
        raise ValueError(f"mask shape {mask.shape} != ground-truth shape {gt.shape}")


def confusion(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> tuple[int, int, int]:
    """(TP, FP, FN) of boolean grids `pred`, `gt` (any equal shape), optionally inside `mask`.

    >>> confusion(np.array([1, 1, 0, 0], bool), np.array([1, 0, 1, 0], bool))
    (1, 1, 1)
    """
    _check(pred, gt, mask)
    pred, gt = pred.astype(bool), gt.astype(bool)
    if mask is not None:
        pred, gt = pred[mask.astype(bool)], gt[mask.astype(bool)]
    tp = int(np.count_nonzero(pred & gt))
    return tp, int(np.count_nonzero(pred)) - tp, int(np.count_nonzero(gt)) - tp


def _f1(tp, fp, fn):
    tp, fp, fn = (np.asarray(x, np.float64) for x in (tp, fp, fn))
    den = 2 * tp + fp + fn
    return np.where(den > 0, 2 * tp / np.maximum(den, 1), 1.0)


def _iou(tp, fp, fn):
    tp, fp, fn = (np.asarray(x, np.float64) for x in (tp, fp, fn))
    den = tp + fp + fn
    return np.where(den > 0, tp / np.maximum(den, 1), 1.0)


def f1(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> float:
    """F1 = 2TP / (2TP + FP + FN) of one boolean grid pair (1.0 if both are empty).

    >>> f1(np.array([1, 1, 0, 0], bool), np.array([1, 0, 1, 0], bool))
    0.5
    """
    return float(_f1(*confusion(pred, gt, mask)))


def iou(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> float:
    """IoU = |P and G| / |P or G| of one boolean grid pair (1.0 if both are empty).

    >>> round(iou(np.array([1, 1, 0, 0], bool), np.array([1, 0, 1, 0], bool)), 4)
    0.3333
    """
    return float(_iou(*confusion(pred, gt, mask)))


def sweep_counts(prob: np.ndarray, gt: np.ndarray, thresholds, mask: np.ndarray | None = None) -> np.ndarray:
    """Per-sample confusion counts over thresholds.

    prob (N, ...) float probabilities, gt (N, ...) bool/0-1, mask (N, ...) bool or None,
    thresholds (T,) -> counts (N, T, 3) int64 holding (TP, FP, FN) of `prob >= t` per sample and t.
    """
    _check(prob, gt, mask)
    ts = np.asarray(thresholds, np.float64)
    n = prob.shape[0]
    out = np.zeros((n, len(ts), 3), np.int64)
    for i in range(n):
        p = prob[i].reshape(-1)
        g = gt[i].reshape(-1).astype(bool)
        if mask is not None:
            m = mask[i].reshape(-1).astype(bool)
            p, g = p[m], g[m]
        pos = np.sort(p[g])
        neg = np.sort(p[~g])
        tp = len(pos) - np.searchsorted(pos, ts, side="left")    # positives with p >= t
        fp = len(neg) - np.searchsorted(neg, ts, side="left")
        out[i, :, 0], out[i, :, 1], out[i, :, 2] = tp, fp, len(pos) - tp
    return out


def scores_from_counts(counts: np.ndarray, pooled: bool = False) -> dict[str, np.ndarray]:
    """{"f1": (T,), "iou": (T,), "precision": (T,), "recall": (T,)} from counts (N, T, 3).

    Mean over samples of the per-sample scores, or (pooled) the scores of the summed counts.
    """
    if pooled:
        c = counts.sum(0)
        tp, fp, fn = c[:, 0], c[:, 1], c[:, 2]
        prec = np.where(tp + fp > 0, tp / np.maximum(tp + fp, 1), 1.0)
        rec = np.where(tp + fn > 0, tp / np.maximum(tp + fn, 1), 1.0)
        return {"f1": _f1(tp, fp, fn), "iou": _iou(tp, fp, fn), "precision": prec, "recall": rec}
    tp, fp, fn = counts[..., 0], counts[..., 1], counts[..., 2]
    prec = np.where(tp + fp > 0, tp / np.maximum(tp + fp, 1), 1.0)
    rec = np.where(tp + fn > 0, tp / np.maximum(tp + fn, 1), 1.0)
    return {"f1": _f1(tp, fp, fn).mean(0), "iou": _iou(tp, fp, fn).mean(0),
            "precision": prec.mean(0), "recall": rec.mean(0)}


def threshold_sweep(prob: np.ndarray, gt: np.ndarray, thresholds, mask: np.ndarray | None = None,
                    pooled: bool = False) -> dict[str, np.ndarray]:
    """F1, IoU, precision and recall (each (T,)) of `prob >= t` for every threshold t.

    >>> p = np.array([[0.9, 0.6, 0.2, 0.1]]); g = np.array([[1, 1, 0, 0]])
    >>> threshold_sweep(p, g, [0.5, 0.7])["f1"].round(3).tolist()
    [1.0, 0.667]
    """
    return scores_from_counts(sweep_counts(prob, gt, thresholds, mask), pooled)


def calibrate_threshold(prob: np.ndarray, gt: np.ndarray, thresholds, mask: np.ndarray | None = None,
                        metric: str = "f1") -> tuple[float, float]:
    """The threshold of `thresholds` with the best mean `metric` ("f1" or "iou") on (prob, gt) -> (t, score).

    Meant for the validation split; the test split is then scored at that t. Ties go to the
    threshold nearest 0.5.

    >>> p = np.array([[0.9, 0.35, 0.3, 0.1]]); g = np.array([[1, 1, 0, 0]])
    >>> calibrate_threshold(p, g, [0.2, 0.33, 0.5])
    (0.33, 1.0)
    """
    if metric not in ("f1", "iou"):
        raise ValueError(f"metric must be 'f1' or 'iou', got {metric!r}")
    ts = np.asarray(thresholds, np.float64)
    s = threshold_sweep(prob, gt, ts, mask)[metric]
    best = np.flatnonzero(np.isclose(s, s.max()))
    i = best[np.argmin(np.abs(ts[best] - 0.5))]
    return float(ts[i]), float(s[i])


def dilate(grid: np.ndarray, voxels: int = 1) -> np.ndarray:
    """Binary dilation of boolean grids (..., D, H, W) by a (2k+1)^3 cube, per sample.

    >>> g = np.zeros((1, 3, 3, 3), bool); g[0, 1, 1, 1] = True
    >>> int(dilate(g).sum())
    27
    """
    from scipy import ndimage

    g = np.asarray(grid, bool)
    struct = np.ones((2 * voxels + 1,) * 3, bool)
    if g.ndim == 3:
        return ndimage.binary_dilation(g, struct)
    flat = g.reshape((-1,) + g.shape[-3:])
    return np.stack([ndimage.binary_dilation(x, struct) for x in flat]).reshape(g.shape)

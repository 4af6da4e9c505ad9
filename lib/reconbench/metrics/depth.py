"""Depth-map metrics (per image; average over images yourself, see `mean_over_images`).

Every function takes a predicted depth `pred` and a ground-truth depth `gt` of the same shape
(any shape, usually (H, W)), in scene units (metres; z-depth). Valid pixels are those where the
ground truth g is finite with min_depth < g <= max_depth, i.e. in (min_depth, max_depth]
(defaults: g > 0, g < inf) AND the
prediction is finite and > 0 (a hole in a prediction is not scored here; `coverage` reports how
many valid GT pixels a prediction covered). With g = gt, d = pred over the valid set V:

    abs_rel  = mean |d - g| / g
    sq_rel   = mean (d - g)^2 / g
    rmse     = sqrt(mean (d - g)^2)
    rmse_log = sqrt(mean (ln d - ln g)^2)
    log10    = mean |log10 d - log10 g|
    delta_k  = mean [max(d/g, g/d) < 1.25^k]
    mae      = mean |d - g|
    within_t = mean [|d - g| < t]           (absolute threshold t in scene units)
    coverage = |V| / |valid GT pixels|
    si_log   = 100 sqrt(mean e^2 - (mean e)^2),  e = ln d - ln g   (scale-invariant log error as
               KITTI's benchmark and BTS report it; invariant to a global scale of d)

"Per image" means are the mean of each image's value (the seed's tables); `pooled_metrics` instead
takes all valid pixels of all images as one set (the field's other convention). `nyu_eigen_crop` is
NYU Depth v2's evaluation crop as BTS / AdaBins apply it (rows 45-471, columns 41-601 of 480 x 640,
depth in (1e-3, 10] m, predictions clamped to that range).
"""

from __future__ import annotations

from typing import Iterable

import numpy as np


def valid_mask(pred: np.ndarray, gt: np.ndarray, min_depth: float = 0.0, max_depth: float = np.inf) -> np.ndarray:
    """Boolean mask of pixels scored: finite GT in (min_depth, max_depth] and finite positive prediction."""
    pred, gt = np.asarray(pred), np.asarray(gt)
    if pred.shape != gt.shape:
        raise ValueError(f"depth metrics: pred shape {pred.shape} != gt shape {gt.shape}")
    with np.errstate(invalid="ignore"):
        return np.isfinite(gt) & (gt > min_depth) & (gt <= max_depth) & np.isfinite(pred) & (pred > 0)


def _pairs(pred, gt, min_depth, max_depth) -> tuple[np.ndarray, np.ndarray]:
    m = valid_mask(pred, gt, min_depth, max_depth)
    return np.asarray(pred, np.float64)[m], np.asarray(gt, np.float64)[m]


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if x.size else float("nan")


def abs_rel(pred, gt, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """mean |d - g| / g.

    >>> round(abs_rel(np.array([1.1, 2.0]), np.array([1.0, 2.0])), 6)
    0.05
    """
    d, g = _pairs(pred, gt, min_depth, max_depth)
    return _mean(np.abs(d - g) / g)


def sq_rel(pred, gt, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """mean (d - g)^2 / g."""
    d, g = _pairs(pred, gt, min_depth, max_depth)
    return _mean((d - g) ** 2 / g)


def rmse(pred, gt, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """sqrt(mean (d - g)^2)."""
    d, g = _pairs(pred, gt, min_depth, max_depth)
    return float(np.sqrt(_mean((d - g) ** 2)))


def rmse_log(pred, gt, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """sqrt(mean (ln d - ln g)^2)."""
    d, g = _pairs(pred, gt, min_depth, max_depth)
    return float(np.sqrt(_mean((np.log(d) - np.log(g)) ** 2)))


def log10(pred, gt, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """mean |log10 d - log10 g|."""
    d, g = _pairs(pred, gt, min_depth, max_depth)
    return _mean(np.abs(np.log10(d) - np.log10(g)))


def delta_k(pred, gt, k: int = 1, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """mean [max(d/g, g/d) < 1.25^k]."""
    d, g = _pairs(pred, gt, min_depth, max_depth)
    return _mean((np.maximum(d / g, g / d) < 1.25**k).astype(np.float64))


def mae(pred, gt, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """mean |d - g|."""
    d, g = _pairs(pred, gt, min_depth, max_depth)
    return _mean(np.abs(d - g))


def within(pred, gt, threshold: float, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """Share of valid pixels with |d - g| < threshold (absolute, scene units)."""
    d, g = _pairs(pred, gt, min_depth, max_depth)
    return _mean((np.abs(d - g) < threshold).astype(np.float64))


def coverage(pred, gt, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """Share of valid ground-truth pixels where the prediction is finite and positive."""
    gt = np.asarray(gt)
    with np.errstate(invalid="ignore"):
        gt_valid = np.isfinite(gt) & (gt > min_depth) & (gt <= max_depth)
    n = int(gt_valid.sum())
    return float(valid_mask(pred, gt, min_depth, max_depth).sum() / n) if n else float("nan")


def si_log(pred, gt, min_depth: float = 0.0, max_depth: float = np.inf) -> float:
    """100 sqrt(mean e^2 - (mean e)^2), e = ln d - ln g: 0 for a prediction off by a global scale.

    >>> si_log(np.array([2.0, 4.0]), np.array([1.0, 2.0]))          # d = 2 g: scale only
    0.0
    >>> round(si_log(np.array([1.0, np.e]), np.array([1.0, 1.0])), 6)   # e = (0, 1): std 0.5
    50.0
    """
    d, g = _pairs(pred, gt, min_depth, max_depth)
    if not d.size:
        return float("nan")
    e = np.log(d) - np.log(g)
    return float(100.0 * np.sqrt(max(float(np.mean(e**2) - np.mean(e) ** 2), 0.0)))


def pooled_metrics(preds: Iterable[np.ndarray], gts: Iterable[np.ndarray], min_depth: float = 0.0,
                   max_depth: float = np.inf) -> dict[str, float]:
    """`depth_metrics` (no within_t) over the valid pixels of all images taken together, plus si_log.

    >>> p = [np.array([1.1]), np.array([2.0, 2.0, 2.0])]; g = [np.array([1.0]), np.array([2.0, 2.0, 2.0])]
    >>> round(pooled_metrics(p, g)["abs_rel"], 6)      # 0.1 over 4 pixels (per image: mean(0.1, 0) = 0.05)
    0.025
    """
    ds, gs = [], []
    for pred, gt in zip(preds, gts):
        m = valid_mask(pred, gt, min_depth, max_depth)
        ds.append(np.asarray(pred, np.float64)[m])
        gs.append(np.asarray(gt, np.float64)[m])
    d = np.concatenate(ds) if ds else np.zeros(0)
    g = np.concatenate(gs) if gs else np.zeros(0)
    out = depth_metrics(d, g, (), min_depth, max_depth)
    out["si_log"] = si_log(d, g, min_depth, max_depth)
    return out


def nyu_eigen_crop(shape: tuple[int, int]) -> np.ndarray:
    """Boolean (H, W) mask of NYU's evaluation crop (rows 45-471, columns 41-601 of 480 x 640; half-open
    [45, 471) x [41, 601)), scaled to an image of `shape` (rounded to the nearest pixel edge).

    >>> m = nyu_eigen_crop((480, 640)); int(m.sum()) == (471 - 45) * (601 - 41), bool(m[45, 41]), bool(m[44, 41])
    (True, True, False)
    """
    h, w = shape
    mask = np.zeros((h, w), bool)
    r0, r1 = int(round(45 * h / 480)), int(round(471 * h / 480))
    c0, c1 = int(round(41 * w / 640)), int(round(601 * w / 640))
    mask[r0:r1, c0:c1] = True
    return mask


NYU_MIN_DEPTH, NYU_MAX_DEPTH = 1e-3, 10.0


def nyu_protocol(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pred, gt) as NYU's protocol scores them: gt outside the Eigen crop or outside (1e-3, 10] m set to
    NaN, the prediction clamped to [1e-3, 10] m. (H, W) -> (H, W), (H, W)."""
    gt = np.asarray(gt, np.float64).copy()
    with np.errstate(invalid="ignore"):
        gt[~nyu_eigen_crop(gt.shape) | ~(gt > NYU_MIN_DEPTH) | ~(gt <= NYU_MAX_DEPTH)] = np.nan
    return np.clip(np.asarray(pred, np.float64), NYU_MIN_DEPTH, NYU_MAX_DEPTH), gt


def depth_metrics(pred, gt, thresholds: Iterable[float] = (0.002, 0.004, 0.008), min_depth: float = 0.0,
                  max_depth: float = np.inf) -> dict[str, float]:
    """All metrics above for one image -> {name: value}; `within_<t*1000:g>mm` per threshold."""
    out = {
        "abs_rel": abs_rel(pred, gt, min_depth, max_depth),
        "sq_rel": sq_rel(pred, gt, min_depth, max_depth),
        "rmse": rmse(pred, gt, min_depth, max_depth),
        "rmse_log": rmse_log(pred, gt, min_depth, max_depth),
        "log10": log10(pred, gt, min_depth, max_depth),
        "delta1": delta_k(pred, gt, 1, min_depth, max_depth),
        "delta2": delta_k(pred, gt, 2, min_depth, max_depth),
        "delta3": delta_k(pred, gt, 3, min_depth, max_depth),
        "mae": mae(pred, gt, min_depth, max_depth),
        "coverage": coverage(pred, gt, min_depth, max_depth),
        "si_log": si_log(pred, gt, min_depth, max_depth),
    }
    for t in thresholds:
        out[f"within_{t * 1000:g}mm"] = within(pred, gt, t, min_depth, max_depth)
    return out


def mean_over_images(rows: Iterable[dict[str, float]]) -> dict[str, float]:
    """Average per-image metric dicts key by key, ignoring NaN entries (images with nothing valid)."""
    rows = list(rows)
    keys = sorted({k for r in rows for k in r})
    out = {}
    for k in keys:
        vals = np.array([r[k] for r in rows if k in r], dtype=np.float64)
        vals = vals[np.isfinite(vals)]
        out[k] = float(vals.mean()) if vals.size else float("nan")
    return out


def disparity_metrics(pred_disp, gt_disp, bad_thresholds: Iterable[float] = (1.0, 2.0)) -> dict[str, float]:
    """Stereo metrics on disparity maps (pixels); valid = finite GT > 0 and finite prediction.

    epe = mean |d - g| (end-point error); bad_<t> = share of valid pixels with |d - g| > t.
    """
    pred_disp, gt_disp = np.asarray(pred_disp, np.float64), np.asarray(gt_disp, np.float64)
    if pred_disp.shape != gt_disp.shape:
        raise ValueError(f"disparity metrics: pred shape {pred_disp.shape} != gt shape {gt_disp.shape}")
    with np.errstate(invalid="ignore"):
        m = np.isfinite(gt_disp) & (gt_disp > 0) & np.isfinite(pred_disp)
    err = np.abs(pred_disp[m] - gt_disp[m])
    out = {"epe": _mean(err), "coverage": float(m.sum() / max(1, (np.isfinite(gt_disp) & (gt_disp > 0)).sum()))}
    for t in bad_thresholds:
        out[f"bad_{t:g}"] = _mean((err > t).astype(np.float64))
    return out

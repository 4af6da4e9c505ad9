"""Score estimated cameras against ground truth: the per-scene metrics of reports/metrics/poses.json."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from reconbench.metrics.poses import (AUC_THRESHOLDS_DEG, center_errors, extent, pair_errors, pose_auc,
                                      registration_ratio, relative_pose_errors)
from reconbench.scene import Camera


def align_to_gt(gt: Sequence[Camera], est: Sequence[Camera | None]) -> tuple[float, np.ndarray, np.ndarray] | None:
    """Sim(3) (s, R, t) mapping estimated camera centres onto ground truth, or None with < 3 registered."""
    idx = [k for k, c in enumerate(est) if c is not None]
    if len(idx) < 3:
        return None
    _, sim = center_errors(np.stack([gt[k].center for k in idx]), np.stack([est[k].center for k in idx]))
    return sim


def score_cameras(gt: Sequence[Camera], est: Sequence[Camera | None],
                  thresholds: Sequence[float] = AUC_THRESHOLDS_DEG) -> tuple[dict, np.ndarray]:
    """Ground-truth metrics of one scene.

    Args:
        gt: N ground-truth cameras in view order.
        est: N estimated cameras in the same order, None for unregistered views.
    Returns:
        metrics {"registered_ratio", "auc@5", "auc@10", "auc@20", "center_err_median_m",
        "center_err_max_m", "center_err_rel"} (centre errors NaN when fewer than 3 views register;
        center_err_rel = median error / extent, extent = largest distance between two GT centres)
        and the (P, 4) pair table (i, j, rot_err_deg, trans_err_deg) of `relative_pose_errors`.
    """
    pairs = relative_pose_errors(gt, est)
    err = pair_errors(pairs) if len(pairs) else np.array([np.inf])
    aucs = pose_auc(err, thresholds)
    m: dict = {"registered_ratio": registration_ratio(est)}
    m.update({f"auc@{t:g}": a for t, a in zip(thresholds, aucs)})
    idx = [k for k, c in enumerate(est) if c is not None]
    med = mx = rel = float("nan")
    if len(idx) >= 3:
        gt_c = np.stack([gt[k].center for k in idx])
        e, _ = center_errors(gt_c, np.stack([est[k].center for k in idx]))
        med, mx = float(np.median(e)), float(e.max())
        rel = med / extent(np.stack([c.center for c in gt]))
    m.update({"center_err_median_m": med, "center_err_max_m": mx, "center_err_rel": rel})
    return m, pairs

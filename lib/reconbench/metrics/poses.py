"""Camera pose metrics (docs/design.md, Metrics).

Cameras follow reconbench.scene.Camera: world-to-camera `x_cam = R x_world + t`.
All angles are in degrees.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from reconbench.geometry import apply_sim3, umeyama_sim3

AUC_THRESHOLDS_DEG = (5.0, 10.0, 20.0)


def _rotation(name: str, R: np.ndarray) -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"{name}: expected a (3, 3) rotation matrix, got shape {R.shape}")
    return R


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of the relative rotation R_a^T R_b: theta = arccos(clip((trace(R_a^T R_b) - 1) / 2, -1, 1)).

    Args:
        R_a, R_b: (3, 3) rotation matrices.
    Returns:
        Angle in degrees, in [0, 180].

    >>> c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    >>> round(rotation_angle_deg(np.eye(3), np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])), 6)
    30.0
    """
    R_a, R_b = _rotation("R_a", R_a), _rotation("R_b", R_b)
    cos = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def translation_angle_deg(t_a: np.ndarray, t_b: np.ndarray) -> float:
    """Angle between two translation directions: arccos(clip(t_a . t_b / (|t_a| |t_b|), -1, 1)).

    No folding to [0, 90]: an SfM reconstruction fixes the sign of the baseline, so a reversed
    direction is a 180-degree error (unlike two-view essential-matrix evaluations, which use
    min(e, 180 - e)). A zero-length `t_b` (a degenerate estimate) counts as 180 degrees.

    Args:
        t_a: (3,) reference translation, non-zero.
        t_b: (3,) translation to score.
    Returns:
        Angle in degrees, in [0, 180].

    >>> translation_angle_deg(np.array([1., 0, 0]), np.array([1., 1, 0]))
    45.0
    """
    t_a, t_b = np.asarray(t_a, dtype=np.float64), np.asarray(t_b, dtype=np.float64)
    if t_a.shape != (3,) or t_b.shape != (3,):
        raise ValueError(f"expected two (3,) translations, got shapes {t_a.shape} and {t_b.shape}")
    na, nb = np.linalg.norm(t_a), np.linalg.norm(t_b)
    if na < 1e-12:
        raise ValueError("t_a has zero length: the reference cameras coincide, so no direction exists")
    if nb < 1e-12:
        return 180.0
    return float(np.round(np.degrees(np.arccos(np.clip(t_a @ t_b / (na * nb), -1.0, 1.0))), 10))


def relative_pose(R_i: np.ndarray, t_i: np.ndarray, R_j: np.ndarray, t_j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of camera j relative to camera i: R_ij = R_j R_i^T, t_ij = t_j - R_ij t_i (x_j = R_ij x_i + t_ij)."""
    R_ij = np.asarray(R_j) @ np.asarray(R_i).T
    return R_ij, np.asarray(t_j) - R_ij @ np.asarray(t_i)


def relative_pose_errors(gt: Sequence, est: Sequence, coincident_tol: float = 1e-4) -> np.ndarray:
    """Per-pair relative pose errors over all view pairs i < j.

    For each pair the relative motions (R_ij, t_ij) of ground truth and estimate are compared:
    rot_err = angle(R_ij_gt^T R_ij_est), trans_err = angle(t_ij_gt, t_ij_est). A pair with an
    unregistered view (est[k] is None) gets inf for both. A pair whose ground-truth centres
    coincide (baseline below `coincident_tol` times the median baseline: a pure rotation, e.g. the
    same viewpoint shot twice) has no translation direction: its trans_err is NaN, and
    `pair_errors` scores it by rotation alone.

    Args:
        gt: N ground-truth cameras (objects with `.R` (3, 3) and `.t` (3,)).
        est: N estimated cameras in the same view order, or None for unregistered views.
    Returns:
        (P, 4) float array, P = N (N - 1) / 2, columns (i, j, rot_err_deg, trans_err_deg),
        rows in order (0, 1), (0, 2), ..., (N-2, N-1).
    """
    if len(gt) != len(est):
        raise ValueError(f"gt has {len(gt)} cameras but est has {len(est)}; pass None for unregistered views")
    n = len(gt)
    ij = [(i, j) for i in range(n) for j in range(i + 1, n)]
    rel_gt = {p: relative_pose(gt[p[0]].R, gt[p[0]].t, gt[p[1]].R, gt[p[1]].t) for p in ij}
    baselines = np.array([np.linalg.norm(rel_gt[p][1]) for p in ij])
    min_baseline = coincident_tol * float(np.median(baselines)) if len(ij) else 0.0
    rows = []
    for (i, j), b in zip(ij, baselines):
        if est[i] is None or est[j] is None:
            rows.append((i, j, np.inf, np.inf))
            continue
        R_g, t_g = rel_gt[(i, j)]
        R_e, t_e = relative_pose(est[i].R, est[i].t, est[j].R, est[j].t)
        t_err = translation_angle_deg(t_g, t_e) if b > min_baseline else np.nan
        rows.append((i, j, rotation_angle_deg(R_g, R_e), t_err))
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def pair_errors(pairs: np.ndarray) -> np.ndarray:
    """(P,) pair error = max(rot_err, trans_err) of a (P, 4) `relative_pose_errors` table.

    A NaN translation error (coincident ground-truth centres) is ignored: the rotation error alone counts.
    """
    pairs = np.asarray(pairs, dtype=np.float64)
    if pairs.ndim != 2 or pairs.shape[1] != 4:
        raise ValueError(f"expected a (P, 4) pair table, got shape {pairs.shape}")
    return np.fmax(pairs[:, 2], pairs[:, 3])


def pose_auc(errors: np.ndarray, thresholds: Sequence[float] = AUC_THRESHOLDS_DEG) -> list[float]:
    """Area under the recall-vs-error curve up to each threshold, normalised to [0, 1].

    With the errors sorted e_1 <= ... <= e_P and recall r_k = k / P, the curve is the piecewise
    linear interpolation through (0, 0), (e_1, r_1), ..., held flat from the last e_k <= T up to T:
        AUC@T = (1 / T) * integral_0^T recall(e) de      (trapezoid rule)
    The integration is exactly LoFTR's `error_auc` (zju3dv/LoFTR src/utils/metrics.py: errors
    prefixed with 0, recall linspace(0, 1), np.trapz up to the threshold). inf or NaN errors
    (failures) count in P but never reach any threshold.

    Args:
        errors: (P,) per-pair errors in degrees (P >= 1).
        thresholds: thresholds T > 0 in degrees.
    Returns:
        One AUC per threshold.

    >>> pose_auc(np.array([1.0, 2.0, 3.0, 20.0]), [5.0])
    [0.525]
    """
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    if e.size == 0:
        raise ValueError("pose_auc needs at least one error")
    e = np.sort(np.where(np.isnan(e), np.inf, e))
    recall = np.arange(1, len(e) + 1) / len(e)
    e = np.r_[0.0, e]
    recall = np.r_[0.0, recall]
    aucs = []
    for T in thresholds:
        if not T > 0:
            raise ValueError(f"thresholds must be positive, got {T}")
        last = int(np.searchsorted(e, T))
        x = np.r_[e[:last], T]
        y = np.r_[recall[:last], recall[last - 1]]
        aucs.append(float(np.round(np.trapezoid(y, x) / T, 12)))
    return aucs


def registration_ratio(est: Sequence) -> float:
    """Share of views with an estimated pose: |{k : est[k] is not None}| / N."""
    if len(est) == 0:
        raise ValueError("registration_ratio of an empty view list is undefined")
    return sum(c is not None for c in est) / len(est)


def center_errors(gt_centers: np.ndarray, est_centers: np.ndarray) -> tuple[np.ndarray, tuple[float, np.ndarray, np.ndarray]]:
    """Camera-centre errors after Sim(3) alignment of the estimate onto the ground truth.

    (s, R, t) = umeyama_sim3(est, gt); err_k = ||s R est_k + t - gt_k||.

    Args:
        gt_centers: (M, 3) ground-truth centres of the registered views, M >= 3.
        est_centers: (M, 3) estimated centres, same order.
    Returns:
        (M,) errors in ground-truth units, and the alignment (s, R, t).
    """
    s, R, t = umeyama_sim3(est_centers, gt_centers)
    err = np.linalg.norm(apply_sim3(s, R, t, est_centers) - np.asarray(gt_centers, float), axis=1)
    return err, (s, R, t)


def extent(points: np.ndarray) -> float:
    """Scene extent used to normalise centre errors: the largest pairwise distance of (N, 3) points."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"expected (N, 3) points, got {p.shape}")
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    return float(d.max()) if len(p) else 0.0

"""Pose metrics and geometry against hand-computed answers."""

import numpy as np
import pytest

from reconbench.geometry import apply_sim3, project, reprojection_errors, triangulate_dlt, umeyama_sim3
from reconbench.metrics.poses import (center_errors, extent, pair_errors, pose_auc, registration_ratio, relative_pose_errors,
                                      rotation_angle_deg, translation_angle_deg)
from reconbench.scene import Camera, look_at


def rot_axis_angle(axis, deg):
    """Rodrigues: R = I + sin(a) [k]x + (1 - cos(a)) [k]x^2."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(deg)
    return np.eye(3) + np.sin(a) * Kx + (1 - np.cos(a)) * Kx @ Kx


def cam(view, R, t):
    return Camera(view, 640, 480, 500.0, 500.0, 319.5, 239.5, R, t)


def test_rotation_angle_known_rotations():
    R0 = rot_axis_angle([0.3, -1.0, 2.0], 50.0)
    assert rotation_angle_deg(R0, R0 @ rot_axis_angle([1, 1, 0], 30.0)) == pytest.approx(30.0, abs=1e-9)
    assert rotation_angle_deg(np.eye(3), rot_axis_angle([0, 0, 1], 180.0)) == pytest.approx(180.0, abs=1e-6)
    # identical matrices with rounding noise must not give NaN from arccos(1 + eps)
    assert rotation_angle_deg(R0, R0 * (1 + 1e-15)) == pytest.approx(0.0, abs=1e-5)
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        rotation_angle_deg(np.eye(4), np.eye(3))


def test_translation_angle():
    assert translation_angle_deg(np.array([1.0, 0, 0]), np.array([0, 2.0, 0])) == pytest.approx(90.0)
    assert translation_angle_deg(np.array([1.0, 0, 0]), np.array([-3.0, 0, 0])) == pytest.approx(180.0)  # no folding
    assert translation_angle_deg(np.array([0, 0, 1.0]), np.array([0, 1.0, 1.0])) == pytest.approx(45.0)
    assert translation_angle_deg(np.array([0, 0, 1.0]), np.zeros(3)) == 180.0
    with pytest.raises(ValueError, match="zero length"):
        translation_angle_deg(np.zeros(3), np.array([1.0, 0, 0]))


def test_pose_auc_hand_computed():
    # sorted errors 1, 2, 3, 20 with recall .25 .. 1: area up to 5 is
    # 0.125 + 0.375 + 0.625 + 0.75 * 2 = 2.625 -> 0.525; up to 10 it is 2.625 + 0.75 * 5 = 6.375 -> 0.6375
    assert pose_auc(np.array([3.0, 1.0, 20.0, 2.0]), [5, 10]) == pytest.approx([0.525, 0.6375])
    # an error equal to the threshold is not yet recalled: up to 20 the curve stays at 0.75 from 3 on,
    # area 1.125 + 17 * 0.75 = 13.875 -> 0.69375
    assert pose_auc(np.array([1.0, 2.0, 3.0, 20.0]), [20]) == pytest.approx([0.69375])
    assert pose_auc(np.zeros(7), [5, 10, 20]) == pytest.approx([1.0, 1.0, 1.0])
    # failures (inf, NaN) count in the denominator only
    assert pose_auc(np.array([0.0, np.inf, np.nan, np.inf]), [5]) == pytest.approx([0.25])
    with pytest.raises(ValueError):
        pose_auc(np.array([]), [5])


def test_registration_ratio():
    assert registration_ratio([1, None, 2, None]) == 0.5
    with pytest.raises(ValueError):
        registration_ratio([])


def ring_cameras(n=6, radius=2.0):
    cams = []
    for k in range(n):
        a = 2 * np.pi * k / n
        R, t = look_at(np.array([radius * np.cos(a), radius * np.sin(a), 0.5]), np.zeros(3))
        cams.append(cam(k, R, t))
    return cams


def test_relative_pose_errors_of_perturbed_and_similar_cameras():
    gt = ring_cameras()
    # a similarity transform of the whole rig leaves every relative pose error at 0
    s, Q, d = 3.0, rot_axis_angle([1, 2, 3], 40.0), np.array([5.0, -1.0, 2.0])
    moved = [cam(c.view, c.R @ Q.T, s * c.t - c.R @ Q.T @ d) for c in gt]  # centre -> s Q C + d
    assert np.allclose([m.center for m in moved], [s * Q @ c.center + d for c in gt])
    pairs = relative_pose_errors(gt, moved)
    assert pairs.shape == (15, 4) and np.allclose(pairs[:, 2:], 0.0, atol=1e-5)
    # rotating camera 2 about its own centre by 10 deg: pairs with view 2 have rotation error 10
    est = list(gt)
    R2 = rot_axis_angle([0, 1, 0], 10.0) @ gt[2].R
    est[2] = cam(2, R2, -R2 @ gt[2].center)
    est[4] = None
    pairs = relative_pose_errors(gt, est)
    by = {(int(i), int(j)): (r, t) for i, j, r, t in pairs}
    assert by[(1, 2)][0] == pytest.approx(10.0, abs=1e-6) and by[(2, 3)][0] == pytest.approx(10.0, abs=1e-6)
    assert by[(0, 1)] == pytest.approx((0.0, 0.0), abs=1e-5)
    assert np.isinf(by[(3, 4)][0]) and np.isinf(by[(4, 5)][1])
    with pytest.raises(ValueError, match="None for unregistered"):
        relative_pose_errors(gt, est[:3])


def test_umeyama_recovers_known_sim3():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(50, 3))
    s, R, t = 2.5, rot_axis_angle([0.2, 1.0, -0.4], 73.0), np.array([1.0, -2.0, 0.5])
    dst = s * src @ R.T + t
    s2, R2, t2 = umeyama_sim3(src, dst)
    assert s2 == pytest.approx(s) and np.allclose(R2, R) and np.allclose(t2, t)
    # with 1 mm noise on a ~2.5 m spread the estimate stays within a small tolerance
    s3, R3, t3 = umeyama_sim3(src, dst + rng.normal(scale=1e-3, size=dst.shape))
    assert s3 == pytest.approx(s, rel=1e-3) and rotation_angle_deg(R3, R) < 0.05 and np.allclose(t3, t, atol=5e-3)
    assert np.allclose(apply_sim3(s2, R2, t2, src), dst)
    with pytest.raises(ValueError, match="at least 3"):
        umeyama_sim3(src[:2], dst[:2])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        umeyama_sim3(src[:, :2], dst[:, :2])


def test_umeyama_reflection_guard():
    # dst is a mirror image of src: the best *rotation* is not the reflection
    src = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    _, R, _ = umeyama_sim3(src, src * np.array([1, 1, -1.0]))
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_center_errors_and_extent():
    gt = np.array([[0, 0, 0], [4, 0, 0], [0, 3, 0], [0, 0, 1.0]])
    est = gt / 2 + 7  # a pure similarity: zero error after alignment
    err, (s, _, _) = center_errors(gt, est)
    assert np.allclose(err, 0, atol=1e-9) and s == pytest.approx(2.0)
    assert extent(gt) == pytest.approx(5.0)  # (4,0,0)-(0,3,0)


def test_projection_and_triangulation():
    c1, c2 = ring_cameras(4)[:2]
    X = np.array([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]])
    uv1, z1 = project(c1.K, c1.R, c1.t, X)
    # the look-at target (origin) projects to the principal point
    assert np.allclose(uv1[1], [319.5, 239.5]) and z1[1] == pytest.approx(np.linalg.norm(c1.center))
    assert np.allclose(reprojection_errors(c1.K, c1.R, c1.t, X, uv1 + [3.0, 4.0]), 5.0)
    uv2, _ = project(c2.K, c2.R, c2.t, X)
    P = [c.K @ np.hstack([c.R, c.t[:, None]]) for c in (c1, c2)]
    assert np.allclose(triangulate_dlt(P, np.stack([uv1[0], uv2[0]])), X[0])


def test_coincident_gt_centres_score_by_rotation_alone():
    gt = ring_cameras(4)
    # view 3 re-shoots view 0's viewpoint rotated 180 degrees in the image plane (as in templeSparseRing)
    flip = np.diag([-1.0, -1.0, 1.0])
    gt[3] = cam(3, flip @ gt[0].R, flip @ gt[0].t)
    est = list(gt)
    R3 = rot_axis_angle([0, 0, 1], 7.0) @ gt[3].R
    est[3] = cam(3, R3, -R3 @ gt[3].center + np.array([0.01, 0, 0]))  # tiny spurious baseline
    pairs = relative_pose_errors(gt, est)
    row = pairs[(pairs[:, 0] == 0) & (pairs[:, 1] == 3)][0]
    assert np.isnan(row[3]) and row[2] == pytest.approx(7.0, abs=1e-6)
    assert pair_errors(pairs)[(pairs[:, 0] == 0) & (pairs[:, 1] == 3)][0] == pytest.approx(7.0, abs=1e-6)

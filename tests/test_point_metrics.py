"""Point-cloud metrics against cases with known answers and against open3d's distances."""

import doctest

import numpy as np
import pytest

from reconbench.metrics import points as pm


def test_doctests():
    assert doctest.testmod(pm).failed == 0


def grid_plane(n: int, z: float = 0.0, step: float = 0.01) -> np.ndarray:
    """(n*n, 3) points on a regular grid in the plane at height z."""
    xs = np.arange(n) * step
    x, y = np.meshgrid(xs, xs)
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)


def test_shifted_plane_known_distances():
    gt = grid_plane(20)
    pred = grid_plane(20, z=0.003)  # every point exactly 3 mm above its twin
    acc, comp, overall = pm.accuracy_completeness(pred, gt)
    assert acc == pytest.approx(0.003) and comp == pytest.approx(0.003) and overall == pytest.approx(0.003)
    assert pm.chamfer(pred, gt) == pytest.approx(0.006)
    assert pm.chamfer(pred, gt, squared=True) == pytest.approx(2 * 0.003**2)
    assert pm.fscore(pred, gt, tau=0.004) == pytest.approx((1.0, 1.0, 1.0))
    assert pm.fscore(pred, gt, tau=0.002) == pytest.approx((0.0, 0.0, 0.0))


def test_half_coverage_completeness_and_fscore():
    gt = grid_plane(20)                  # 20 x 20 points, x in [0, 0.19]
    pred = gt[gt[:, 0] < 0.095]          # left half exactly (10 columns)
    p, r, f = pm.fscore(pred, gt, tau=0.001)
    assert p == pytest.approx(1.0) and r == pytest.approx(0.5) and f == pytest.approx(2 / 3)
    # missing column k (k = 1..10) is k cm from the nearest predicted column: mean over all GT points
    comp_expected = np.mean(np.concatenate([np.zeros(10), np.arange(1, 11) * 0.01]))
    acc, comp, _ = pm.accuracy_completeness(pred, gt)
    assert acc == pytest.approx(0.0) and comp == pytest.approx(comp_expected)
    # with a 4.5 cm outlier cut, only the columns at 1..4 cm count, beside the 10 covered ones
    _, comp_cut, _ = pm.accuracy_completeness(pred, gt, outlier_cut=0.045)
    assert comp_cut == pytest.approx(np.mean(np.concatenate([np.zeros(10), [0.01, 0.02, 0.03, 0.04]])))


def test_outliers_are_excluded_not_clamped():
    gt = grid_plane(10)
    pred = np.concatenate([grid_plane(10, z=0.002), [[5.0, 5.0, 5.0]]])  # one far outlier
    acc, _, _ = pm.accuracy_completeness(pred, gt, outlier_cut=0.02)
    assert acc == pytest.approx(0.002)
    acc_all, _, _ = pm.accuracy_completeness(pred, gt)
    assert acc_all > 0.05


def test_thinning_makes_density_irrelevant():
    gt = grid_plane(20, step=0.01)
    dense = grid_plane(80, step=0.0025)  # 4x denser, trimmed to the same 0.19 x 0.19 m patch
    dense = dense[(dense[:, 0] <= 0.19 + 1e-9) & (dense[:, 1] <= 0.19 + 1e-9)]
    dense[:, 2] += 0.001
    thinned = pm.thin(dense, 0.01)
    # one point per 1 cm cell: the 0.19 m patch spans 20 cells per axis (last row sits in cell 19)
    assert len(thinned) == 400
    cells = np.floor(thinned / 0.01).astype(int)
    assert len(np.unique(cells, axis=0)) == len(thinned)
    assert set(map(tuple, thinned)).issubset(set(map(tuple, dense)))
    # order independence
    perm = np.random.default_rng(0).permutation(len(dense))
    assert set(map(tuple, pm.thin(dense[perm], 0.01))) == set(map(tuple, thinned))


# ----------------------------------------------------------------------------- DTU's procedure
# jzhangbs/DTUeval-python eval.py: the prediction thinned greedily by a KD-tree radius query (a point still
# present is kept, its neighbours within the radius dropped), the ground truth as is; then
# mean_d2s = mean(d_pred->gt[d < max_dist]), mean_s2d = mean(d_gt->pred[d < max_dist]), overall = their mean.

def test_dtu_accuracy_completeness_on_hand_placed_points():
    pred = np.array([[0.0, 0, 0],      # kept (first)
                     [0.125, 0, 0],    # 0.125 from the kept (0,0,0): dropped
                     [0.25, 0, 0],     # exactly the radius from (0,0,0): dropped (ball queries include it)
                     [0.5, 0, 0],      # 0.5 from (0,0,0), the only kept point so far: kept
                     [0.625, 0, 0],    # 0.125 from the kept (0.5,0,0): dropped
                     [4.0, 0, 0]])     # kept; far from everything
    gt = np.array([[0.0, 0, 0.5],      # 0.5 from (0,0,0)
                   [0.5, 0, 0.25],     # 0.25 from (0.5,0,0)
                   [0.0, 0, -1.5],     # 1.5 from (0,0,0)
                   [0.0, -2, 0]])      # exactly 2.0 = max_dist from (0,0,0): excluded (strict <)
    radius, max_dist = 0.25, 2.0
    assert np.array_equal(pm.thin_radius(pred, radius), pred[[0, 3, 5]])
    # d2s of the kept (0,0,0), (0.5,0,0), (4,0,0): 0.5, 0.25, sqrt(3.5^2 + 0.25^2) = 3.509 (>= 2: excluded)
    acc_expected = (0.5 + 0.25) / 2
    # s2d of the 4 GT points to the kept points: 0.5, 0.25, 1.5, 2.0 (excluded)
    comp_expected = (0.5 + 0.25 + 1.5) / 3
    acc, comp, overall = pm.accuracy_completeness(pred, gt, spacing=radius, outlier_cut=max_dist)
    assert abs(acc - acc_expected) < 1e-6 and abs(comp - comp_expected) < 1e-6
    assert abs(overall - (acc_expected + comp_expected) / 2) < 1e-6
    # F-score at tau = 0.5, strict: P = 1/3 (only 0.25 < 0.5), R = 1/4, F = 2 (1/12) / (7/12) = 2/7
    p, r, f = pm.fscore(*pm.prepare_clouds(pred, gt, radius), tau=0.5)
    assert (p, r) == pytest.approx((1 / 3, 1 / 4), abs=1e-12) and f == pytest.approx(2 / 7, abs=1e-12)
    # the GT is not thinned: 0.25-spaced GT points all count
    gt_dense = np.array([[0.0, 0, 0.25], [0.0, 0, 0.5]])
    _, comp_dense, _ = pm.accuracy_completeness(pred, gt_dense, spacing=radius, outlier_cut=max_dist)
    assert abs(comp_dense - (0.25 + 0.5) / 2) < 1e-6


def dtu_thin_reference(points: np.ndarray, radius: float) -> np.ndarray:
    """DTUeval-python's loop written out on a full distance matrix (no KD-tree), in input order."""
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    mask = np.ones(len(points), dtype=bool)
    for curr in range(len(points)):
        if mask[curr]:
            mask[d[curr] <= radius] = False
            mask[curr] = True
    return points[mask]


def test_radius_thinning_matches_the_dtu_loop_on_random_points():
    rng = np.random.default_rng(3)
    pts = rng.random((400, 3)) * 0.1
    r = 0.012
    thinned = pm.thin_radius(pts, r)
    assert np.array_equal(thinned, dtu_thin_reference(pts, r))
    assert 10 < len(thinned) < 400
    d = np.linalg.norm(thinned[:, None] - thinned[None], axis=-1) + np.eye(len(thinned)) * 1e9
    assert d.min() > r                                                     # kept points are > r apart
    assert pm.nearest_distances(pts, thinned).max() <= r                   # and cover every input point
    gt = rng.random((300, 3)) * 0.1
    cut = 0.01
    d2s = np.linalg.norm(thinned[:, None] - gt[None], axis=-1).min(1)
    s2d = np.linalg.norm(gt[:, None] - thinned[None], axis=-1).min(1)
    acc, comp, overall = pm.accuracy_completeness(pts, gt, spacing=r, outlier_cut=cut)
    assert abs(acc - d2s[d2s < cut].mean()) < 1e-6 and abs(comp - s2d[s2d < cut].mean()) < 1e-6


def test_grid_thinning_is_the_option():
    rng = np.random.default_rng(4)
    pred, gt = rng.random((300, 3)), rng.random((250, 3))
    got = pm.accuracy_completeness(pred, gt, spacing=0.1, thinning="grid")
    want = pm.accuracy_completeness(pm.thin(pred, 0.1), pm.thin(gt, 0.1))
    assert got == pytest.approx(want, abs=1e-12)
    assert got != pytest.approx(pm.accuracy_completeness(pred, gt, spacing=0.1), abs=1e-6)
    with pytest.raises(ValueError, match="thinning"):
        pm.accuracy_completeness(pred, gt, spacing=0.1, thinning="voxel")


def test_against_open3d_point_to_point_distances():
    import open3d as o3d   # a pinned dependency (open3d-cpu, requirements.lock): missing must fail, not skip
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(500, 3)), rng.normal(size=(700, 3)) + 0.1
    pa, pb = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
    pa.points, pb.points = o3d.utility.Vector3dVector(a), o3d.utility.Vector3dVector(b)
    d_ab = np.asarray(pa.compute_point_cloud_distance(pb))
    d_ba = np.asarray(pb.compute_point_cloud_distance(pa))
    assert np.allclose(pm.nearest_distances(a, b), d_ab)
    acc, comp, overall = pm.accuracy_completeness(a, b)
    assert acc == pytest.approx(d_ab.mean()) and comp == pytest.approx(d_ba.mean())
    assert overall == pytest.approx((d_ab.mean() + d_ba.mean()) / 2)
    p, r, _ = pm.fscore(a, b, tau=0.3)
    assert p == pytest.approx((d_ab < 0.3).mean()) and r == pytest.approx((d_ba < 0.3).mean())


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        pm.chamfer(np.zeros((4, 2)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="empty"):
        pm.accuracy_completeness(np.zeros((0, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="NaN"):
        pm.chamfer(np.array([[np.nan, 0, 0]]), np.zeros((4, 3)))
    assert pm.fscore(np.zeros((0, 3)), np.zeros((4, 3)), 0.1) == (0.0, 0.0, 0.0)


def test_emd_is_the_optimal_matching():
    # pred {(0,0,0), (1,0,0)}, gt {(1,0,0), (1,1,0)}: matchings cost (1 + 1) / 2 = 1 and (sqrt2 + 0) / 2
    pred = np.array([[0.0, 0, 0], [1, 0, 0]])
    gt = np.array([[1.0, 0, 0], [1, 1, 0]])
    assert pm.emd(pred, gt) == pytest.approx(np.sqrt(2) / 2, abs=1e-12)
    assert pm.emd(pred[::-1], gt) == pytest.approx(np.sqrt(2) / 2, abs=1e-12)
    # a translation by (0, 0, 0.3) of a cloud of well-separated points: every point matched to its image
    a = np.random.default_rng(1).random((40, 3)) * 10
    assert pm.emd(a, a[::-1] + [0, 0, 0.3]) == pytest.approx(0.3, abs=1e-9)
    with pytest.raises(ValueError, match="equal size"):
        pm.emd(a, a[:5])


def test_density_aware_chamfer_known_answers():
    one, other = np.zeros((1, 3)), np.array([[0.0, 0.0, 0.1]])
    assert pm.density_aware_chamfer(one, other, alpha=10.0) == pytest.approx(1 - np.exp(-1.0), rel=1e-12)
    assert pm.density_aware_chamfer(one, other, alpha=10.0, squared=True) == pytest.approx(1 - np.exp(-0.1))
    # three predicted points crowd onto gt[0] (distances 0, 0.1, 0.1: n = 3); on the gt side both gt points
    # have pred[0] as nearest (distances 0 and 2: n = 2). No ties between neighbours.
    pred = np.array([[0.0, 0, 0], [0, 0, 0.1], [0, 0, -0.1]])
    gt = np.array([[0.0, 0, 0], [2.0, 0, 0]])
    alpha = 0.5
    pred_side = np.mean([1 - 1 / 3, 1 - np.exp(-0.1 * alpha) / 3, 1 - np.exp(-0.1 * alpha) / 3])
    gt_side = np.mean([1 - 1 / 2, 1 - np.exp(-2 * alpha) / 2])
    assert pm.density_aware_chamfer(pred, gt, alpha) == pytest.approx(0.5 * (pred_side + gt_side), rel=1e-12)
    # the same budget spread out (one point per gt point) scores better
    spread = np.array([[0.0, 0, 0], [2.0, 0, 0.1], [0, 0, 0.1]])
    assert pm.density_aware_chamfer(spread, gt, alpha) < pm.density_aware_chamfer(pred, gt, alpha)
    with pytest.raises(ValueError, match="alpha"):
        pm.density_aware_chamfer(pred, gt, 0.0)


def test_density_aware_chamfer_agrees_with_the_volumetric_loss():
    import torch

    from reconbench.families.volumetric.losses import dcd

    rng = np.random.default_rng(2)
    a, b = rng.random((64, 3)), rng.random((80, 3))
    loss = dcd(torch.as_tensor(a)[None], torch.as_tensor(b)[None], alpha=40.0).item()
    assert pm.density_aware_chamfer(a, b, alpha=40.0) == pytest.approx(loss, rel=1e-9)

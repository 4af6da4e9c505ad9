"""Voxel metrics against cases with known answers (reconbench.metrics.voxels)."""

import numpy as np
import pytest

from reconbench.metrics import voxels as V


def cube(G=8, lo=(0, 0, 0), size=2):
    g = np.zeros((G, G, G), bool)
    z, y, x = lo
    g[z:z + size, y:y + size, x:x + size] = True
    return g


def test_shifted_cube_iou_f1():
    # two 2x2x2 cubes shifted by one voxel along x: overlap 4, union 12
    p, g = cube(lo=(0, 0, 0)), cube(lo=(0, 0, 1))
    assert V.confusion(p, g) == (4, 4, 4)
    assert V.iou(p, g) == pytest.approx(4 / 12)
    assert V.f1(p, g) == pytest.approx(2 * 4 / (2 * 4 + 4 + 4))


def test_empty_grids_are_perfect_and_disjoint_are_zero():
    e = np.zeros((4, 4, 4), bool)
    assert V.f1(e, e) == 1.0 and V.iou(e, e) == 1.0
    assert V.f1(cube(4, size=1), cube(4, lo=(3, 3, 3), size=1)) == 0.0


def test_mask_restricts_scoring():
    p, g = cube(lo=(0, 0, 0)), cube(lo=(0, 0, 1))
    mask = np.zeros_like(p)
    mask[:, :, 1] = True              # only the x = 1 slab: there p and g agree on 4 voxels
    assert V.confusion(p, g, mask) == (4, 0, 0)
    assert V.f1(p, g, mask) == 1.0


def test_threshold_sweep_known_values():
    prob = np.array([[0.9, 0.6, 0.45, 0.2]])
    gt = np.array([[1, 1, 0, 1]], bool)
    s = V.threshold_sweep(prob, gt, [0.3, 0.5, 0.95])
    # t=0.3: P={0,1,2} TP=2 FP=1 FN=1 -> F1=4/6; t=0.5: TP=2 FN=1 -> 4/5; t=0.95: nothing predicted -> 0
    assert s["f1"] == pytest.approx([4 / 6, 4 / 5, 0.0])
    assert s["iou"] == pytest.approx([2 / 4, 2 / 3, 0.0])
    assert s["precision"][1] == pytest.approx(1.0) and s["recall"][1] == pytest.approx(2 / 3)


def test_threshold_is_inclusive():
    # p >= t counts as occupied (seed eq. 4.7)
    s = V.threshold_sweep(np.array([[0.5]]), np.array([[1]], bool), [0.5])
    assert s["f1"][0] == 1.0


def test_mean_over_samples_vs_pooled():
    # sample 0: perfect on 1 voxel; sample 1: 0 of 3 found -> mean F1 0.5, pooled 2*1/(2+0+3)=0.4
    prob = np.array([[1.0, 0, 0, 0], [0, 0, 0, 0]])
    gt = np.array([[1, 0, 0, 0], [1, 1, 1, 0]], bool)
    assert V.threshold_sweep(prob, gt, [0.5])["f1"][0] == pytest.approx(0.5)
    assert V.threshold_sweep(prob, gt, [0.5], pooled=True)["f1"][0] == pytest.approx(0.4)


def test_calibrate_threshold_picks_the_separating_value():
    prob = np.array([[0.8, 0.7, 0.42, 0.41, 0.1]])
    gt = np.array([[1, 1, 1, 0, 0]], bool)
    t, s = V.calibrate_threshold(prob, gt, [0.2, 0.415, 0.6])
    assert t == pytest.approx(0.415) and s == pytest.approx(1.0)
    with pytest.raises(ValueError, match="metric"):
        V.calibrate_threshold(prob, gt, [0.5], metric="auc")


def test_sweep_with_mask_per_sample():
    prob = np.array([[0.9, 0.9, 0.1, 0.1]])
    gt = np.array([[1, 0, 1, 0]], bool)
    mask = np.array([[False, True, True, True]])
    c = V.sweep_counts(prob, gt, [0.5], mask)
    assert c[0, 0].tolist() == [0, 1, 1]


def test_dilate_counts():
    g = np.zeros((1, 5, 5, 5), bool)
    g[0, 2, 2, 2] = True
    assert int(V.dilate(g).sum()) == 27
    corner = np.zeros((5, 5, 5), bool)
    corner[0, 0, 0] = True
    assert int(V.dilate(corner).sum()) == 8


def test_shape_mismatch_is_a_clear_error():
    with pytest.raises(ValueError, match="shape"):
        V.f1(np.zeros((4, 4, 4), bool), np.zeros((4, 4, 5), bool))
    with pytest.raises(ValueError, match="mask shape"):
        V.threshold_sweep(np.zeros((1, 4)), np.zeros((1, 4)), [0.5], mask=np.zeros((1, 3), bool))

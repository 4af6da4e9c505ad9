"""Depth and disparity metrics against hand-computed values."""

import doctest
import math

import numpy as np
import pytest

from reconbench.metrics import depth as dm


def test_doctests():
    assert doctest.testmod(dm).failed == 0


def test_known_values_on_four_pixels():
    gt = np.array([[1.0, 2.0], [4.0, np.nan]])
    pred = np.array([[1.5, 2.0], [2.0, 7.0]])  # NaN GT pixel is ignored
    # errors: 0.5, 0, -2 on g = 1, 2, 4
    assert dm.abs_rel(pred, gt) == pytest.approx((0.5 + 0 + 0.5) / 3)
    assert dm.sq_rel(pred, gt) == pytest.approx((0.25 + 0 + 1.0) / 3)
    assert dm.rmse(pred, gt) == pytest.approx(math.sqrt((0.25 + 4) / 3))
    assert dm.mae(pred, gt) == pytest.approx(2.5 / 3)
    assert dm.log10(pred, gt) == pytest.approx((math.log10(1.5) + 0 + math.log10(2)) / 3)
    assert dm.rmse_log(pred, gt) == pytest.approx(math.sqrt((math.log(1.5) ** 2 + math.log(2) ** 2) / 3))
    # ratios 1.5, 1, 2: below 1.25 only the exact pixel; below 1.5625 and 1.953 also the 1.5 one
    assert dm.delta_k(pred, gt, 1) == pytest.approx(1 / 3)
    assert dm.delta_k(pred, gt, 2) == pytest.approx(2 / 3)
    assert dm.delta_k(pred, gt, 3) == pytest.approx(2 / 3)
    assert dm.within(pred, gt, 0.6) == pytest.approx(2 / 3)


def test_holes_and_range_limits():
    gt = np.array([0.5, 1.0, 2.0, 3.0])
    pred = np.array([0.5, np.nan, 2.2, 3.0])
    assert dm.coverage(pred, gt) == pytest.approx(0.75)
    assert dm.mae(pred, gt) == pytest.approx(0.2 / 3)
    assert dm.mae(pred, gt, min_depth=1.0, max_depth=2.5) == pytest.approx(0.2)  # only g = 2 counts
    m = dm.depth_metrics(pred, gt, thresholds=(0.1, 0.3))
    assert m["within_100mm"] == pytest.approx(2 / 3) and m["within_300mm"] == pytest.approx(1.0)
    assert math.isnan(dm.abs_rel(np.full(4, np.nan), gt))


def test_valid_range_is_open_below_and_closed_above():
    """GT in (min_depth, max_depth]: a pixel exactly at min_depth is not scored, one exactly at max_depth
    is. With the default min_depth 0 a zero-depth GT pixel (the RGB-D 'no reading' value) is a hole."""
    gt = np.array([0.0, 1.0, 2.0, 2.5, 3.0])
    pred = np.array([1.0, 1.5, 2.0, 2.5, 3.5])
    np.testing.assert_array_equal(dm.valid_mask(pred, gt), [False, True, True, True, True])
    np.testing.assert_array_equal(dm.valid_mask(pred, gt, min_depth=1.0, max_depth=2.5),
                                  [False, False, True, True, False])
    assert dm.mae(pred, gt, min_depth=1.0, max_depth=2.5) == pytest.approx(0.0)   # only g = 2, 2.5 count
    assert dm.mae(pred, gt) == pytest.approx((0.5 + 0.5) / 4)
    assert dm.abs_rel(pred, gt) == pytest.approx((0.5 / 1.0 + 0.5 / 3.0) / 4)      # finite: g = 0 not scored
    assert dm.coverage(pred, gt, min_depth=1.0) == pytest.approx(1.0)               # of 3 valid GT pixels


def test_mean_over_images_skips_nan():
    assert dm.mean_over_images([{"a": 1.0}, {"a": float("nan")}, {"a": 3.0}]) == {"a": 2.0}


def test_shape_mismatch_raises():
    with pytest.raises(ValueError, match="shape"):
        dm.abs_rel(np.ones((2, 2)), np.ones((2, 3)))


def test_disparity_metrics():
    gt = np.array([10.0, 20.0, 0.0, 30.0])  # 0 = unknown
    pred = np.array([10.5, 23.0, 5.0, 28.0])
    m = dm.disparity_metrics(pred, gt, bad_thresholds=(1.0, 2.5))
    assert m["epe"] == pytest.approx((0.5 + 3 + 2) / 3)
    assert m["bad_1"] == pytest.approx(2 / 3) and m["bad_2.5"] == pytest.approx(1 / 3)

"""PSNR / SSIM against known answers and scikit-image; mIoU / mAcc against hand-counted cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from reconbench.metrics.images import psnr, ssim, ssim_torch
from reconbench.metrics.segmentation import confusion_matrix, macc, miou, scores


def _img(seed, shape=(32, 40, 3)):
    return np.random.default_rng(seed).random(shape)


def test_psnr_known_answers():
    a = np.full((8, 8, 3), 0.25)
    assert psnr(a, a + 0.1) == pytest.approx(20.0)  # MSE 0.01
    assert psnr(a, a + 0.01) == pytest.approx(40.0)
    assert psnr(a, a) == math.inf
    b = a.copy()
    b[0, 0, 0] = 1.25  # one pixel off by 1 in 192 values: MSE = 1/192
    assert psnr(a, b) == pytest.approx(10 * math.log10(192))


def test_psnr_matches_skimage():
    x, y = _img(0), _img(1)
    assert psnr(x, y) == pytest.approx(peak_signal_noise_ratio(y, x, data_range=1.0), rel=1e-12)


def test_ssim_known_answers():
    x = _img(2)
    assert ssim(x, x) == pytest.approx(1.0)
    # constant images: mu terms only; (2ab + c1) / (a^2 + b^2 + c1)
    a, b, c1 = 0.3, 0.6, 1e-4
    assert ssim(np.full((16, 16), a), np.full((16, 16), b)) == pytest.approx((2 * a * b + c1) / (a * a + b * b + c1))
    with pytest.raises(ValueError, match="smaller than the 11-px window"):
        ssim(np.zeros((8, 8)), np.zeros((8, 8)))
    with pytest.raises(ValueError, match="zero-area"):
        ssim(np.zeros((0, 8)), np.zeros((0, 8)))


@pytest.mark.parametrize("case", ["noise", "blur", "shift", "gray"])
def test_ssim_matches_skimage(case):
    x = _img(3)
    if case == "noise":
        y = np.clip(x + np.random.default_rng(4).normal(0, 0.1, x.shape), 0, 1)
    elif case == "blur":
        from scipy.ndimage import uniform_filter

        y = uniform_filter(x, size=(3, 3, 1))
    elif case == "shift":
        y = np.roll(x, 2, axis=1)
    else:
        x, y = x[..., 0], x[..., 1] * 0.5 + 0.2
    ref = structural_similarity(x, y, data_range=1.0, gaussian_weights=True, sigma=1.5,
                                use_sample_covariance=False, channel_axis=-1 if x.ndim == 3 else None)
    assert ssim(x, y) == pytest.approx(ref, abs=1e-9)


def test_ssim_torch_is_differentiable_and_batched():
    x = torch.tensor(_img(5)).permute(2, 0, 1)[None].repeat(2, 1, 1, 1)
    y = torch.tensor(_img(6)).permute(2, 0, 1)[None].repeat(2, 1, 1, 1).requires_grad_()
    s = ssim_torch(x, y)
    assert s.shape == (2,) and torch.allclose(s[0], s[1])
    (1 - s).sum().backward()
    assert torch.isfinite(y.grad).all() and float(y.grad.abs().sum()) > 0


def test_segmentation_known_answers():
    gt = np.array([[0, 0, 1, 1], [2, 2, 2, 255]])
    pred = np.array([[0, 1, 1, 1], [2, 2, 0, 0]])
    # class 0: TP 1, FN 1, FP 1 -> IoU 1/3, acc 1/2; class 1: TP 2, FP 1 -> IoU 2/3, acc 1;
    # class 2: TP 2, FN 1 -> IoU 2/3, acc 2/3; the 255 pixel is ignored
    s = scores(confusion_matrix(pred, gt, 3))
    assert s.iou == pytest.approx((1 / 3, 2 / 3, 2 / 3))
    assert s.miou == pytest.approx(5 / 9)
    assert s.macc == pytest.approx((1 / 2 + 1 + 2 / 3) / 3)
    assert s.pixel_acc == pytest.approx(5 / 7)
    assert miou(gt, gt, 3) == 1.0 and macc(gt, gt, 3) == 1.0


def test_segmentation_absent_classes_and_bad_labels():
    gt = np.zeros((2, 2), int)
    pred = np.array([[0, 0], [0, 3]])  # class 3 is not one of the K=3 classes: wrong, not a new class
    s = scores(confusion_matrix(pred, gt, 3))
    assert s.miou == pytest.approx(0.75)  # only class 0 present anywhere
    assert math.isnan(s.iou[1]) and math.isnan(s.iou[2])
    assert s.macc == pytest.approx(0.75)
    with pytest.raises(ValueError, match="outside 0..2"):
        confusion_matrix(gt, gt + 5, 3)

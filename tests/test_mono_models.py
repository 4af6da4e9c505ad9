"""Mono-depth heads, CNN baselines, losses and a short training run (known answers, tiny sizes)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from reconbench.config import ConfigError
from reconbench.families.base import count_parameters
from reconbench.families.mono_depth.data import load_digits_split
from reconbench.families.mono_depth.losses import depth_loss, l1_depth, scale_invariant_log
from reconbench.families.mono_depth.models import (EigenDepth, EigenOptions, GridDepthOptions, GridLSTMDepth,
                                                   build_addition, build_depth, build_digits)
from reconbench.families.mono_depth.sanity import train_digits
from reconbench.training import TrainConfig



# ----------------------------------------------------------------------------- losses

def test_si_log_known_values():
    g = torch.tensor([[1.0, 2.0, 4.0, 8.0]])
    # a global scale is free at lam = 1 and costs (1 - lam) c^2 otherwise (d = c everywhere)
    c = math.log(3.0)
    assert float(scale_invariant_log(torch.log(3 * g), g, lam=1.0)) == pytest.approx(0.0, abs=1e-12)
    assert float(scale_invariant_log(torch.log(3 * g), g, lam=0.5)) == pytest.approx(0.5 * c * c, rel=1e-6)
    # d = (+a, -a): mean d^2 = a^2, mean d = 0
    a = 0.3
    pred = torch.log(g[:, :2]) + torch.tensor([[a, -a]])
    assert float(scale_invariant_log(pred, g[:, :2])) == pytest.approx(a * a, rel=1e-6)


def test_losses_ignore_invalid_pixels_and_empty_images():
    gt = torch.tensor([[2.0, float("nan"), float("inf"), 0.0], [float("nan")] * 4])
    pred = torch.full((2, 4), math.log(3.0), requires_grad=True)
    l1 = l1_depth(pred, gt)
    assert float(l1.detach()) == pytest.approx(1.0, rel=1e-6)  # only the 2 m pixel counts: |3 - 2|
    si = scale_invariant_log(pred, gt)
    assert torch.isfinite(si) and float(si.detach()) == pytest.approx(0.5 * math.log(1.5) ** 2, rel=1e-5)
    (l1 + si).backward()
    assert torch.isfinite(pred.grad).all()
    empty = depth_loss("si_log", pred, torch.full((2, 4), float("nan")))
    assert float(empty.detach()) == 0.0
    with pytest.raises(ValueError, match="unknown depth loss"):
        depth_loss("l2", pred, gt)


# ----------------------------------------------------------------------------- models

def test_depth_models_shapes_parameters_and_init():
    x = torch.rand(2, 3, 48, 64)
    grid = build_depth("grid_lstm", {}, 48, 64, init_depth=3.0)
    cnn = build_depth("eigen", {}, 48, 64, init_depth=3.0)
    for m in (grid, cnn):
        y = m(x)
        assert y.shape == (2, 1, 48, 64) and torch.isfinite(y).all()
    # the CNN's last layers start at zero: it predicts exactly the initial depth
    torch.testing.assert_close(cnn(x), torch.full((2, 1, 48, 64), math.log(3.0)))
    # similar parameter counts at the default size (the comparison is at equal budget)
    assert 0.8 < count_parameters(grid) / count_parameters(cnn) < 1.25


def test_grid_depth_pixel_shuffle_puts_each_patch_in_place():
    """With the refinement at zero, pixel (y, x) gets output y%p*p + x%p of its own patch's cell."""
    torch.manual_seed(0)
    m = GridLSTMDepth(GridDepthOptions(patch=4))
    x = torch.rand(1, 3, 8, 12, requires_grad=True)
    y = m(x)
    # the last layer's four scans see every patch; the decode is per cell, so the patch's own features
    # reach its pixels: perturbing patch (1, 2) changes pixels inside it
    (g,) = torch.autograd.grad(y[0, 0, 4:8, 8:12].sum(), [x])
    assert g[0, :, 4:8, 8:12].abs().sum() > 0


@pytest.mark.parametrize("h,w,patch,msg", [(48, 62, 4, "not divisible by the patch size 4"),
                                            (8, 8, 16, "larger than the image")])
def test_depth_bad_sizes_are_named_errors(h, w, patch, msg):
    with pytest.raises(ValueError, match=msg):
        build_depth("grid_lstm", {"patch": patch}, h, w)
    model = GridLSTMDepth(GridDepthOptions(patch=patch))  # built without a size: the forward checks
    with pytest.raises(ValueError, match=msg):
        model(torch.rand(1, 3, h, w))


def test_eigen_needs_sides_divisible_by_8():
    with pytest.raises(ValueError, match="divisible by 8"):
        EigenDepth(EigenOptions(), 44, 64)


def test_misspelt_option_is_a_config_error():
    with pytest.raises(ConfigError, match="hiden"):
        build_depth("grid_lstm", {"grid": {"hiden": 3}}, 48, 64)
    with pytest.raises(ValueError, match="unknown depth model"):
        build_depth("unet", {}, 48, 64)


def test_digit_and_addition_models_shapes():
    assert build_digits("grid_lstm", {"grid": {"hidden": 4, "layers": 2}, "width": 16})(torch.rand(3, 1, 8, 8)).shape \
        == (3, 10)
    assert build_digits("lenet", {})(torch.rand(3, 1, 8, 8)).shape == (3, 10)
    tok = torch.randint(0, 13, (2, 48))
    for name in ("grid_lstm", "stacked_lstm"):
        assert build_addition(name, {"hidden": 8}, 13)(tok).shape == (2, 48, 13)


def test_short_digits_training_beats_chance_by_far(tmp_path):
    """A small Grid LSTM trained for 250 steps with the repo's loop classifies most held-out digits."""
    split = load_digits_split(seed=0)
    torch.manual_seed(0)
    model = build_digits("grid_lstm", {"grid": {"hidden": 12, "layers": 2, "directions": 2}, "width": 64})
    cfg = TrainConfig(steps=250, batch_size=32, lr=3e-3, checkpoint_every=10**6, val_every=10**6, seed=0)
    res, figs = train_digits("tiny", model, split, cfg, tmp_path)
    assert figs["acc"] > 0.8, figs
    assert (tmp_path / "model.pt").exists() and res.steps == 250


def test_frame_metrics_raw_and_median_scaled_known_answers():
    """pred = 2 g: AbsRel 1 and delta1 0 raw; exact after per-image median scaling. Unknown pixels ignored."""
    from reconbench.families.mono_depth.evaluate import frame_metrics
    from reconbench.families.mono_depth.train import median_scale

    g = np.array([[1.0, 2.0], [4.0, np.nan]], np.float32)
    m = frame_metrics(2 * np.nan_to_num(g, nan=1.0), g, 0.05, 10.0)
    assert m["abs_rel"] == pytest.approx(1.0) and m["delta1"] == 0.0
    assert m["median_scaled"]["abs_rel"] == pytest.approx(0.0, abs=1e-7) and m["median_scaled"]["delta1"] == 1.0
    np.testing.assert_allclose(median_scale(np.full((2, 2), 5.0), g)[0], [2.0, 2.0])  # the median of 1, 2, 4


def test_flip_average_is_the_geometric_mean_of_frame_and_mirror():
    from reconbench.families.mono_depth.predict import predict

    torch.manual_seed(0)
    cnn = build_depth("eigen", {}, 16, 24, init_depth=3.0)
    for p in cnn.parameters():                      # leave the zero init: a model that sees the image
        torch.nn.init.normal_(p, std=0.1)
    rgb = np.random.default_rng(0).integers(0, 256, (3, 16, 24, 3), dtype=np.uint8)
    plain, mirrored = predict(cnn, rgb), predict(cnn, rgb[:, :, ::-1])
    assert not np.allclose(plain, mirrored[:, :, ::-1])           # the model is not mirror-symmetric
    want = np.sqrt(plain * mirrored[:, :, ::-1])
    np.testing.assert_allclose(predict(cnn, rgb, flip_average=True), want, rtol=1e-5)
    # a mirror-symmetric scene gives a mirror-symmetric depth
    sym = np.concatenate([rgb[:, :, :12], rgb[:, :, :12][:, :, ::-1]], axis=2)
    d = predict(cnn, sym, flip_average=True)
    np.testing.assert_allclose(d, d[:, :, ::-1], rtol=1e-5)

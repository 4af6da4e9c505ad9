"""mono_depth's pretrained_depth model and the frozen-feature cache it trains on: the cached maps are the
encoder's, the cached batch draws the same frames and flips as the live one, and a stale cache is refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reconbench import config, pretrained
from reconbench.families.mono_depth.config import MonoDepthConfig
from reconbench.families.mono_depth.data import DepthArrays
from reconbench.families.mono_depth.models import build_depth
from reconbench.families.mono_depth.registry import ENCODER_TAPS
from reconbench.families.mono_depth.train import cached_batch, depth_batch


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(3)
    n, H, W = 6, 24, 32
    y, x = np.mgrid[0:H, 0:W]
    rgb = np.stack([(np.sin(x / 3 + k) * 100 + 120 + rng.integers(0, 30, (H, W))).clip(0, 255)[..., None]
                    .repeat(3, -1) * [1.0, 0.7, 0.4] for k in range(n)]).astype(np.uint8)
    depth = rng.uniform(0.5, 4.0, (n, H, W)).astype(np.float32)
    arrays = DepthArrays(rgb, depth, np.array(["s"] * n), np.arange(n))
    feats = pretrained.extract_features(pretrained.vgg16_features(), rgb, ENCODER_TAPS, batch_size=4)
    return arrays, feats


def test_cached_maps_are_the_encoders_of_the_frame_and_its_mirror(frames):
    arrays, feats = frames
    model = build_depth("pretrained", {"width": 4, "refine_channels": 2}, 24, 32)
    x = torch.from_numpy(arrays.rgb[[2]]).permute(0, 3, 1, 2).float() / 255
    for which, img in ((0, x), (1, x.flip(-1))):
        f3, f4 = model.encode(img)
        assert feats["relu3_3"].shape == (6, 2, 256, 6, 8) and feats["relu4_3"].shape == (6, 2, 512, 3, 4)
        np.testing.assert_allclose(feats["relu3_3"][2, which].astype(np.float32), f3[0].numpy(), rtol=2e-3, atol=2e-3)
        np.testing.assert_allclose(feats["relu4_3"][2, which].astype(np.float32), f4[0].numpy(), rtol=2e-3, atol=2e-3)


def test_cached_batch_draws_the_live_batchs_frames_and_gives_the_same_prediction(frames):
    arrays, feats = frames
    (f3, f4, rgb_c), depth_c = cached_batch(arrays, feats, np.random.default_rng(7), 5)
    rgb_l, depth_l = depth_batch(arrays, np.random.default_rng(7), 5)
    assert torch.equal(rgb_c, rgb_l) and torch.equal(depth_c, depth_l)
    torch.manual_seed(0)
    model = build_depth("pretrained", {"width": 8, "refine_channels": 2}, 24, 32)
    for p in model.parameters():          # a non-trivial head (the last convs start at zero)
        torch.nn.init.normal_(p, std=0.05)
    with torch.no_grad():
        live, cached = model(rgb_l), model.decode(f3, f4, rgb_c)
    assert live.shape == (5, 1, 24, 32)
    np.testing.assert_allclose(cached.numpy(), live.numpy(), rtol=1e-2, atol=1e-2)   # float16 maps
    assert (cached - live).abs().max() < 0.1 * live.std()


def test_frozen_encoder_is_not_trained_or_saved():
    model = build_depth("pretrained", {"context": "grid_lstm", "width": 4, "refine_channels": 2,
                                       "grid": {"hidden": 4, "layers": 1, "directions": 2}}, 24, 32)
    enc = model._encoder[0]
    assert not any(p.requires_grad for p in enc.parameters())
    assert sum(p.numel() for p in model.parameters()) < 50_000
    assert not any(k.startswith("_encoder") for k in model.state_dict())
    x = torch.rand(2, 3, 24, 32)
    model(x).mean().backward()
    assert all(p.grad is not None for p in model.parameters())


def test_stale_cache_and_missing_cache_are_refused(frames, tmp_path):
    arrays, feats = frames
    pretrained.save_feature_cache(tmp_path / "f.npz", "vgg16", feats, arrays.rgb)
    got = pretrained.load_feature_cache(tmp_path / "f.npz", "vgg16", arrays.rgb, ENCODER_TAPS)
    assert np.array_equal(got["relu4_3"], feats["relu4_3"])
    other = arrays.rgb.copy()
    other[0, 0, 0, 0] ^= 1
    with pytest.raises(pretrained.PretrainedWeightsError, match="other images.*dataset@mono_depth"):
        pretrained.load_feature_cache(tmp_path / "f.npz", "vgg16", other, ENCODER_TAPS)
    with pytest.raises(pretrained.PretrainedWeightsError, match="no frozen-feature cache"):
        pretrained.load_feature_cache(tmp_path / "none.npz", "vgg16", arrays.rgb, ENCODER_TAPS)


def test_feature_cache_needs_the_dataset_option():
    eff = config.resolve(config.load_raw(config.REPO_ROOT / "params.yaml"), "tiny")
    raw = eff["mono_depth"]
    raw["data"]["pretrained_features"] = False
    with pytest.raises(ValueError, match="pretrained_features"):
        config.from_dict(MonoDepthConfig, raw, "mono_depth")
    raw["data"]["width"] = 36
    raw["data"]["pretrained_features"] = True
    with pytest.raises(ValueError, match="divisible by 8"):
        config.from_dict(MonoDepthConfig, raw, "mono_depth")

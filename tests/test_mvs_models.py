"""MVS models, their building blocks, losses, training and benchmark (known answers, tiny sizes)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from reconbench.config import ConfigError, from_dict
from reconbench.families.mvs import losses as L
from reconbench.families.mvs import modules as M
from reconbench.families.mvs.bench import measure, measure_in_subprocess
from reconbench.families.base import build_model, load_model
from reconbench.families.mvs.predict import predict
from reconbench.families.mvs.registry import MODELS, CasMVSNetOptions, ModelRunConfig
from reconbench.families.mvs.train import depth_errors, train_run
from reconbench.training import TrainConfig



# ----------------------------------------------------------------------------- a tiny analytic MVS world
# Textured spheres on a textured ground square, ray-cast exactly in numpy (no renderer), so the
# ground-truth depth is exact; and a fronto-parallel textured plane at a known depth. Not a pipeline
# dataset (the DATA side's tabletop scenes are that): known answers for the model tests.


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """World-to-camera (4,4) for an OpenCV camera at `eye` looking at `target`."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    E = np.eye(4)
    E[:3, :3], E[:3, 3] = R, -R @ eye
    return E


def texture(p: np.ndarray, rng_seed: int) -> np.ndarray:
    """(P,3) world points -> (P,3) colours in [0,1] from a sum of random 3D sinusoids."""
    r = np.random.default_rng(rng_seed)
    freqs = r.normal(size=(12, 3)) * r.uniform(20, 120, size=(12, 1))
    phase = r.uniform(0, 2 * np.pi, size=12)
    mix = r.uniform(0, 1, size=(12, 3))
    s = np.sin(p @ freqs.T + phase)                 # (P,12)
    c = 0.5 + 0.5 * (s @ mix) / mix.sum(0)
    return np.clip(c, 0, 1)


def render(E: np.ndarray, K: np.ndarray, H: int, W: int, spheres: np.ndarray, seed: int, half: float = 0.6):
    """Ray-cast ground square |x|,|y| <= half at z=0 and spheres (S,4: cx cy cz r).
    Returns image (3,H,W) float32 and z-depth (H,W) float32 (NaN = background)."""
    v, u = np.mgrid[0:H, 0:W].astype(float)
    pix = np.stack([u.ravel(), v.ravel(), np.ones(H * W)])
    d_cam = np.linalg.inv(K) @ pix                               # z = 1 in camera frame
    R, t = E[:3, :3], E[:3, 3]
    C = -R.T @ t
    d = (R.T @ d_cam).T                                          # (P,3) world dirs with cam-z = 1
    best = np.full(H * W, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = -C[2] / d[:, 2]
    pg = C + tg[:, None] * d
    ok = (tg > 0) & (np.abs(pg[:, 0]) <= half) & (np.abs(pg[:, 1]) <= half)
    best[ok] = tg[ok]
    for cx, cy, cz, r in spheres:
        oc = C - np.array([cx, cy, cz])
        a = (d * d).sum(1)
        b = 2 * d @ oc
        c = oc @ oc - r * r
        disc = b * b - 4 * a * c
        hit = disc > 0
        ts = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
        ts = np.where(ts > 0, ts, np.inf)
        best = np.minimum(best, ts)
    hit = np.isfinite(best)
    p = C + np.where(hit, best, 0)[:, None] * d
    col = np.where(hit[:, None], texture(p, seed), 0.05)
    depth = np.where(hit, best, np.nan)                          # cam-z of d is 1, so t is z-depth
    return col.T.reshape(3, H, W).astype(np.float32), depth.reshape(H, W).astype(np.float32)


def toy_samples(n: int, V: int = 3, H: int = 32, W: int = 40, seed: int = 0) -> dict[str, np.ndarray]:
    """n MVS samples (the MVSBatchArrays fields as a dict) from random toy scenes: the reference on a
    hemisphere ring, sources 12-20 degrees away in azimuth."""
    rng = np.random.default_rng(seed)
    f = 0.5 * W / np.tan(np.radians(25))
    K = np.array([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1]])
    out = {k: [] for k in ("images", "intrinsics", "extrinsics", "depth_min", "depth_max", "depth_gt",
                           "scene", "ref_view")}
    for i in range(n):
        k = rng.integers(2, 4)
        spheres = np.column_stack([rng.uniform(-0.15, 0.15, (k, 2)), np.zeros(k), rng.uniform(0.04, 0.1, k)])
        spheres[:, 2] = spheres[:, 3] * rng.uniform(0.3, 1.0, k)
        el, az, rad = np.radians(rng.uniform(30, 55)), rng.uniform(0, 2 * np.pi), rng.uniform(0.5, 0.7)
        azs = [az] + [az + s * np.radians(rng.uniform(12, 20)) * (1 + j // 2) for j, s in
                      zip(range(V - 1), [1, -1] * V)]
        imgs, Es, dgt = [], [], None
        for j, a in enumerate(azs):
            eye = rad * np.array([np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), np.sin(el)])
            E = look_at(eye, np.zeros(3))
            img, dep = render(E, K, H, W, spheres, seed=int(seed * 1000 + i))
            imgs.append(img)
            Es.append(E)
            if j == 0:
                dgt = dep
        fin = dgt[np.isfinite(dgt)]
        out["images"].append(np.stack(imgs))
        out["intrinsics"].append(np.stack([K] * V))
        out["extrinsics"].append(np.stack(Es))
        out["depth_min"].append(fin.min() * 0.9)
        out["depth_max"].append(fin.max() * 1.1)
        out["depth_gt"].append(dgt)
        out["scene"].append(f"toy_{seed}_{i}")
        out["ref_view"].append(0)
    return {k: (np.asarray(v, np.float32) if k not in ("scene", "ref_view") else np.asarray(v))
            for k, v in out.items()}


def plane_sample(depth: float, H: int = 32, W: int = 40, V: int = 3, baseline: float = 0.1, seed: int = 0):
    """Reference at the origin looking down +z at a textured fronto-parallel plane z = depth;
    sources translated along x by +-baseline (and more). Exact images and depth."""
    f = 0.6 * W
    K = np.array([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1]])
    v, u = np.mgrid[0:H, 0:W].astype(float)
    imgs, Es = [], []
    for j in range(V):
        E = np.eye(4)
        cx = baseline * ((j + 1) // 2) * (1 if j % 2 else -1)     # camera centre x: 0, +b, -b, +2b, ...
        E[0, 3] = -cx
        X = (u - K[0, 2]) / f * depth + cx
        Y = (v - K[1, 2]) / f * depth
        p = np.stack([X.ravel(), Y.ravel(), np.full(X.size, depth)], 1)
        imgs.append(texture(p, seed).T.reshape(3, H, W))
        Es.append(E)
    return {"images": np.stack(imgs)[None].astype(np.float32),
            "intrinsics": np.stack([K] * V)[None].astype(np.float32),
            "extrinsics": np.stack(Es)[None].astype(np.float32),
            "depth_min": np.array([depth * 0.5], np.float32), "depth_max": np.array([depth * 2.0], np.float32),
            "depth_gt": np.full((1, H, W), depth, np.float32)}


LEARNED = ["mvsnet", "rmvsnet", "casmvsnet"]
SMALL = {"mvsnet": {"num_depth": 16, "feat_base": 4, "feat_out": 8, "reg_base": 4, "refine_channels": 8},
         "rmvsnet": {"num_depth": 16, "feat_base": 4, "feat_out": 8, "gru_channels": [8, 4, 2], "refine_channels": 8},
         "casmvsnet": {"num_depth": 16, "hypotheses": [8, 4, 4], "interval_ratios": [2.0, 1.0, 0.5],
                       "feat_base": 4, "reg_base": 4}}


def tensors(s: dict) -> tuple[torch.Tensor, ...]:
    return tuple(torch.as_tensor(s[k]) for k in ("images", "intrinsics", "extrinsics", "depth_min", "depth_max"))


# ----------------------------------------------------------------------------- geometry


def test_homography_warp_known_shift():
    """Pure x-translation b with equal K: a reference pixel (u, v) at depth d lands at u + f b / d in
    the source. Warping a source 'image' whose channels are its own x and y coordinates must return
    those coordinates (bilinear sampling of a linear ramp is exact)."""
    h, w, f, b = 12, 16, 20.0, 0.5
    K = torch.tensor([[f, 0, 7.5], [0, f, 5.5], [0, 0, 1]])[None]
    E_ref = torch.eye(4)[None]
    E_src = torch.eye(4)[None]
    E_src[0, 0, 3] = -b                         # source centre at x = +b: x_src = x_world - b
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    src = torch.stack([u, v])[None]             # (1,2,h,w)
    depths = torch.tensor([2.0, 4.0])
    hyp = depths[None, :, None, None].expand(1, 2, h, w)
    out = M.homography_warp(src, K, E_ref, K, E_src, hyp)   # (1,2,D,h,w)
    for di, d in enumerate(depths):
        expect_u = u - f * b / d
        inside = (expect_u >= 0) & (expect_u <= w - 1)
        assert inside.sum() > 100
        assert torch.allclose(out[0, 0, di][inside], expect_u[inside], atol=1e-4)
        assert torch.allclose(out[0, 1, di][inside], v[inside], atol=1e-4)
        far = (expect_u < -1) | (expect_u > w)               # more than a pixel outside: zero padding only
        assert far.sum() > 0 and torch.all(out[0, :, di][:, far] == 0)


def test_homography_warp_behind_camera_is_zero():
    K = torch.tensor([[10.0, 0, 3.5], [0, 10.0, 3.5], [0, 0, 1]])[None]
    E_src = torch.eye(4)[None]
    E_src[0, :3, :3] = torch.diag(torch.tensor([-1.0, 1.0, -1.0]))   # source looks the other way
    src = torch.ones(1, 1, 8, 8)
    out = M.homography_warp(src, K, torch.eye(4)[None], K, E_src, torch.full((1, 1, 8, 8), 1.0))
    assert torch.all(out == 0)


def test_variance_cost_is_minimal_at_the_true_plane():
    s = plane_sample(1.0, H=32, W=40, V=3, baseline=2 / 24)   # f = 24 px: a 2-pixel shift at depth 1
    img = torch.as_tensor(s["images"])
    hyp = M.plane_hypotheses(torch.tensor([0.5]), torch.tensor([2.0]), 31, 32, 40)   # contains 1.0 (index 10)
    cost = M.variance_cost_volume(img, torch.as_tensor(s["intrinsics"]), torch.as_tensor(s["extrinsics"]), hyp)
    c = cost.mean(dim=1)[0, :, 8:-8, 12:-12].mean(dim=(1, 2))      # interior, mean over channels
    assert int(c.argmin()) == 10
    assert float(c[10]) < 1e-6 and float(c[[5, 15]].min()) > 1e-3


def test_plane_and_range_hypotheses():
    hyp = M.plane_hypotheses(torch.tensor([1.0]), torch.tensor([2.0]), 5, 2, 3)
    assert hyp.shape == (1, 5, 2, 3)
    assert torch.allclose(hyp[0, :, 1, 2], torch.tensor([1.0, 1.25, 1.5, 1.75, 2.0]))
    center = torch.tensor([[[1.5, 1.02, 1.99]]])        # (1,1,3)
    r = M.range_hypotheses(center, torch.tensor([0.1]), 4, torch.tensor([1.0]), torch.tensor([2.0]))
    assert torch.allclose(r[0, :, 0, 0], torch.tensor([1.35, 1.45, 1.55, 1.65]))   # centred
    assert torch.allclose(r[0, :, 0, 1], torch.tensor([1.0, 1.1, 1.2, 1.3]))       # shifted up to depth_min
    assert torch.allclose(r[0, :, 0, 2], torch.tensor([1.7, 1.8, 1.9, 2.0]))       # shifted down to depth_max


def test_soft_argmin_and_probability_mass():
    hyp = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])[None, :, None, None]
    onehot = torch.tensor([0, 0, 1.0, 0, 0, 0])[None, :, None, None]
    assert float(M.soft_argmin(onehot, hyp)) == 3.0
    two = torch.tensor([0, 0.5, 0.5, 0, 0, 0])[None, :, None, None]
    assert float(M.soft_argmin(two, hyp)) == 2.5
    p = torch.tensor([0.05, 0.1, 0.5, 0.2, 0.1, 0.05])[None, :, None, None]
    # expected index 2.3 -> window indices 1..4 -> 0.1 + 0.5 + 0.2 + 0.1
    assert abs(float(M.probability_mass(p, 4)) - 0.9) < 1e-6
    # estimate at the last hypothesis: the window is shifted inside -> indices 2..5
    assert abs(float(M.probability_mass(p, 4, center=torch.tensor([[[5.0]]]))) - 0.85) < 1e-6


def test_local_expectation_recovers_sub_hypothesis_depth():
    hyp = torch.arange(10, dtype=torch.float32)[None, :, None, None].expand(1, 10, 1, 2) * 0.1 + 1.0
    prob = torch.zeros(1, 10, 1, 2)
    prob[0, 3:5, 0, 0] = torch.tensor([0.5, 0.5])       # truth halfway between 1.3 and 1.4
    prob[0, 9, 0, 1], prob[0, 8, 0, 1], prob[0, 0, 0, 1] = 0.6, 0.2, 0.2   # a far outlier, winner at the end
    center = prob.argmax(1)
    d = M.local_expectation(prob, hyp, center, radius=1)
    assert torch.allclose(d[0, 0], torch.tensor([1.35, 1.875]))   # (0.6*1.9 + 0.2*1.8) / 0.8; index 10 outside
    assert torch.allclose(M.local_expectation(prob, hyp, center, 0), torch.gather(hyp, 1, center[:, None])[:, 0])


def test_two_hot_targets_have_the_truth_as_expectation():
    hyp = (torch.arange(5.0)[None, :, None, None] * 0.1 + 1.0).expand(1, 5, 1, 3)
    gt = torch.tensor([[[1.13, 0.5, 1.4]]])            # inside, below the range, on the last hypothesis
    t = L.two_hot_targets(gt, hyp)
    assert torch.allclose(t.sum(1), torch.ones(1, 1, 3))
    assert torch.allclose(t[0, :, 0, 0], torch.tensor([0.0, 0.7, 0.3, 0.0, 0.0]))
    assert torch.allclose((t * hyp).sum(1), torch.tensor([[[1.13, 1.0, 1.4]]]))
    # cross-entropy against its own target distribution is minimal at logits = log(target)
    logits = torch.log(t.clamp(min=1e-9)).requires_grad_(True)
    F.cross_entropy(logits, t).backward()
    assert float(logits.grad.abs().max()) < 1e-6


def test_onednn_conv_equals_reference():
    torch.manual_seed(0)
    c3 = M.Conv3d(3, 5, 3, 2, 1)
    x = torch.randn(1, 3, 4, 9, 10)
    assert torch.allclose(c3(x), F.conv3d(x, c3.weight, c3.bias, 2, 1), atol=1e-5)
    c2 = M.Conv2d(3, 4, 5, 1, 2, bias=False)
    y = torch.randn(2, 3, 7, 6)
    assert torch.allclose(c2(y), F.conv2d(y, c2.weight, None, 1, 2), atol=1e-5)


def test_conv_gru_is_a_gru():
    """With zero weights the gates are 0.5 and the candidate tanh(bias): h' = 0.5 h + 0.5 tanh(b)."""
    cell = M.ConvGRUCell(2, 3)
    for conv in (cell.gates, cell.cand):
        torch.nn.init.zeros_(conv.weight)
    torch.nn.init.zeros_(cell.gates.bias)
    torch.nn.init.constant_(cell.cand.bias, 0.5)
    h = torch.full((1, 3, 4, 4), 0.2)
    out = cell(torch.randn(1, 2, 4, 4), h)
    assert torch.allclose(out, torch.full_like(h, 0.5 * 0.2 + 0.5 * np.tanh(0.5)), atol=1e-6)


# ----------------------------------------------------------------------------- models


@pytest.mark.parametrize("name", LEARNED)
def test_model_outputs_and_gradients(name):
    s = toy_samples(2, V=3, H=30, W=38, seed=3)                  # not a multiple of 4: padded inside
    model = MODELS[name].create(SMALL[name])
    out = model(*tensors(s))
    assert out["depth"].shape == out["confidence"].shape == (2, 30, 38)
    conf = out["confidence"].detach()
    assert torch.isfinite(out["depth"]).all()
    assert float(conf.min()) >= 0 and float(conf.max()) <= 1
    loss, metrics = L.loss_for(name, model.opt)(out, {k: torch.as_tensor(s[k]) for k in
                                                     ("depth_gt", "depth_min", "depth_max")})
    loss.backward()
    assert torch.isfinite(loss) and metrics["valid_share"] > 0.5
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert sum(g is not None and bool(g.abs().sum() > 0) for g in grads) > 0.8 * len(grads)


@pytest.mark.parametrize("name", LEARNED)
def test_prediction_does_not_depend_on_batch(name):
    s = toy_samples(3, V=3, H=32, W=40, seed=4)
    model = build_model(ModelRunConfig(model=name, options=SMALL[name]), None)
    d1, c1 = predict(model, s, batch_size=1)
    d3, c3 = predict(model, s, batch_size=3)
    assert np.allclose(d1, d3, atol=1e-4) and np.allclose(c1, c3, atol=1e-4)


def test_cascade_depth_stays_in_range_and_narrows():
    s = toy_samples(1, V=3, H=32, W=40, seed=5)
    model = MODELS["casmvsnet"].create(SMALL["casmvsnet"])
    with torch.no_grad():
        out = model(*tensors(s))
    lo, hi = float(s["depth_min"][0]), float(s["depth_max"][0])
    for k in ("depth_stage1", "depth_stage2", "depth_stage3"):
        assert float(out[k].min()) >= lo - 1e-5 and float(out[k].max()) <= hi + 1e-5
    # stage 3 can move at most half its window (+ half an interval) from the upsampled stage-2 depth
    interval = (hi - lo) / 16
    assert float((out["depth_stage3"] - out["depth_stage2"]).abs().max()) <= 4 * 0.5 * interval + 1e-4


def test_mvsnet_refinement_starts_as_identity():
    s = toy_samples(1, V=3, H=32, W=40, seed=6)
    out = MODELS["mvsnet"].create(SMALL["mvsnet"])(*tensors(s))
    assert torch.allclose(out["depth"], out["depth_init"])


# ----------------------------------------------------------------------------- config and bad input


def test_run_config_errors():
    with pytest.raises(ConfigError, match="valid keys"):
        from_dict(ModelRunConfig, {"model": "mvsnet", "options": {"num_dpeth": 32}}, "mvs.models.a")
    with pytest.raises(ConfigError, match="not registered"):
        from_dict(ModelRunConfig, {"model": "colmap"}, "mvs.models.b")
    run = from_dict(ModelRunConfig, {"model": "rmvsnet", "train": {"steps": 3}, "options": {"num_depth": 32}}, "x")
    assert run.learned and run.train.steps == 3 and not MODELS["plane_sweep"].learned
    with pytest.raises(ConfigError, match="'nearest' or 'two_hot'"):
        from_dict(ModelRunConfig, {"model": "rmvsnet", "options": {"label": "soft"}}, "mvs.models.c")


def test_cascade_hypotheses_must_divide():
    with pytest.raises(ValueError, match="hypotheses\\[0\\] = num_depth / interval_ratios\\[0\\]"):
        CasMVSNetOptions(num_depth=50, hypotheses=[16, 8, 4], interval_ratios=[3.0, 1.5, 0.75])
    with pytest.raises(ConfigError, match="stage 1 must cover"):
        from_dict(ModelRunConfig, {"model": "casmvsnet", "options": {"num_depth": 48, "hypotheses": [12, 8, 4]}}, "c")


def _bad(kind: str) -> dict:
    s = toy_samples(2, V=3, H=32, W=40, seed=7)
    if kind == "range":
        s["depth_min"][1], s["depth_max"][1] = 1.0, 0.5
    elif kind == "focal":
        s["intrinsics"][1, 2, 0, 0] = 0.0
    elif kind == "black":
        s["images"][1, 1] = 0.0
    elif kind == "overlap":
        E = s["extrinsics"][1, 2]                 # turn source 2 around on the spot: it looks away from the table
        C = -E[:3, :3].T @ E[:3, 3]
        E[:3, :3] = np.diag([-1.0, 1.0, -1.0]) @ E[:3, :3]
        E[:3, 3] = -E[:3, :3] @ C
    return s


@pytest.mark.parametrize("kind,match", [("range", "empty, inverted"), ("focal", "non-positive focal"),
                                        ("black", "all-black"), ("overlap", "does not overlap")])
def test_bad_samples_raise_naming_the_sample(kind, match):
    s = _bad(kind)
    model = MODELS["mvsnet"].create(SMALL["mvsnet"])
    with pytest.raises(M.MVSInputError, match=f"toy_7_1/view0.*{match}|{match}") as e:
        predict(model, s)
    assert "toy_7_1/view0" in str(e.value)


def test_bad_samples_skipped_and_logged(caplog):
    s = _bad("range")
    with caplog.at_level(logging.WARNING):
        depth, conf = predict(MODELS["mvsnet"].create(SMALL["mvsnet"]), s, on_bad="skip")
    assert "toy_7_1/view0" in caplog.text
    assert np.isfinite(depth[0]).all() and np.isnan(depth[1]).all() and (conf[1] == 0).all()


# ----------------------------------------------------------------------------- losses


def test_masked_l1_and_labels():
    pred = torch.tensor([[[1.0, 2.0], [3.0, 4.0]]])
    gt = torch.tensor([[[1.5, float("nan")], [3.0, 9.0]]])
    mask = L.valid_mask(gt, torch.tensor([1.0]), torch.tensor([5.0]))
    assert mask.tolist() == [[[True, False], [True, False]]]
    assert float(L.masked_l1(pred, gt, mask)) == 0.25
    assert float(L.masked_l1(pred, gt, torch.zeros_like(mask))) == 0.0   # no valid pixel: 0, not NaN
    hyp = torch.tensor([1.0, 2.0, 3.0])[None, :, None, None].expand(1, 3, 1, 3)
    labels, valid = L.hypothesis_labels(torch.tensor([[[1.4, 2.6, 3.6]]]), hyp)
    assert labels.tolist() == [[[0, 2, 2]]] and valid.tolist() == [[[True, True, False]]]


def test_losses_vanish_at_the_truth():
    gt = torch.full((1, 8, 8), 1.5)
    batch = {"depth_gt": gt, "depth_min": torch.tensor([1.0]), "depth_max": torch.tensor([2.0])}
    mv = {"depth_init": gt.clone(), "depth": gt.clone()}
    assert float(L.mvsnet_loss(mv, batch)[0]) == 0.0
    cas = {f"depth_stage{s}": gt.clone() for s in (1, 2, 3)} | {"depth": gt.clone()}
    assert float(L.casmvsnet_loss(cas, batch)[0]) == 0.0
    hyp = M.plane_hypotheses(torch.tensor([1.0]), torch.tensor([2.0]), 5, 2, 2)   # 1.5 is index 2
    logits = torch.full((1, 5, 2, 2), -30.0)
    logits[:, 2] = 30.0
    r = {"logits": logits, "hypotheses": hyp, "depth_init": gt.clone(), "depth": gt.clone()}
    loss, m = L.rmvsnet_loss(r, batch)
    assert float(loss) < 1e-6 and m["label_acc"] == 1.0


def test_depth_errors_known_values():
    gt = np.array([[[1.0, 2.0], [np.nan, 4.0]]], np.float32)
    pred = np.array([[[1.5, 2.0], [3.0, 3.0]]], np.float32)
    e = depth_errors(pred, gt, np.array([0.5]), np.array([3.0]))   # 4.0 is outside the range
    assert e["mae"] == pytest.approx(0.25) and e["abs_rel"] == pytest.approx(0.25)


# ----------------------------------------------------------------------------- training


def test_training_learns_toy_scenes_and_resumes(tmp_path):
    """MVSNet trained briefly on toy scenes beats predicting the middle of the depth range on
    unseen toy scenes by a clear margin; the run writes model.pt, train.json and loads back."""
    tr = toy_samples(12, V=3, H=32, W=40, seed=10)
    va = toy_samples(3, V=3, H=32, W=40, seed=11)
    run = ModelRunConfig(model="mvsnet", options=SMALL["mvsnet"],
                         train=TrainConfig(steps=60, batch_size=2, lr=2e-3, val_every=30, log_every=10,
                                           checkpoint_every=30))
    out = tmp_path / "mvsnet"
    summary = train_run("mvsnet", run, tr, va, out, progress=False)
    assert (out / "model.pt").is_file() and (out / "last.pt").is_file()
    saved = json.loads((out / "train.json").read_text())
    assert saved["model"] == "mvsnet" and saved["steps"] == 60 and saved["parameters"] > 0
    mid = ((va["depth_min"] + va["depth_max"]) / 2)[:, None, None] * np.ones_like(va["depth_gt"])
    trivial = depth_errors(mid, va["depth_gt"], va["depth_min"], va["depth_max"])["mae"]
    model = load_model(out, run)
    depth, _ = predict(model, va)
    learned = depth_errors(depth, va["depth_gt"], va["depth_min"], va["depth_max"])["mae"]
    assert learned < 0.6 * trivial, (learned, trivial)
    assert summary["final_val"]["mae"] == pytest.approx(learned, rel=1e-4)
    # a finished run resumes from its last checkpoint and trains no further steps
    again = train_run("mvsnet", run, tr, va, out, progress=False)
    assert again["resumed_from"] == 60


# ----------------------------------------------------------------------------- benchmark


def test_bench_measure_in_process_and_subprocess():
    r = measure("mvsnet", SMALL["mvsnet"], 32, 40, 3, runs=2, warmup=0)
    # the figures' definitions: the median of the timed runs; the forward pass's share of the peak RSS
    assert r["runs"] == 2 and len(r["sec_all"]) == 2 and r["threads"] == 1
    assert r["sec_per_view"] == pytest.approx(sum(r["sec_all"]) / 2) and min(r["sec_all"]) > 0
    assert r["peak_mem_mb"] > 50 and r["forward_mem_mb"] <= r["peak_mem_mb"] - 50   # Python + torch alone > 50 MB
    sub = measure_in_subprocess("casmvsnet", SMALL["casmvsnet"], 32, 40, 3, runs=1)
    assert sub["model"] == "casmvsnet" and sub["height"] == 32 and sub["peak_mem_mb"] > 50
    assert sub["forward_mem_mb"] <= sub["peak_mem_mb"] - 50
    with pytest.raises(RuntimeError, match="failed"):
        measure_in_subprocess("mvsnet", {"num_depth": 1}, 32, 40, 3, runs=1)


@pytest.mark.parametrize("profile", ["default", "tiny", "large"])
def test_repo_params_parse(profile):
    """params.yaml: every learned mvs run of every profile is a valid ModelRunConfig (no misspelt key)."""
    from reconbench.config import REPO_ROOT, load_raw, resolve

    models = resolve(load_raw(REPO_ROOT / "params.yaml"), profile)["mvs"]["models"]
    runs = {k: from_dict(ModelRunConfig, v, f"mvs.models.{k}") for k, v in models.items() if k != "plane_sweep"}
    assert set(runs) == {"mvsnet", "rmvsnet", "rmvsnet_paper", "casmvsnet"} and all(r.learned for r in runs.values())
    # the paper-faithful R-MVSNet: the published options, the variant's budget
    paper, variant = runs["rmvsnet_paper"], runs["rmvsnet"]
    assert paper.model == "rmvsnet" and paper.train.steps == variant.train.steps
    o = paper.options
    assert (o.features, o.pre_conv, o.negate_cost, o.refine, o.label, o.subhypothesis_window) == (
        "unet", True, True, "variational", "nearest", 0)


def test_cascade_confidence_is_informative():
    """A 4-hypothesis final stage must not make the confidence 1 everywhere (it is a product of
    per-stage probability masses over at most half of each stage's hypotheses)."""
    s = toy_samples(1, V=3, H=32, W=40, seed=8)
    with torch.no_grad():
        conf = MODELS["casmvsnet"].create(SMALL["casmvsnet"])(*tensors(s))["confidence"]
    assert float(conf.max()) < 0.999 and float(conf.min()) >= 0


def test_training_skips_bad_samples(caplog):
    from reconbench.families.mvs.train import usable_samples

    s = _bad("black")
    with caplog.at_level(logging.WARNING):
        assert usable_samples(s).tolist() == [0]
    assert "toy_7_1/view0" in caplog.text and "all-black" in caplog.text


def test_device_param():
    with pytest.raises(ConfigError, match="device must be one of"):
        from_dict(ModelRunConfig, {"model": "mvsnet", "device": "gpu"}, "mvs.models.d")
    from reconbench.training import resolve_device

    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            resolve_device("cuda")

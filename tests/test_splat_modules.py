"""Splat family pieces: ViT size, LoRA, modes, camera tokens, cross-view windows, heads, rays, losses."""

from __future__ import annotations

import copy
import math

import pytest
import torch

from reconbench.families.base import count_parameters
from reconbench.families.splat import losses as L
from reconbench.families.splat.nets.backbone import (Block, CrossViewConfig, LoRALinear, MultiViewBackbone, ViT, ViTConfig,
                                                camera_embedding, merge_lora, set_mode, windows)
from reconbench.families.splat.nets.heads import HeadConfig, Heads, gaussians_from_maps
from reconbench.families.splat.nets.rays import camera_rays, pose_from_rays, project

SMALL = ViTConfig(dim=32, depth=4, heads=2)


def _look_at(eye, target=(0.0, 0.0, 0.0)):
    eye, target = torch.tensor(eye, dtype=torch.float64), torch.tensor(target, dtype=torch.float64)
    z = torch.nn.functional.normalize(target - eye, dim=0)
    x = torch.nn.functional.normalize(torch.linalg.cross(z, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)), dim=0)
    R = torch.stack([x, torch.linalg.cross(z, x), z])
    M = torch.eye(4, dtype=torch.float64)
    M[:3, :3], M[:3, 3] = R, -R @ eye
    return M


def test_default_teacher_is_small():
    vit = ViT()
    assert vit.cfg.patch == 8 and vit.cfg.image_size == 64
    assert 0.5e6 < count_parameters(vit) <= 5e6
    taps = vit(torch.rand(2, 3, 64, 64))
    assert len(taps) == 4 and all(t.shape == (2, 64, 128) for t in taps)


def test_lora_starts_at_base_and_merges():
    torch.manual_seed(0)
    base = torch.nn.Linear(16, 24)
    x = torch.randn(5, 16)
    lora = LoRALinear(copy.deepcopy(base), rank=4)
    assert torch.allclose(lora(x), base(x))  # B = 0: no change at the start
    assert [n for n, p in lora.named_parameters() if p.requires_grad] == ["A", "B"]
    with torch.no_grad():
        lora.B.normal_()
    assert not torch.allclose(lora(x), base(x))
    assert torch.allclose(lora.merged()(x), lora(x), atol=1e-5)
    with pytest.raises(ValueError, match="rank"):
        LoRALinear(base, 0)


def test_merge_lora_of_a_trained_adapter():
    """merge_lora on a backbone whose B is not 0 (as after training; at B = 0 merging is the identity):
    every qkv / proj becomes a plain Linear with weight W + (alpha / r) B A and the base bias, and the
    merged backbone computes what the adapted one does, not what the base does."""
    torch.manual_seed(0)
    base = ViT(SMALL)
    vit = set_mode(copy.deepcopy(base), "lora", rank=2)
    with torch.no_grad():
        for blk in vit.blocks:
            for layer in (blk.attn.qkv, blk.attn.proj):
                layer.B.normal_(std=0.2)
    expect = {(i, n): (getattr(b.attn, n).base.weight + getattr(b.attn, n).scale * getattr(b.attn, n).B
                       @ getattr(b.attn, n).A).detach().clone() for i, b in enumerate(vit.blocks) for n in ("qkv", "proj")}
    img = torch.rand(2, 3, 64, 64)
    adapted, original = vit(img), base(img)
    merged = merge_lora(copy.deepcopy(vit))
    for (i, n), w in expect.items():
        layer = getattr(merged.blocks[i].attn, n)
        assert type(layer) is torch.nn.Linear, (i, n, type(layer))
        torch.testing.assert_close(layer.weight, w)
        torch.testing.assert_close(layer.bias, getattr(base.blocks[i].attn, n).bias)
    out = merged(img)
    for a, b, c in zip(out, adapted, original):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
        assert (a - c).abs().max() > 1e-2          # the adapter changed the features: merging kept it


@pytest.mark.parametrize("mode", ["frozen", "full", "lora"])
def test_modes_trainable_share(mode):
    vit = set_mode(ViT(SMALL), mode, rank=2)
    total, trainable = count_parameters(vit), count_parameters(vit, trainable_only=True)
    if mode == "frozen":
        assert trainable == 0
    elif mode == "full":
        assert trainable == total
    else:
        per_block = 2 * (32 + 96) + 2 * (32 + 32)  # rank 2: A [2, in] + B [out, 2] for qkv and proj
        assert trainable == 4 * per_block
        merged = merge_lora(copy.deepcopy(vit))
        img = torch.rand(1, 3, 64, 64)
        assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(merged(img), vit(img)))
    with pytest.raises(ValueError, match="valid: frozen, full, lora"):
        set_mode(ViT(SMALL), "partial")


def test_windows_partition_and_shift():
    assert [w.tolist() for w in windows(4, 4, 0)] == [[0, 1, 2, 3]]
    assert [w.tolist() for w in windows(4, 4, 2)] == [[2, 3, 0, 1]]
    assert [w.tolist() for w in windows(5, 2, 1)] == [[1, 2], [3, 4], [0]]
    mv = MultiViewBackbone(ViT(ViTConfig(dim=32, depth=8, heads=2)), CrossViewConfig(window=4, intra_layers=2))
    kinds = mv.layer_kinds()
    assert [k for k, _ in kinds] == ["intra", "intra", "intra", "cross", "intra", "cross", "intra", "cross"]
    assert [s for k, s in kinds if k == "cross"] == [0, 2, 0]  # shift floor(W/2) in alternate cross layers


def _frames(V=3, Fn=5, C=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(1, V, Fn, C, generator=g), torch.randn(1, 1, C, generator=g), torch.randn(1, 1, 2, C, generator=g))


@pytest.mark.parametrize("window,shift", [(3, 0), (3, 1), (5, 2)])
def test_cross_view_equals_global_attention_when_window_covers_all_views(window, shift):
    torch.manual_seed(1)
    mv = MultiViewBackbone(ViT(SMALL), CrossViewConfig(window=window, n_local=2))
    blk: Block = mv.vit.blocks[0]
    frames, glob, local = _frames()
    parts = windows(3, window, shift)
    assert len(parts) == 1
    out_f, out_g, out_l = mv.cross(blk, frames, glob, local, parts)
    # global attention: every token of every view, plus the memory tokens, in one sequence
    ref = blk(torch.cat([frames.reshape(1, -1, 32), glob, local[:, 0]], 1))
    assert torch.allclose(out_f.reshape(1, -1, 32), ref[:, :15], atol=1e-5)
    assert torch.allclose(out_g, ref[:, 15:16], atol=1e-5)
    assert torch.allclose(out_l[:, 0], ref[:, 16:], atol=1e-5)


def test_cross_view_windows_are_local():
    torch.manual_seed(2)
    mv = MultiViewBackbone(ViT(SMALL), CrossViewConfig(window=2))
    blk = mv.vit.blocks[0]
    frames, glob, local = _frames(V=4)
    local = local.expand(1, 2, 2, 32)
    parts = windows(4, 2, 0)  # {0, 1}, {2, 3}
    a = mv.cross(blk, frames, glob, local, parts)[0]
    frames2 = frames.clone()
    frames2[:, 0] += torch.randn(frames2[:, 0].shape, generator=torch.Generator().manual_seed(5))
    b = mv.cross(blk, frames2, glob, local, parts)[0]
    assert not torch.allclose(a[:, 1], b[:, 1])  # same window: sees the change
    assert torch.allclose(a[:, 2:], b[:, 2:])  # other window: does not (in this layer)


def test_multiview_backbone_runs_and_mixes_views():
    torch.manual_seed(3)
    mv = MultiViewBackbone(ViT(SMALL), CrossViewConfig(window=2, intra_layers=1))
    imgs = torch.rand(1, 3, 3, 64, 64)
    cams = torch.randn(1, 3, 9)
    outs = mv(imgs, cams)
    assert len(outs) == 4 and outs[-1].shape == (1, 3, 64, 32)
    imgs2 = imgs.clone()
    imgs2[:, 2] = torch.rand(3, 64, 64)
    assert not torch.allclose(mv(imgs2, cams)[-1][:, 0], outs[-1][:, 0])  # view 0 sees view 2 (via memory)


def test_camera_embedding_known_answers():
    ang = math.pi / 2
    Rz = torch.tensor([[math.cos(ang), -math.sin(ang), 0], [math.sin(ang), math.cos(ang), 0], [0, 0, 1.0]])
    v0, v1 = torch.eye(4), torch.eye(4)
    v1[:3, :3] = Rz.T  # camera 1 rotated by +90 deg about z relative to camera 0
    v1[:3, 3] = torch.tensor([0.0, 0.0, 1.0])
    K = torch.tensor([[32.0, 0, 32], [0, 32.0, 32], [0, 0, 1]])
    e = camera_embedding(torch.stack([v0, v1])[None], K.expand(1, 2, 3, 3), 64, 64)[0]
    assert torch.allclose(e[0], torch.tensor([0, 0, 0, 1.0, 0, 0, 0, math.pi / 2, math.pi / 2]), atol=1e-6)
    assert torch.allclose(e[1, 3:7].abs(), torch.tensor([math.cos(ang / 2), 0, 0, math.sin(ang / 2)]), atol=1e-6)
    assert torch.allclose(e[1, :3], -(Rz @ torch.tensor([0, 0, 1.0])), atol=1e-6)  # centre of camera 1 in camera 0


def test_rays_pose_recovery_and_projection():
    vm = _look_at((0.5, -0.8, 0.6))
    K = torch.tensor([[40.0, 0, 24], [0, 42.0, 20], [0, 0, 1]], dtype=torch.float64)
    o, d = camera_rays(vm[None], K[None], 40, 48)
    assert torch.allclose((vm[:3, :3] @ d[0].reshape(3, -1))[2], torch.ones(40 * 48, dtype=torch.float64))  # unit z
    rec = pose_from_rays(o[0], d[0] * 3.7, K)  # direction length does not matter
    assert torch.allclose(rec, vm, atol=1e-9)
    pts = (o + 2.5 * d)[0].permute(1, 2, 0)
    uv, z = project(pts, vm, K)
    assert torch.allclose(z, torch.full_like(z, 2.5))
    assert torch.allclose(uv[3, 7], torch.tensor([7.5, 3.5], dtype=torch.float64))


def test_heads_shapes_ranges_and_gaussian_centres():
    torch.manual_seed(4)
    cfg = HeadConfig(width=16, sem_dim=4, ins_dim=3, reg_dim=6)
    heads = Heads(32, cfg, num_classes=5)
    taps = [torch.randn(2, 64, 32) for _ in range(4)]
    out = heads(taps, torch.rand(2, 3, 64, 64))
    assert out["depth"].shape == (2, 1, 64, 64) and out["f_reg"].shape == (2, 6, 64, 64)
    assert (out["depth"] > cfg.depth_min).all() and (out["conf"] > 1).all()
    assert torch.allclose(out["quat"].norm(dim=1), torch.ones(2, 64, 64), atol=1e-5)
    assert ((out["opacity"] > 0) & (out["opacity"] < 1)).all()
    vms = torch.stack([_look_at((0.5, -0.8, 0.6)), _look_at((-0.7, -0.5, 0.5))]).float()
    K = torch.tensor([[40.0, 0, 32], [0, 40.0, 32], [0, 0, 1]]).expand(2, 3, 3)
    o, d = camera_rays(vms, K, 64, 64)
    g = gaussians_from_maps({k: v.detach() for k, v in out.items()}, o, d, stride=2)
    assert g["means"].shape == (2 * 32 * 32, 3) and g["f_sem"].shape == (2 * 32 * 32, 4)
    uv, z = project(g["means"][: 32 * 32].reshape(32, 32, 3), vms[0], K[0])  # back onto view 0's pixels
    assert torch.allclose(z, out["depth"][0, 0, ::2, ::2], atol=1e-4)
    assert torch.allclose(uv[1, 2], torch.tensor([4.5, 2.5]), atol=1e-3)


def test_loss_known_answers():
    img = torch.rand(1, 3, 16, 16)
    assert float(L.photometric(img, img)) == pytest.approx(0.0, abs=1e-6)
    assert float(L.photometric(img, img + 0.1, dssim_weight=0)) == pytest.approx(0.1, abs=1e-6)
    # depth: for a fixed error e the term M e - a log M is smallest at M = a / e
    gt = torch.full((1, 1, 4, 4), 2.0)
    valid = torch.ones(1, 1, 4, 4, dtype=torch.bool)
    conf = torch.full((1, 1, 4, 4), 2.0, requires_grad=True)
    loss = L.depth_confidence(gt + 0.1, conf, gt, valid, alpha=0.2)
    loss.backward()
    assert float(conf.grad.abs().max()) < 1e-6
    assert float(loss.detach()) == pytest.approx(2.0 * 0.1 - 0.2 * math.log(2.0), abs=1e-6)
    logits = torch.zeros(1, 5, 4, 4)
    assert float(L.semantic(logits, torch.zeros(1, 4, 4))) == pytest.approx(math.log(5))
    # instance: two instances with opposite features -> 0; a random field -> clearly more
    ins = torch.zeros(1, 8, 8, dtype=torch.long)
    ins[:, :, 4:] = 1
    f = torch.zeros(1, 2, 8, 8)
    f[:, 0] = torch.where(ins[0] == 1, 1.0, -1.0)
    g = torch.Generator().manual_seed(0)
    assert float(L.instance_contrastive(f, ins, generator=g)) == pytest.approx(0.0, abs=1e-6)
    assert float(L.instance_contrastive(torch.randn(1, 2, 8, 8, generator=g), ins, generator=g)) > 0.3
    t = torch.randn(2, 6, 5, 5)
    assert float(L.feature_regularisation(t, 3 * t)) == pytest.approx(0.0, abs=1e-6)
    assert float(L.feature_regularisation(t, -t)) == pytest.approx(2.0, abs=1e-6)


def test_ray_loss_zero_at_truth():
    vm = _look_at((0.5, -0.8, 0.6)).float()
    K = torch.tensor([[40.0, 0, 12], [0, 40.0, 10], [0, 0, 1]])
    o, d = camera_rays(vm[None], K[None], 20, 24)
    depth = torch.full((1, 1, 20, 24), 1.3)
    valid = torch.ones_like(depth, dtype=torch.bool)
    assert float(L.ray_loss(o, d, depth, o, d, depth, valid)) == pytest.approx(0.0, abs=1e-6)
    assert float(L.ray_loss(o + 0.1, d, depth, o, d, depth, valid)) == pytest.approx(0.1 + 0.1, abs=1e-5)  # origin term + point term


def test_cross_view_alignment_zero_for_consistent_features():
    """Two views of the plane z = 0; a feature that is a function of the 3D point aligns, shuffled does not."""
    vms = torch.stack([_look_at((0.3, -0.9, 0.8)), _look_at((-0.4, -0.8, 0.9))]).float()
    K = torch.tensor([[40.0, 0, 24], [0, 40.0, 20], [0, 0, 1]]).expand(2, 3, 3)
    o, d = camera_rays(vms, K, 40, 48)
    t = -o[:, 2:3] / d[:, 2:3]  # ray parameter (= z-depth) where the ray meets z = 0
    pts = o + t * d
    feats = torch.cat([torch.sin(2 * pts[:, :1]), torch.cos(2 * pts[:, 1:2])], 1)
    conf = torch.ones(2, 1, 40, 48)
    good = L.cross_view_alignment(pts, conf, feats, vms, K)
    bad = L.cross_view_alignment(pts, conf, feats.flip(-1), vms, K)
    assert float(good) < 2e-3 and float(bad) > 50 * float(good)

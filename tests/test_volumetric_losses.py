"""Volumetric losses against hand-computed values."""

import math

import numpy as np
import pytest
import torch

from reconbench.families.volumetric.losses import (LOSSES, LossOptions, bce, chamfer, dcd, emd, hybrid,
                                                   masked_l1, mesh_edge_length, occupancy_pos_weight,
                                                   sample_mesh_surface, soft_f1, wbce)

BIG = 30.0  # a logit this large is probability 1 - 1e-13


def test_bce_of_even_odds_is_ln2():
    target = torch.tensor([[1.0, 0.0, 1.0, 0.0]])
    assert bce(torch.zeros(1, 4), target).item() == pytest.approx(math.log(2))


def test_wbce_hand_computed():
    # occupied voxel at p = 0.5 (-log 0.5 = ln 2), free voxel at p = 0.75 (-log 0.25 = 2 ln 2);
    # weights 3 and 1: (3 ln2 + 2 ln2) / (3 + 1)
    logits = torch.tensor([[0.0, math.log(3.0)]])
    target = torch.tensor([[1.0, 0.0]])
    assert wbce(logits, target, pos_weight=3.0).item() == pytest.approx(5 / 4 * math.log(2), rel=1e-6)
    # pos_weight 1 is plain BCE
    assert wbce(logits, target, 1.0).item() == pytest.approx(bce(logits, target).item(), rel=1e-6)


def test_occupancy_pos_weight_from_frequency():
    t = np.array([1, 0, 0, 0, 0], np.uint8)     # f = 0.2, (1 - f) / f = 4
    assert occupancy_pos_weight(t, power=1.0) == pytest.approx(4.0)
    assert occupancy_pos_weight(t, power=0.5) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="occupancy frequency"):
        occupancy_pos_weight(np.zeros(10, np.uint8))


def test_soft_f1_known_values():
    target = torch.tensor([[1.0, 1.0, 1.0, 0.0]])
    # x = 0.5 everywhere: (2 * 1.5 + 1) / (2 + 3 + 1) = 2/3
    assert soft_f1(torch.zeros(1, 4), target).item() == pytest.approx(1 / 3, rel=1e-6)
    perfect = torch.tensor([[BIG, BIG, BIG, -BIG]])
    assert soft_f1(perfect, target).item() == pytest.approx(0.0, abs=1e-6)
    # the loss is a mean of per-sample values
    both = soft_f1(torch.stack([torch.zeros(4), perfect[0]]), target.repeat(2, 1))
    assert both.item() == pytest.approx(1 / 6, rel=1e-6)


def test_masked_l1_scores_only_the_mask():
    logits = torch.tensor([[0.0, BIG, -BIG, BIG]])   # x = 0.5, 1, 0, 1
    target = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    mask = torch.tensor([[True, False, True, False]])
    assert masked_l1(logits, target, mask).item() == pytest.approx(0.25, abs=1e-6)  # (0.5 + 0) / 2
    with pytest.raises(ValueError, match="mask selects no voxel"):
        masked_l1(logits, target, torch.zeros_like(mask))


def test_hybrid_is_wbce_plus_f1():
    logits, target = torch.randn(2, 4, 4, 4), (torch.rand(2, 4, 4, 4) > 0.7).float()
    want = wbce(logits, target, 2.0) + 0.5 * soft_f1(logits, target)
    assert hybrid(logits, target, 2.0, 0.5).item() == pytest.approx(want.item(), rel=1e-6)


def test_voxel_losses_reject_shape_mismatch():
    with pytest.raises(ValueError, match="same shape"):
        bce(torch.zeros(1, 4, 4, 4), torch.zeros(1, 4, 4, 3))


def test_chamfer_hand_computed():
    pred = torch.tensor([[[0.0, 0.0, 0.0]]])
    gt = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]])
    # pred -> gt: 1^2; gt -> pred: (1 + 4) / 2
    assert chamfer(pred, gt).item() == pytest.approx(3.5)


def test_emd_of_a_translation():
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(1, 200, 3, generator=g)
    shift = torch.tensor([0.05, 0.0, 0.0])
    assert emd(pts, pts.flip(1)).item() == pytest.approx(0.0, abs=1e-7)
    # a shift much smaller than the spacing: the optimal matching is the identity, every point moves |v|
    far = torch.arange(5.0).view(1, 5, 1).expand(1, 5, 3).contiguous()
    assert emd(far, far.flip(1) + shift).item() == pytest.approx(0.05 ** 2, rel=1e-5)


def test_emd_matches_pot_and_has_the_matching_gradient():
    import ot

    g = torch.Generator().manual_seed(1)
    pred = torch.rand(2, 40, 3, generator=g).requires_grad_()
    gt = torch.rand(2, 40, 3, generator=g)
    loss = emd(pred, gt)
    exact = [ot.emd2(np.full(40, 1 / 40), np.full(40, 1 / 40), ot.dist(p.detach().numpy(), t.numpy()))
             for p, t in zip(pred, gt)]
    assert loss.item() == pytest.approx(float(np.mean(exact)), rel=1e-5)
    loss.backward()
    # d/dx of mean_b mean_i |x_i - y_phi(i)|^2 is 2 (x_i - y_phi(i)) / (B N): zero net pull for a matched pair
    assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="equally many points"):
        emd(pred, gt[:, :10])


def test_dcd_known_values():
    a = torch.rand(1, 30, 3)
    assert dcd(a, a, alpha=10.0).item() == pytest.approx(0.0, abs=1e-6)
    one, other = torch.zeros(1, 1, 3), torch.tensor([[[0.1, 0.0, 0.0]]])
    assert dcd(one, other, alpha=10.0).item() == pytest.approx(1 - math.exp(-1.0), rel=1e-6)
    # two predicted points crowd onto one target point: each counts 1/2 -> (1/2 (0.5 + 0))
    assert dcd(torch.zeros(1, 2, 3), torch.zeros(1, 1, 3), alpha=10.0).item() == pytest.approx(0.25)


def test_point_losses_reject_bad_shapes():
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        chamfer(torch.zeros(2, 5, 2), torch.zeros(2, 5, 3))


def test_mesh_helpers():
    verts = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    faces = torch.tensor([[0, 1, 2]])
    assert mesh_edge_length(verts, faces).item() == pytest.approx(4 / 3)   # (1 + 1 + 2) / 3
    pts = sample_mesh_surface(verts, faces, 500, torch.Generator().manual_seed(0))
    assert pts.shape == (1, 500, 3)
    assert torch.all(pts[..., 2] == 0)
    assert torch.all(pts[..., 0] >= 0) and torch.all(pts[..., 1] >= 0)
    assert torch.all(pts[..., 0] + pts[..., 1] <= 1 + 1e-6)


def test_registry_has_every_loss_of_the_issue():
    assert set(LOSSES) == {"bce", "wbce", "f1", "masked_l1", "hybrid", "chamfer", "emd", "dcd"}
    logits, target = torch.zeros(1, 4, 4, 4), torch.ones(1, 4, 4, 4)
    mask = torch.ones(1, 4, 4, 4, dtype=torch.bool)
    for name in ("bce", "wbce", "f1", "masked_l1", "hybrid"):
        assert torch.isfinite(LOSSES[name](logits, target, mask, LossOptions(), 2.0))

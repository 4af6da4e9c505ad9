"""SplatNet: a forward/backward step renders targets, and each mode trains exactly what it should."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reconbench.families.splat import losses as L
from reconbench.families.splat.nets.backbone import CrossViewConfig, ViT, ViTConfig
from reconbench.families.splat.nets.heads import HeadConfig
from reconbench.families.splat.nets.model import SplatNet, SplatNetConfig
from reconbench.scene import look_at



def _viewmat(eye):
    R, t = look_at(np.asarray(eye), np.zeros(3))
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return torch.tensor(M, dtype=torch.float32)


def _cams(n):
    vms = torch.stack([_viewmat((0.8 * np.cos(a), 0.8 * np.sin(a), 0.5)) for a in np.linspace(0, 1.2, n)])
    K = torch.tensor([[50.0, 0, 32], [0, 50.0, 32], [0, 0, 1]]).expand(n, 3, 3)
    return vms, K


def _net(mode):
    torch.manual_seed(0)
    teacher = ViT(ViTConfig(dim=32, depth=4, heads=2))
    cfg = SplatNetConfig(mode=mode, rank=2, cross=CrossViewConfig(window=2, intra_layers=1),
                         heads=HeadConfig(width=8, sem_dim=4, ins_dim=2, reg_dim=4, gaussian_stride=2, depth_min=0.3, depth_max=2.0))
    return SplatNet(teacher, cfg, reg_head=None)


@pytest.mark.parametrize("mode", ["frozen", "full", "lora"])
def test_step_trains_what_the_mode_says(mode):
    net = _net(mode)
    vms, K = _cams(3)
    imgs = torch.rand(3, 3, 64, 64)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=1e-2)
    maps, g = net(imgs[:2], vms[:2], K[:2])
    assert g["means"].shape == (2 * 32 * 32, 3)
    out = net.render(g, vms[2:], K[2:], 64, 64)
    assert out["rgb"].shape == (1, 3, 64, 64) and out["sem_logits"].shape == (1, 5, 64, 64)
    assert float(out["alpha"].detach().max()) > 0.5  # the context Gaussians are seen from the target
    loss = L.photometric(out["rgb"], imgs[2:]) + L.feature_regularisation(out["f_reg"], net.teacher_features(imgs[2:]))
    loss.backward()
    opt.step()
    after = net.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert not any(k.startswith("teacher.") for k in changed)  # the teacher never moves
    base_blocks = {k for k in changed if k.startswith("backbone.vit.blocks") and ".A" not in k and ".B" not in k}
    lora = {k for k in changed if k.endswith(".A") or k.endswith(".B")}
    assert any(k.startswith("heads.") for k in changed)
    if mode == "full":
        assert base_blocks and not lora
    elif mode == "lora":
        assert lora and not base_blocks
    else:
        assert not base_blocks and not lora
    trainable, total = net.trainable_share()
    assert 0 < trainable <= total

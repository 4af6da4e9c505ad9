"""The feed-forward model: posed context views -> per-pixel Gaussians -> renders of target views.

Teacher branch: the frozen teacher ViT gives the reference features F_gt of every view (Eq. 2).
Student branch: the teacher's weights in `frozen` / `full` / `lora` mode inside the multi-view
backbone (camera tokens, shifted-window cross-view attention), the decoder and heads. H_reg (the
regularisation head) is frozen in the student, as in the seed, once the teacher branch trained it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from reconbench.families.base import count_parameters
from reconbench.render import RasterConfig, rasterize

from .backbone import CrossViewConfig, MultiViewBackbone, ViT, ViTConfig, camera_embedding, set_mode
from .heads import HeadConfig, Heads, gaussians_from_maps
from .rays import camera_rays


@dataclass(frozen=True)
class SplatNetConfig:
    """One feed-forward model: backbone mode and LoRA rank, cross-view windows, heads.

    use_pred_rays: Gaussian centres from the predicted ray map (pose-free reading) instead of the
    known context cameras' rays (default: the views are posed, as in the issue).
    """

    mode: str = "lora"
    rank: int = 8
    num_classes: int = 5
    use_pred_rays: bool = False
    cross: CrossViewConfig = field(default_factory=CrossViewConfig)
    heads: HeadConfig = field(default_factory=HeadConfig)


class SplatNet(nn.Module):
    def __init__(self, teacher: ViT, cfg: SplatNetConfig = SplatNetConfig(), reg_head: nn.Module | None = None):
        super().__init__()
        self.cfg = cfg
        self.teacher = copy.deepcopy(teacher).eval()
        for p in self.teacher.parameters():
            p.requires_grad_(False)
        self.backbone = MultiViewBackbone(set_mode(copy.deepcopy(teacher), cfg.mode, cfg.rank), cfg.cross)
        self.heads = Heads(teacher.cfg.dim, cfg.heads, cfg.num_classes)
        self.reg_proj = nn.Conv2d(teacher.cfg.dim, cfg.heads.reg_dim, 1)  # F_gt in f_reg's space (fixed, random)
        self.reg_proj.requires_grad_(False)
        if reg_head is not None:
            self.heads.reg.load_state_dict(reg_head.state_dict())
            self.heads.reg.requires_grad_(False)

    @property
    def image_size(self) -> int:
        return self.teacher.cfg.image_size

    def trainable_share(self) -> tuple[int, int]:
        """(trainable, total) parameters of the student, the frozen teacher copy excluded."""
        mods = [self.backbone, self.heads]
        return sum(count_parameters(m, True) for m in mods), sum(count_parameters(m) for m in mods)

    def forward(self, imgs: Tensor, viewmats: Tensor, Ks: Tensor) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        """imgs [V, 3, S, S] in [0, 1], viewmats [V, 4, 4], Ks [V, 3, 3] (rasterizer convention, S x S)
        -> (per-pixel maps [V, *, S, S], Gaussians [M, *] in the world frame)."""
        S = self.image_size
        cams = camera_embedding(viewmats[None], Ks[None], S, S)
        taps = [t[0] for t in self.backbone(imgs[None], cams)]
        maps = self.heads(taps, imgs)
        if self.cfg.use_pred_rays:
            origin, direction = maps["origin"], maps["direction"]
        else:
            origin, direction = camera_rays(viewmats, Ks, S, S)
        return maps, gaussians_from_maps(maps, origin, direction, self.cfg.heads.gaussian_stride)

    @torch.no_grad()
    def teacher_features(self, imgs: Tensor) -> Tensor:
        """F_gt: the frozen teacher's last-layer features, projected to reg_dim, at image size [V, reg, S, S]."""
        f = self.reg_proj(self.teacher.features(imgs))
        return F.interpolate(f, size=imgs.shape[-2:], mode="bilinear", align_corners=False)

    def render(self, gaussians: dict[str, Tensor], viewmats: Tensor, Ks: Tensor, width: int, height: int,
               raster: RasterConfig = RasterConfig(), background: Tensor | None = None) -> dict[str, Tensor]:
        """Gaussians -> target views [T, *, H, W]: rgb, alpha, depth, sem_logits, f_ins, f_reg (the seed's
        rendered F maps, Eq. 1). rgb is composited over `background` [3] (e.g. `context_background`; black
        if None): target pixels no context Gaussian covers get that colour, not black."""
        g = gaussians
        feats = torch.cat([g["rgb"], g["f_sem"], g["f_ins"], g["f_reg"]], 1)
        out, alpha, depth = rasterize(g["means"], g["quats"], g["scales"], g["opacities"], feats, viewmats, Ks,
                                      width, height, config=raster)
        out = out.permute(0, 3, 1, 2)
        c = self.cfg.heads
        i = [3, 3 + c.sem_dim, 3 + c.sem_dim + c.ins_dim]
        alpha = alpha.permute(0, 3, 1, 2)
        rgb = out[:, :3] if background is None else out[:, :3] + background.view(1, 3, 1, 1) * (1 - alpha)
        return {"rgb": rgb, "alpha": alpha, "depth": depth.permute(0, 3, 1, 2),
                "sem_logits": self.heads.classifier(out[:, i[0] : i[1]]), "f_ins": out[:, i[1] : i[2]],
                "f_reg": out[:, i[2] :]}


def context_background(ctx_img: Tensor) -> Tensor:
    """[3]: the mean colour of the context views [V, 3, H, W], the background the renders composite over
    (measured: with black, uncovered target pixels put the students' PSNR below a flat mean-colour image)."""
    return ctx_img.mean(dim=(0, 2, 3))


def render_episode(net: SplatNet, b: dict[str, Tensor], raster: RasterConfig
                   ) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
    """One episode (`train.episode` tensors) through a SplatNet: (the context ray maps, the target views
    rendered at the context images' size over `context_background`). Training, validation and evaluation
    all render this way."""
    S = b["ctx_img"].shape[-1]
    maps, g = net(b["ctx_img"], b["ctx_vm"], b["ctx_K"])
    return maps, net.render(g, b["tgt_vm"], b["tgt_K"], S, S, raster, background=context_background(b["ctx_img"]))

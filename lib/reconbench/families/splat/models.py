"""Builders of the registered splat models (registry.py) and the 2D teacher / per-scene baseline.

`dims` (SplatDims) carries what every model of the family is built for: image size, classes, and
the teacher's ViT shape (so a splatnet run builds the same backbone as the teacher run it starts from).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from .nets.backbone import CrossViewConfig, LoRALinear, ViT, ViTConfig
from .nets.heads import Fuse, HeadConfig
from .nets.model import SplatNet, SplatNetConfig


@dataclass
class SplatDims:
    image_size: int = 64
    num_classes: int = 5
    vit_dim: int = 128
    vit_depth: int = 6
    vit_heads: int = 4

    @property
    def vit(self) -> ViTConfig:
        return ViTConfig(image_size=self.image_size, patch=8, dim=self.vit_dim, depth=self.vit_depth, heads=self.vit_heads)


class Teacher2D(nn.Module):
    """Teacher pretraining (2D only): ViT -> Fuse -> per-pixel class logits and depth, single views."""

    def __init__(self, vit_cfg: ViTConfig, num_classes: int, width: int = 32):
        super().__init__()
        self.vit = ViT(vit_cfg)
        self.fuse = Fuse(vit_cfg.dim, width)
        self.seg = nn.Conv2d(width, num_classes, 1)
        self.depth = nn.Conv2d(width, 1, 1)

    def forward(self, img: Tensor) -> dict[str, Tensor]:
        """img [B, 3, S, S] in [0, 1] -> logits [B, K, S, S], depth [B, 1, S, S] (softplus, metres)."""
        taps = self.vit(img)
        B, P, C = taps[0].shape
        g = int(round(P**0.5))
        x = self.fuse([t.transpose(1, 2).reshape(B, C, g, g) for t in taps], img)
        if x.shape[-2:] != img.shape[-2:]:
            x = F.interpolate(x, size=img.shape[-2:], mode="bilinear", align_corners=False)
        return {"logits": self.seg(x), "depth": F.softplus(self.depth(x))}


def build_teacher(options, dims: SplatDims) -> Teacher2D:
    vit = ViTConfig(image_size=dims.image_size, patch=8, dim=options.dim, depth=options.depth, heads=options.heads)
    return Teacher2D(vit, dims.num_classes, options.decoder_width)


def splatnet_config(options, dims: SplatDims) -> SplatNetConfig:
    return SplatNetConfig(
        mode=options.mode, rank=options.rank, num_classes=dims.num_classes,
        cross=CrossViewConfig(window=options.window, intra_layers=options.intra_layers, n_local=options.n_local),
        heads=HeadConfig(width=options.decoder_width, sem_dim=options.sem_dim, ins_dim=options.ins_dim,
                         reg_dim=options.reg_dim, gaussian_stride=options.gaussian_stride, scale_max=options.scale_max,
                         depth_min=options.depth_min, depth_max=options.depth_max))


def build_splatnet(options, dims: SplatDims) -> SplatNet:
    """A splatnet with a randomly initialised teacher; training loads the teacher run's weights
    (`load_teacher`), and a trained run's model.pt holds them."""
    return SplatNet(ViT(dims.vit), splatnet_config(options, dims))


def load_teacher(net: SplatNet, vit_state: dict[str, Tensor]) -> None:
    """Teacher weights into the frozen teacher and the student backbone (LoRA layers wrap them)."""
    net.teacher.load_state_dict(vit_state)
    target = net.backbone.vit
    mapped = {}
    lora_names = {n for n, m in target.named_modules() if isinstance(m, LoRALinear)}
    for k, v in vit_state.items():
        mod, _, leaf = k.rpartition(".")
        mapped[f"{mod}.base.{leaf}" if mod in lora_names else k] = v
    missing, unexpected = target.load_state_dict(mapped, strict=False)
    if unexpected or any(not (m.endswith(".A") or m.endswith(".B")) for m in missing):
        raise ValueError(f"teacher weights do not fit the student backbone: missing {missing[:4]}, unexpected {unexpected[:4]}")


def load_init(net: SplatNet, state: dict[str, Tensor]) -> list[str]:
    """Decoder, heads, camera / memory tokens and reg projection of another splatnet run (not its backbone)."""
    keep = {k: v for k, v in state.items() if not (k.startswith("backbone.vit.") or k.startswith("teacher."))}
    own = net.state_dict()
    bad = [k for k, v in keep.items() if k not in own or own[k].shape != v.shape]
    if bad:
        raise ValueError(f"init_from weights do not fit this run (other head sizes?): {bad[:4]}")
    net.load_state_dict(keep, strict=False)
    return sorted(keep)


class PerScene(nn.Module):
    """The per-scene baseline as a registered model: it has no trained weights, only its options;
    `fit` optimises a fresh Gaussian set on each scene's context views (per_scene.optimise)."""

    def __init__(self, options):
        super().__init__()
        self.options = options

    def fit(self, imgs: Tensor, depth: Tensor, cls: Tensor, viewmats: Tensor, Ks: Tensor, num_classes: int,
            seed: int = 0, callback=None) -> dict[str, Tensor]:
        """depth is read only with `init: depth`, cls only with `labels: true` (per_scene.optimise)."""
        from .nets.per_scene import optimise

        return optimise(self.options, imgs, depth, cls, viewmats, Ks, num_classes, seed, callback)


def build_per_scene(options, dims) -> PerScene:
    return PerScene(options)

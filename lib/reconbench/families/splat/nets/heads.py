"""Unified decoder and heads (the seed's Eq. 5): depth + confidence, 6-channel ray map, and
per-pixel Gaussians (centre = origin + depth * ray, opacity, scale, rotation, colour, f_sem,
f_ins, f_reg).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor


@dataclass(frozen=True)
class HeadConfig:
    """Decoder width, feature sizes and the Gaussian parametrisation.

    sem_dim: f_sem channels (decoded to class logits by a 1x1 layer); ins_dim: f_ins channels;
    reg_dim: f_reg channels (rendered and aligned with the teacher's features);
    gaussian_stride: one Gaussian per stride x stride pixels; scale_max: upper bound of a Gaussian's
    scale as a share of its depth (scale = sigmoid * scale_max * depth); depth_min/max (m) bound
    the predicted depth.
    """

    width: int = 64
    sem_dim: int = 8
    ins_dim: int = 8
    reg_dim: int = 32
    gaussian_stride: int = 1
    scale_max: float = 0.05
    depth_min: float = 0.05
    depth_max: float = 5.0


class Fuse(nn.Module):
    """DPT-style fusion: four token grids [B, C, g, g] -> one map [B, width, g * 8, g * 8]."""

    def __init__(self, dim: int, width: int):
        super().__init__()
        self.proj = nn.ModuleList(nn.Conv2d(dim, width, 1) for _ in range(4))
        self.refine = nn.ModuleList(
            nn.Sequential(nn.Conv2d(width, width, 3, padding=1), nn.GELU(), nn.Conv2d(width, width, 3, padding=1))
            for _ in range(4)
        )
        self.up = nn.ModuleList(nn.Sequential(nn.Conv2d(width + 3, width, 3, padding=1), nn.GELU()) for _ in range(3))

    def forward(self, taps: list[Tensor], img: Tensor) -> Tensor:
        x = None
        for i in reversed(range(4)):  # deepest first, as in DPT's reassemble-fuse
            y = self.proj[i](taps[i])
            x = y if x is None else x + y
            x = x + self.refine[i](x)
        for up in self.up:  # x2 three times, each step sees the image at its scale (fine detail for colour)
            x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
            x = up(torch.cat([x, F.interpolate(img, size=x.shape[-2:], mode="area")], 1))
        return x


def _head(width: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(width, width, 3, padding=1), nn.GELU(), nn.Conv2d(width, out, 1))


class Heads(nn.Module):
    """F_shared -> A_* (3x3 conv) -> H_* (1x1): depth, conf, rays, Gaussian attributes, f_reg.

    `reg` (H_reg) is its own module so the student can freeze it.
    """

    def __init__(self, dim: int, cfg: HeadConfig = HeadConfig(), num_classes: int = 5):
        super().__init__()
        self.cfg = cfg
        self.fuse = Fuse(dim, cfg.width)
        self.depth = _head(cfg.width, 2)  # depth, confidence
        self.ray = _head(cfg.width, 6)
        self.gauss = _head(cfg.width, 1 + 3 + 4 + 3 + cfg.sem_dim + cfg.ins_dim)
        self.reg = _head(cfg.width, cfg.reg_dim)
        self.classifier = nn.Conv2d(cfg.sem_dim, num_classes, 1)  # f_sem -> class logits (after rendering)

    def forward(self, taps: list[Tensor], img: Tensor) -> dict[str, Tensor]:
        """taps: four [B, P, C] token sets of a g x g grid; img [B, 3, H, W] -> per-pixel maps [B, *, H, W].

        depth in (depth_min, depth_max); conf > 1 (1 + softplus, the M of Eq. 10); rays: origin (3)
        and direction (3) scaled to unit camera z (so origin + depth * direction is the point); opacity in (0, 1); scale > 0 relative to depth; quat unit; rgb in (0, 1), its pixel's colour plus a residual.
        """
        B, P, C = taps[0].shape
        g = int(round(P**0.5))
        grids = [t.transpose(1, 2).reshape(B, C, g, g) for t in taps]
        x = self.fuse(grids, img)
        if x.shape[-2:] != img.shape[-2:]:
            x = F.interpolate(x, size=img.shape[-2:], mode="bilinear", align_corners=False)
        c = self.cfg
        dc = self.depth(x)
        depth = c.depth_min + (c.depth_max - c.depth_min) * torch.sigmoid(dc[:, :1])
        conf = 1.0 + F.softplus(dc[:, 1:2])
        r = self.ray(x)
        origin, direction = r[:, :3], r[:, 3:]
        gs = self.gauss(x)
        i = 0
        out = {"depth": depth, "conf": conf, "origin": origin, "direction": direction}
        for name, n in (("opacity", 1), ("scale", 3), ("quat", 4), ("rgb", 3), ("f_sem", c.sem_dim), ("f_ins", c.ins_dim)):
            out[name] = gs[:, i : i + n]
            i += n
        out["opacity"] = torch.sigmoid(out["opacity"])
        out["scale"] = torch.sigmoid(out["scale"]) * c.scale_max
        out["quat"] = F.normalize(out["quat"] + torch.tensor([1.0, 0, 0, 0], device=x.device)[:, None, None], dim=1)
        # colour = the Gaussian's own pixel colour plus a learned residual (in logit space): a skip from
        # the image, so a Gaussian starts with the colour it was lifted from (as pixel-aligned methods do)
        out["rgb"] = torch.sigmoid(torch.logit(img.clamp(0.01, 0.99)) + out["rgb"])
        out["f_reg"] = self.reg(x)
        return out


def gaussians_from_maps(maps: dict[str, Tensor], origin: Tensor, direction: Tensor, stride: int = 1) -> dict[str, Tensor]:
    """Per-pixel maps of V views -> one Gaussian set.

    maps: the head outputs of one scene's V views, each [V, *, H, W]; origin, direction [V, 3, H, W]
    world-frame rays (direction scaled to unit camera z, so origin + depth * direction is the point
    at z-depth `depth`): the known cameras' rays for posed views, or the predicted ray map.
    Returns means [M, 3], quats [M, 4], scales [M, 3], opacities [M], rgb [M, 3], f_sem, f_ins, f_reg
    [M, *] with M = V * (H / stride) * (W / stride); the scale is relative scale x depth (m).
    """
    def flat(t: Tensor) -> Tensor:
        t = t[:, :, ::stride, ::stride]
        return t.permute(0, 2, 3, 1).reshape(-1, t.shape[1])

    depth = maps["depth"]
    means = origin + depth * direction
    out = {"means": flat(means), "quats": flat(maps["quat"]), "scales": flat(maps["scale"] * depth),
           "opacities": flat(maps["opacity"])[:, 0], "rgb": flat(maps["rgb"])}
    for k in ("f_sem", "f_ins", "f_reg"):
        out[k] = flat(maps[k])
    return out

"""Volumetric-family networks (seed 003, chapter 4): M2D image-to-3D and M3D voxel completion.

Their options, data dims and registry entries are in registry.py (pure data, read when params load).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from reconbench.families.volumetric.registry import Dims, M2DOptions, M3DOptions


# ----------------------------------------------------------------------------------------------
# M3D: 3D encoder-decoder with (m3d_s) or without (m3d_ns) skips, and a deeper one (m3d_d)
# ----------------------------------------------------------------------------------------------

def _conv_block(c_in: int, c_out: int, n_convs: int, batch_norm: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(n_convs):
        layers.append(nn.Conv3d(c_in if i == 0 else c_out, c_out, 3, padding=1, bias=not batch_norm))
        if batch_norm:
            layers.append(nn.BatchNorm3d(c_out))
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def encode_partial(partial: torch.Tensor, one_hot: bool) -> torch.Tensor:
    """(B, G, G, G) grid in {0 free, 0.5 unknown, 1 occupied} -> (B, 3, G, G, G) indicators
    [occupied, unknown, free] if one_hot, else (B, 1, G, G, G) (the value itself)."""
    if not one_hot:
        return partial.unsqueeze(1)
    occupied = partial > 0.75
    free = partial < 0.25
    unknown = ~(occupied | free)
    return torch.stack([occupied, unknown, free], dim=1).to(partial.dtype)


class M3D(nn.Module):
    """Voxel completion U-Net: (B, G, G, G) partial grid -> (B, G, G, G) occupancy logits.

    Encoder level i: conv block (widths[i] channels) then 2x max-pool; decoder level i (deepest
    first): 2x transposed convolution, concatenation with the encoder features of that level
    when `skips`, conv block; a final 1x1x1 convolution gives one logit per voxel.
    """

    def __init__(self, widths: list[int], convs_per_level: int, batch_norm: bool, one_hot: bool, skips: bool):
        super().__init__()
        self.widths, self.one_hot, self.skips = list(widths), one_hot, skips
        self.stride = 2 ** len(widths)
        c = 3 if one_hot else 1
        self.enc = nn.ModuleList()
        for w in widths:
            self.enc.append(_conv_block(c, w, convs_per_level, batch_norm))
            c = w
        self.up = nn.ModuleList()
        self.dec = nn.ModuleList()
        for w in reversed(widths):
            self.up.append(nn.ConvTranspose3d(c, w, kernel_size=2, stride=2))
            self.dec.append(_conv_block(w * 2 if skips else w, w, convs_per_level, batch_norm))
            c = w
        self.head = nn.Conv3d(c, 1, kernel_size=1)
        self.pool = nn.MaxPool3d(2)

    def check_grid(self, grid: int) -> None:
        if grid % self.stride:
            raise ValueError(f"grid size {grid} is not a multiple of the network's stride {self.stride} "
                             f"({len(self.widths)} pooling levels); use a grid that is a multiple of "
                             f"{self.stride} or fewer widths")

    def forward(self, partial: torch.Tensor) -> torch.Tensor:
        if partial.ndim != 4 or len(set(partial.shape[1:])) != 1:
            raise ValueError(f"M3D expects (B, G, G, G) grids, got shape {tuple(partial.shape)}")
        self.check_grid(partial.shape[-1])
        x = encode_partial(partial, self.one_hot)
        feats = []
        for block in self.enc:
            x = block(x)
            feats.append(x)
            x = self.pool(x)
        for up, block, skip in zip(self.up, self.dec, reversed(feats)):
            x = up(x)
            if self.skips:
                x = torch.cat([x, skip], dim=1)
            x = block(x)
        return self.head(x).squeeze(1)


# ----------------------------------------------------------------------------------------------
# M2D: ResNet18 encoder (written here, no torchvision) + fully connected decoders
# ----------------------------------------------------------------------------------------------

class BasicBlock(nn.Module):
    """ResNet basic block: two 3x3 convs with batch norm, identity (or 1x1 projected) shortcut."""

    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.short = (nn.Identity() if stride == 1 and c_in == c_out else
                      nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False), nn.BatchNorm2d(c_out)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return torch.relu(y + self.short(x))


class ResNet18Encoder(nn.Module):
    """ResNet18 (He et al. 2016): (B, C, S, S) image -> (B, latent) vector.

    Stem 7x7/2 conv + 3x3/2 max-pool, four stages of two basic blocks (widths w, 2w, 4w, 8w;
    stride 2 from the second stage), global average pool, and a linear map to `latent` when
    8w != latent. With w = 64 this is the standard ResNet18 trunk (randomly initialised: no
    pretrained weights can be downloaded here).
    """

    def __init__(self, in_channels: int, base_width: int = 64, latent: int = 512):
        super().__init__()
        w = base_width
        self.stem = nn.Sequential(nn.Conv2d(in_channels, w, 7, stride=2, padding=3, bias=False),
                                  nn.BatchNorm2d(w), nn.ReLU(inplace=True), nn.MaxPool2d(3, stride=2, padding=1))
        stages, c = [], w
        for i, width in enumerate([w, 2 * w, 4 * w, 8 * w]):
            stride = 1 if i == 0 else 2
            stages += [BasicBlock(c, width, stride), BasicBlock(width, width, 1)]
            c = width
        self.stages = nn.Sequential(*stages)
        self.fc = nn.Identity() if c == latent else nn.Linear(c, latent)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = self.stages(self.stem(image))
        return self.fc(x.mean(dim=(2, 3)))


def _mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers sizes[0] -> ... -> sizes[-1], ReLU after every one but the last."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class M2D(nn.Module):
    """Image -> 3D. kind "voxel": (B, C, S, S) -> (B, G, G, G) logits; "points": -> (B, P, 3);
    "mesh": -> (B, V, 3) vertices of the fixed template (`self.faces`, (F, 3) int64) deformed.
    Points and vertices are in the grid cube [0, 1]^3 frame of the ground truth."""

    def __init__(self, kind: str, o: M2DOptions, dims: Dims):
        super().__init__()
        if kind not in ("voxel", "points", "mesh"):
            raise ValueError(f"M2D kind must be voxel, points or mesh, got {kind!r}")
        self.kind, self.grid = kind, dims.grid
        self.encoder = ResNet18Encoder(dims.image_channels, o.base_width, o.latent)
        if kind == "voxel":
            n_out = dims.grid ** 3
        elif kind == "points":
            n_out = dims.n_points * 3
        else:
            verts, faces = icosphere_template(o.n_vertices_subdiv, o.template_radius)
            self.register_buffer("template", verts)
            self.register_buffer("faces", faces)
            n_out = verts.shape[0] * 3
        self.decoder = _mlp([o.latent, *o.hidden, n_out])
        if kind == "mesh":  # start from the undeformed template
            nn.init.zeros_(self.decoder[-1].weight)
            nn.init.zeros_(self.decoder[-1].bias)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        if image.ndim != 4:
            raise ValueError(f"M2D expects (B, C, S, S) images, got shape {tuple(image.shape)}")
        out = self.decoder(torch.relu(self.encoder(image)))
        b = image.shape[0]
        if self.kind == "voxel":
            return out.view(b, self.grid, self.grid, self.grid)
        if self.kind == "points":
            return out.view(b, -1, 3) + 0.5  # centred on the grid cube at initialisation
        return self.template.unsqueeze(0) + out.view(b, -1, 3)


def icosphere_template(subdivisions: int, radius: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Mesh template: (V, 3) float32 vertices of an icosphere centred at (0.5, 0.5, 0.5), (F, 3) int64 faces."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    verts = torch.as_tensor(np.asarray(sphere.vertices) + 0.5, dtype=torch.float32)
    return verts, torch.as_tensor(np.asarray(sphere.faces), dtype=torch.int64)


def build_m3d(variant: str) -> Callable[[M3DOptions, Dims], M3D]:
    """The registry's builder of an M3D variant ("m3d_s", "m3d_ns", "m3d_d")."""
    def build(o: M3DOptions, dims: Dims) -> M3D:
        widths, convs = list(o.widths), o.convs_per_level
        if variant == "m3d_d":
            for _ in range(o.deep_extra_levels):
                widths.append(widths[-1] * 2)
            convs += o.deep_extra_convs
        net = M3D(widths, convs, o.batch_norm, o.one_hot, skips=(variant != "m3d_ns"))
        net.check_grid(dims.grid)
        return net
    return build


def build_m2d(kind: str) -> Callable[[M2DOptions, Dims], M2D]:
    """The registry's builder of an M2D decoder kind ("voxel", "points", "mesh")."""
    def build(o: M2DOptions, dims: Dims) -> M2D:
        return M2D(kind, o, dims)
    return build


m3d_s, m3d_ns, m3d_d = build_m3d("m3d_s"), build_m3d("m3d_ns"), build_m3d("m3d_d")
m2d_voxel, m2d_points, m2d_mesh = build_m2d("voxel"), build_m2d("points"), build_m2d("mesh")

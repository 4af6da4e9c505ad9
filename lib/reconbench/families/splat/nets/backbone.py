"""Backbone of the splat family (seed 004): a small ViT teacher, LoRA, camera tokens, and the
cross-view shifted-window attention with global / local memory tokens (the seed's Eqs. 3-4).

The teacher stands in for DINOv3 (whose weights cannot be had here): a ViT of patch 8 on 64x64
images, pretrained inside the pipeline on a 2D task and then frozen. The student is the same
weights, with LoRA adapters on the attention projections (`mode="lora"`), all weights trainable
(`"full"`) or none (`"frozen"`); camera tokens and memory tokens are new, trainable parameters in
every mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

MODES = ("frozen", "full", "lora")


@dataclass(frozen=True)
class ViTConfig:
    """Teacher ViT: image_size x image_size input, patch x patch tokens, `depth` blocks of width `dim`."""

    image_size: int = 64
    patch: int = 8
    dim: int = 128
    depth: int = 6
    heads: int = 4
    mlp_ratio: float = 4.0

    def __post_init__(self) -> None:
        if self.image_size % self.patch:
            raise ValueError(f"ViTConfig: image_size {self.image_size} is not a multiple of patch {self.patch}")
        if self.dim % self.heads:
            raise ValueError(f"ViTConfig: dim {self.dim} is not divisible by heads {self.heads}")
        if self.depth < 4:
            raise ValueError(f"ViTConfig: depth {self.depth} < 4 (the decoder taps four layers)")

    @property
    def grid(self) -> int:
        return self.image_size // self.patch

    @property
    def taps(self) -> tuple[int, ...]:
        """Indices of the four blocks whose outputs feed the DPT-style decoder."""
        d = self.depth
        return (d // 4 - 1 if d >= 8 else 0, d // 2 - 1, 3 * d // 4 - 1, d - 1)


class LoRALinear(nn.Module):
    """y = W x + b + (alpha / r) B A x with W, b frozen, A [r, in], B [out, r] (B = 0 at start).

    At initialisation the output equals the wrapped layer's exactly (Hu et al. 2022).
    """

    def __init__(self, base: nn.Linear, rank: int, alpha: float | None = None):
        super().__init__()
        if rank < 1:
            raise ValueError(f"LoRA rank must be >= 1, got {rank}")
        self.base = base
        for p in self.base.parameters():
            p.requires_grad_(False)
        self.rank = rank
        self.scale = (alpha if alpha is not None else rank) / rank
        self.A = nn.Parameter(torch.empty(rank, base.in_features))
        self.B = nn.Parameter(torch.zeros(base.out_features, rank))
        nn.init.kaiming_uniform_(self.A, a=math.sqrt(5))

    def forward(self, x: Tensor) -> Tensor:
        return self.base(x) + self.scale * F.linear(F.linear(x, self.A), self.B)

    def merged(self) -> nn.Linear:
        """A plain Linear with W + scale * B A (for the 2D probe of the adapted backbone)."""
        out = nn.Linear(self.base.in_features, self.base.out_features, bias=self.base.bias is not None)
        with torch.no_grad():
            out.weight.copy_(self.base.weight + self.scale * self.B @ self.A)
            if self.base.bias is not None:
                out.bias.copy_(self.base.bias)
        return out


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: Tensor) -> Tensor:
        """x [B, L, C] -> [B, L, C]: softmax(q k^T / sqrt(d)) v over all L tokens."""
        B, L, C = x.shape
        q, k, v = self.qkv(x).reshape(B, L, 3, self.heads, C // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v)
        return self.proj(y.transpose(1, 2).reshape(B, L, C))


class Block(nn.Module):
    """Pre-norm transformer block."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class ViT(nn.Module):
    """Single-view ViT: the teacher, and the weights the student starts from."""

    def __init__(self, cfg: ViTConfig = ViTConfig()):
        super().__init__()
        self.cfg = cfg
        self.patch_embed = nn.Conv2d(3, cfg.dim, cfg.patch, stride=cfg.patch)
        self.cls = nn.Parameter(torch.zeros(1, 1, cfg.dim))
        self.pos = nn.Parameter(torch.randn(1, cfg.grid * cfg.grid, cfg.dim) * 0.02)
        self.blocks = nn.ModuleList(Block(cfg.dim, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.depth))
        self.norm = nn.LayerNorm(cfg.dim)

    def embed(self, img: Tensor) -> Tensor:
        """img [B, 3, H, W] in [0, 1] -> patch tokens [B, P, C] (positions added)."""
        if img.shape[-2:] != (self.cfg.image_size, self.cfg.image_size):
            raise ValueError(f"ViT: input {tuple(img.shape[-2:])}, expected {self.cfg.image_size}x{self.cfg.image_size}")
        x = self.patch_embed((img - 0.5) / 0.25)
        return x.flatten(2).transpose(1, 2) + self.pos

    def forward(self, img: Tensor) -> list[Tensor]:
        """img [B, 3, H, W] -> normalised patch tokens [B, P, C] of the four tapped blocks."""
        x = torch.cat([self.cls.expand(img.shape[0], -1, -1), self.embed(img)], 1)
        outs = []
        for i, blk in enumerate(self.blocks):
            x = blk(x)
            if i in self.cfg.taps:
                outs.append(self.norm(x)[:, 1:])
        return outs

    def features(self, img: Tensor) -> Tensor:
        """Last-layer patch features as a map [B, C, g, g] (the 'DINO features' of this stand-in)."""
        t = self.forward(img)[-1]
        g = self.cfg.grid
        return t.transpose(1, 2).reshape(t.shape[0], -1, g, g)


def set_mode(vit: ViT, mode: str, rank: int = 8) -> ViT:
    """Prepare a copy of the teacher's weights as student backbone: `frozen`, `full` or `lora`.

    lora wraps every attention `qkv` and `proj` in a LoRALinear (rank `rank`) and freezes the rest.
    """
    if mode not in MODES:
        raise ValueError(f"splat: backbone mode {mode!r}; valid: {', '.join(MODES)}")
    for p in vit.parameters():
        p.requires_grad_(mode == "full")
    if mode == "lora":
        for blk in vit.blocks:
            blk.attn.qkv = LoRALinear(blk.attn.qkv, rank)
            blk.attn.proj = LoRALinear(blk.attn.proj, rank)
    return vit


def merge_lora(vit: ViT) -> ViT:
    """Replace LoRALinear layers by plain merged Linears in place (the adapted single-view backbone)."""
    for blk in vit.blocks:
        for name in ("qkv", "proj"):
            layer = getattr(blk.attn, name)
            if isinstance(layer, LoRALinear):
                setattr(blk.attn, name, layer.merged())
    return vit


def camera_embedding(viewmats: Tensor, Ks: Tensor, width: int, height: int) -> Tensor:
    """The seed's 9-d camera token input (VGGT's encoding) relative to the first view.

    viewmats [B, V, 4, 4] world-to-camera, Ks [B, V, 3, 3] -> [B, V, 9] =
    (translation of camera-to-first-camera (3), its rotation quaternion w,x,y,z (4), fov_x, fov_y (2)).
    """
    rel = viewmats[:, :1] @ torch.linalg.inv(viewmats)  # camera v -> camera 0 frame
    R, t = rel[..., :3, :3], rel[..., :3, 3]
    w = torch.sqrt(torch.clamp(1 + R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2], min=1e-8)) / 2
    x = (R[..., 2, 1] - R[..., 1, 2]) / (4 * w)
    y = (R[..., 0, 2] - R[..., 2, 0]) / (4 * w)
    z = (R[..., 1, 0] - R[..., 0, 1]) / (4 * w)
    fov_x = 2 * torch.atan(width / (2 * Ks[..., 0, 0]))
    fov_y = 2 * torch.atan(height / (2 * Ks[..., 1, 1]))
    return torch.cat([t, torch.stack([w, x, y, z, fov_x, fov_y], -1)], -1)


@dataclass(frozen=True)
class CrossViewConfig:
    """Shifted-window cross-view attention (the seed's Sec. 3.3).

    window: views per window W; intra_layers: the first L_s blocks are intra-frame only, the
    remaining L_g alternate intra-frame and cross-view (shift floor(W/2) views in every other
    cross-view layer); n_local: local memory tokens per window.
    """

    window: int = 4
    intra_layers: int = 2
    n_local: int = 2

    def __post_init__(self) -> None:
        if self.window < 1 or self.n_local < 0 or self.intra_layers < 0:
            raise ValueError(f"CrossViewConfig: window >= 1, n_local >= 0, intra_layers >= 0; got {self}")


def windows(n_views: int, window: int, shift: int) -> list[Tensor]:
    """Partition of view indices: roll by `shift` (Swin's cyclic shift), then chunks of `window`.

    >>> [w.tolist() for w in windows(5, 2, 1)]
    [[1, 2], [3, 4], [0]]
    """
    order = torch.roll(torch.arange(n_views), -shift)
    return list(order.split(window))


class MultiViewBackbone(nn.Module):
    """Student: ViT blocks over V views with camera tokens and global / local memory tokens.

    Per frame k the sequence is [cls_k; cam_k; patches_k]; memory is [global (1); local_w (n_local)].
    Intra-frame block (Eq. 3): each frame attends over [frame_k; global; local_w(k)]; cross-view
    block (Eq. 4): window w attends over [frames of w; global; local_w]. After a block the global
    token is the mean of its copies (over frames or windows) and local_w the mean over its frames,
    so one global token bridges all windows.
    """

    def __init__(self, vit: ViT, cv: CrossViewConfig = CrossViewConfig()):
        super().__init__()
        self.vit, self.cv = vit, cv
        C = vit.cfg.dim
        self.cam_proj = nn.Linear(9, C)
        self.global_mem = nn.Parameter(torch.randn(1, 1, C) * 0.02)
        self.local_mem = nn.Parameter(torch.randn(1, cv.n_local, C) * 0.02)

    def layer_kinds(self) -> list[tuple[str, int]]:
        """('intra', 0) or ('cross', shift) for every block."""
        kinds, n_cross = [], 0
        for i in range(len(self.vit.blocks)):
            if i < self.cv.intra_layers or (i - self.cv.intra_layers) % 2 == 0:
                kinds.append(("intra", 0))
            else:
                kinds.append(("cross", (self.cv.window // 2) * (n_cross % 2)))
                n_cross += 1
        return kinds

    def intra(self, blk: Block, frames: Tensor, glob: Tensor, local: Tensor, parts: list[Tensor]):
        """frames [B, V, F, C], glob [B, 1, C], local [B, n_win, n_local, C] -> updated triple."""
        B, V, Fn, C = frames.shape
        win_of = torch.empty(V, dtype=torch.long)
        for w, idx in enumerate(parts):
            win_of[idx] = w
        seq = torch.cat([frames, glob[:, None].expand(B, V, 1, C), local[:, win_of]], 2)
        out = blk(seq.reshape(B * V, -1, C)).reshape(B, V, -1, C)
        new_local = torch.stack([out[:, idx, Fn + 1:].mean(1) for idx in parts], 1)
        return out[:, :, :Fn], out[:, :, Fn].mean(1, keepdim=True), new_local

    def cross(self, blk: Block, frames: Tensor, glob: Tensor, local: Tensor, parts: list[Tensor]):
        """One window at a time (a loop over windows, not pixels): [frames of w; global; local_w]."""
        B, V, Fn, C = frames.shape
        new_frames = torch.empty_like(frames)
        globs, locs = [], []
        for w, idx in enumerate(parts):
            seq = torch.cat([frames[:, idx].reshape(B, -1, C), glob, local[:, w]], 1)
            out = blk(seq)
            n = len(idx) * Fn
            new_frames[:, idx] = out[:, :n].reshape(B, len(idx), Fn, C)
            globs.append(out[:, n : n + 1])
            locs.append(out[:, n + 1 :])
        return new_frames, torch.stack(globs, 0).mean(0), torch.stack(locs, 1)

    def forward(self, imgs: Tensor, cams: Tensor) -> list[Tensor]:
        """imgs [B, V, 3, H, W], cams [B, V, 9] -> patch tokens [B, V, P, C] of the four tapped blocks."""
        B, V = imgs.shape[:2]
        vit, C = self.vit, self.vit.cfg.dim
        patches = vit.embed(imgs.flatten(0, 1)).reshape(B, V, -1, C)
        frames = torch.cat([vit.cls.expand(B, V, 1, C), self.cam_proj(cams)[:, :, None], patches], 2)
        glob = self.global_mem.expand(B, 1, C)
        shift = 0
        parts = windows(V, self.cv.window, shift)
        local = self.local_mem[:, None].expand(B, len(parts), -1, -1)
        outs = []
        for i, (blk, (kind, s)) in enumerate(zip(vit.blocks, self.layer_kinds())):
            if kind == "cross" and s != shift:
                # re-partition: each new window starts from the mean local memory of the views it takes
                new_parts = windows(V, self.cv.window, s)
                old_of = torch.empty(V, dtype=torch.long)
                for w, idx in enumerate(parts):
                    old_of[idx] = w
                local = torch.stack([local[:, old_of[idx]].mean(1) for idx in new_parts], 1)
                parts, shift = new_parts, s
            step = self.cross if kind == "cross" else self.intra
            frames, glob, local = step(blk, frames, glob, local, parts)
            if i in vit.cfg.taps:
                outs.append(vit.norm(frames)[:, :, 2:])
        return outs

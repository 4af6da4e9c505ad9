"""Tile binning and front-to-back alpha compositing of projected Gaussians, in pure PyTorch.

Scheme (gsplat's, vectorised for the CPU): every (camera, Gaussian) pair is expanded into one
intersection per 16x16 tile its box touches, keyed `(camera << tile_bits | tile) << 32 | depth_bits`
(gsplat's 64-bit key: one sort orders by camera, then tile, then depth, since positive float32 bit
patterns sort like the floats). Tiles are then processed in batches of similar intersection
counts: a batch is a padded tensor [tiles, pixels_per_tile, K] of alphas, and the transmittance is
a `cumprod` along K. No Python loop over pixels or tiles; the loop is over batches, whose size
is set by an element budget.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class Intersections:
    """Sorted tile intersections. M = number of (camera, Gaussian, tile) triples.

    tiles_per_gauss [C, N] int32, isect_ids [M] int64 (gsplat key), flatten_ids [M] int64
    (c * N + n), tile_width, tile_height (tiles across, down).
    """

    tiles_per_gauss: Tensor
    isect_ids: Tensor
    flatten_ids: Tensor
    tile_width: int
    tile_height: int

    @property
    def tile_bits(self) -> int:
        return (self.tile_width * self.tile_height).bit_length()


@torch.no_grad()
def isect_tiles(
    means2d: Tensor, radii: Tensor, depths: Tensor, tile_size: int, tile_width: int, tile_height: int
) -> Intersections:
    """Bin screen-space boxes into tiles and sort by (camera, tile, depth).

    means2d [C, N, 2], radii [C, N, 2] int (0 = culled), depths [C, N].
    A Gaussian covers tiles [floor((m - r) / s), ceil((m + r) / s)) on each axis, clamped to the
    grid (the same rectangle as gsplat's `isect_tiles`, listed row by row).
    """
    C, N = depths.shape
    tile_mins = torch.floor(means2d / tile_size - radii / tile_size).long()
    tile_maxs = torch.ceil(means2d / tile_size + radii / tile_size).long()
    lim = torch.tensor([tile_width, tile_height], device=means2d.device)
    tile_mins = torch.minimum(tile_mins.clamp(min=0), lim)
    tile_maxs = torch.minimum(tile_maxs.clamp(min=0), lim)
    span = tile_maxs - tile_mins  # [C, N, 2]
    counts = span.prod(-1) * (radii > 0).all(-1)  # [C, N]

    flat_counts = counts.reshape(-1)
    g = torch.repeat_interleave(torch.arange(C * N, device=means2d.device), flat_counts)
    first = torch.cumsum(flat_counts, 0) - flat_counts
    local = torch.arange(g.numel(), device=means2d.device) - first[g]
    wx = span.reshape(-1, 2)[g, 0]
    mins = tile_mins.reshape(-1, 2)[g]
    tx = mins[:, 0] + local % wx.clamp(min=1)
    ty = mins[:, 1] + local // wx.clamp(min=1)
    tile_id = ty * tile_width + tx
    cam = g // N
    tile_bits = (tile_width * tile_height).bit_length()
    if C.bit_length() + tile_bits + 32 > 64:
        raise ValueError(f"isect_tiles: {C} cameras x {tile_width * tile_height} tiles do not fit a 64-bit key")
    depth_bits = depths.float().contiguous().view(torch.int32).reshape(-1)[g].long() & 0xFFFFFFFF
    isect_ids = (((cam << tile_bits) | tile_id) << 32) | depth_bits
    isect_ids, order = torch.sort(isect_ids, stable=True)
    return Intersections(
        tiles_per_gauss=counts.int(),
        isect_ids=isect_ids,
        flatten_ids=g[order],
        tile_width=tile_width,
        tile_height=tile_height,
    )


def composite_tiles(
    isects: Intersections,
    means2d: Tensor,
    conics: Tensor,
    opacities: Tensor,
    features: Tensor,
    width: int,
    height: int,
    tile_size: int,
    alpha_min: float = 1.0 / 255.0,
    transmittance_min: float = 1e-4,
    budget: int = 1 << 22,
) -> tuple[Tensor, Tensor]:
    """Front-to-back compositing (3DGS, the seed's Eq. 1): C = sum_i f_i a_i prod_{j<i} (1 - a_j).

    means2d [C, N, 2], conics [C, N, 3], opacities [C, N], features [C, N, D]
    -> render [C, H, W, D], alpha [C, H, W, 1] (alpha = 1 - prod_i (1 - a_i) over the used a_i).
    a_i = min(0.999, o_i exp(-q_i)), q_i = 0.5 (A dx^2 + C dy^2) + B dx dy at the pixel centre.
    As in gsplat's kernel: a Gaussian with q < 0 or a_i < alpha_min is skipped, and a pixel stops
    before the Gaussian that would bring its transmittance to <= transmittance_min. Setting both
    to 0 composites every intersection (what gsplat's `accumulate` does with all pairs).
    `budget` bounds tiles x pixels x K per batch (memory), not the result.
    """
    C, N, D = features.shape
    P = tile_size * tile_size
    n_tiles = isects.tile_width * isects.tile_height
    dev, dt = means2d.device, means2d.dtype
    flat_m2d = means2d.reshape(C * N, 2)
    flat_con = conics.reshape(C * N, 3)
    flat_op = opacities.reshape(C * N)
    flat_ft = features.reshape(C * N, D)

    keys, counts = torch.unique_consecutive(isects.isect_ids >> 32, return_counts=True)
    starts = torch.cumsum(counts, 0) - counts
    cam = keys >> isects.tile_bits
    tile = keys & ((1 << isects.tile_bits) - 1)
    order = torch.argsort(counts, stable=True)  # batch tiles of similar depth complexity
    p = torch.arange(P, device=dev)
    px_off = (p % tile_size).to(dt) + 0.5
    py_off = (p // tile_size).to(dt) + 0.5

    outs, alphas, slots = [], [], []
    i = 0
    n_nonempty = keys.numel()
    counts_sorted = counts[order].tolist()
    while i < n_nonempty:
        k_max = counts_sorted[i]
        j = i + 1
        # grow the batch while the padded size stays in budget
        while j < n_nonempty and (j - i + 1) * P * counts_sorted[j] <= budget:
            j += 1
        k_max = counts_sorted[j - 1]
        sel = order[i:j]
        kk = torch.arange(k_max, device=dev)
        idx = starts[sel, None] + kk[None]  # [T, K]
        pad = kk[None] >= counts[sel, None]
        gid = isects.flatten_ids[idx.clamp(max=isects.flatten_ids.numel() - 1)]
        gid = torch.where(pad, torch.zeros_like(gid), gid)
        tx = (tile[sel] % isects.tile_width).to(dt) * tile_size
        ty = (tile[sel] // isects.tile_width).to(dt) * tile_size
        pix_x = tx[:, None] + px_off[None]  # [T, P]
        pix_y = ty[:, None] + py_off[None]
        m = flat_m2d[gid]  # [T, K, 2]
        con = flat_con[gid]
        dx = pix_x[:, :, None] - m[:, None, :, 0]  # [T, P, K]
        dy = pix_y[:, :, None] - m[:, None, :, 1]
        q = 0.5 * (con[:, None, :, 0] * dx * dx + con[:, None, :, 2] * dy * dy) + con[:, None, :, 1] * dx * dy
        a = torch.clamp_max(flat_op[gid][:, None, :] * torch.exp(-q), 0.999)
        skip = pad[:, None, :] | (q < 0) | (a < alpha_min)
        a = torch.where(skip, torch.zeros_like(a), a)
        t_incl = torch.cumprod(1.0 - a, dim=-1)
        t_excl = torch.cat([torch.ones_like(t_incl[..., :1]), t_incl[..., :-1]], dim=-1)
        w = a * t_excl
        if transmittance_min > 0:
            w = torch.where(t_incl > transmittance_min, w, torch.zeros_like(w))
        outs.append(torch.einsum("tpk,tkd->tpd", w, flat_ft[gid]))
        alphas.append(w.sum(-1, keepdim=True))
        slots.append(cam[sel] * n_tiles + tile[sel])
        i = j

    total = C * n_tiles
    render = torch.zeros(total, P, D, dtype=features.dtype, device=dev)
    alpha = torch.zeros(total, P, 1, dtype=dt, device=dev)
    if outs:
        slot = torch.cat(slots)
        render = render.index_copy(0, slot, torch.cat(outs))
        alpha = alpha.index_copy(0, slot, torch.cat(alphas))

    def to_image(x: Tensor) -> Tensor:
        th, tw = isects.tile_height, isects.tile_width
        x = x.reshape(C, th, tw, tile_size, tile_size, x.shape[-1]).permute(0, 1, 3, 2, 4, 5)
        return x.reshape(C, th * tile_size, tw * tile_size, -1)[:, :height, :width]

    return to_image(render), to_image(alpha)

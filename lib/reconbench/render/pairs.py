"""Fast CPU compositing: sparse (pixel, Gaussian) pairs, depth chunks with early termination, and an
analytic backward that walks the pairs back to front (gsplat's CUDA backward, vectorised).

Same answer as `raster.composite_tiles` (the reference; the tests hold the two together), computed
differently:

- Only pixels where a Gaussian can matter are paired with it: the rectangle of its tiles (what the tile
  path pairs) cut to where `o exp(-q) >= alpha_min` is possible. Outside a box of half-width
  `sqrt(2 ln(o / alpha_min) Sigma_xx)`, `q >= ln(o / alpha_min)` (the minimum of the quadratic form
  over dy is `dx^2 / (2 Sigma_xx)`), so every pair left out would have been skipped by the kernel;
  each row of that box is then cut to the exact span where the quadratic in dx allows it.
- Gaussians are sorted by (camera, depth) and processed front to back in chunks. Inside a chunk the
  surviving pairs are stably sorted by pixel (an int32 radix sort), so each pixel's pairs are a
  contiguous, depth-ordered run; transmittance is a segmented cumulative sum of log(1 - a) (float64),
  continued from the previous chunks. A pixel whose transmittance would reach `transmittance_min`
  stops (gsplat's rule) and, once stopped, takes no pairs from later chunks; a Gaussian whose
  rectangle holds only stopped pixels is not expanded at all.
- Features are accumulated with a CSR sparse-dense product (rows = pixels, values = weights); the
  backward uses the transposed product (rows = Gaussians) and suffix sums per pixel for
  dL/da_i = T_i G_i - (sum_{j > i} w_j G_j) / (1 - a_i), G_j = f_j . dL/dC + dL/dalpha. The mean,
  conic and opacity gradients are polynomials in the pixel offsets, so they come from per-Gaussian
  moments sum_i u_i (1, x, y, x^2, xy, y^2) (u_i = dL/da_i da_i/do, one more CSR product, float64)
  instead of per-pair recomputation.

Nothing per pair is kept for autograd beyond the pairs themselves (ids, alpha, transmittance).
"""

from __future__ import annotations

import math
import warnings

import torch
from torch import Tensor

_CHUNK_MIN = 1 << 16


def _csr(crow: Tensor, col: Tensor, val: Tensor, shape: tuple[int, int]) -> Tensor:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "sparse CSR support is in beta"
        return torch.sparse_csr_tensor(crow, col, val, size=shape, check_invariants=False)


@torch.no_grad()
def pixel_windows(means2d: Tensor, conics: Tensor, opacities: Tensor, radii: Tensor, width: int, height: int,
                  tile_size: int, alpha_min: float) -> Tensor:
    """Pixel rectangles [x0, x1) x [y0, y1) holding every pixel the tile path composites a Gaussian into.

    means2d [C, N, 2], conics [C, N, 3], opacities [C, N], radii [C, N, 2] int (0 = culled; the radii
    `isect_tiles` is given) -> int64 [C, N, 4] (x0, x1, y0, y1), empty where culled. The rectangle is
    the Gaussian's tiles (as `isect_tiles` bins it) clipped to the image, and, when alpha_min > 0 and
    the conic is positive definite, to the box outside which o exp(-q) < alpha_min.
    """
    m = means2d.detach().double()
    r = radii.double()
    lim = torch.tensor([width, height], dtype=torch.float64, device=m.device)
    ntiles = torch.ceil(lim / tile_size)
    tmin = torch.minimum(torch.floor(m / tile_size - r / tile_size).clamp(min=0), ntiles)
    tmax = torch.minimum(torch.ceil(m / tile_size + r / tile_size).clamp(min=0), ntiles)
    lo = tmin * tile_size
    hi = torch.minimum(tmax * tile_size, lim)
    if alpha_min > 0:
        a, b, c = conics.detach().double().unbind(-1)
        det = a * c - b * b
        pd = (det > 0) & (a > 0) & (c > 0)
        o = opacities.detach().double()
        e2 = 2 * torch.log(torch.clamp(o / alpha_min, min=1.0))
        sxx = torch.where(pd, c / det, torch.zeros_like(det))
        syy = torch.where(pd, a / det, torch.zeros_like(det))
        half = torch.sqrt(e2[..., None] * torch.stack([sxx, syy], -1)) * (1 + 1e-5) + 1e-4
        box_lo = torch.ceil(m - half - 0.5)
        box_hi = torch.floor(m + half - 0.5) + 1
        lo = torch.where(pd[..., None], torch.maximum(lo, box_lo), lo)
        hi = torch.where(pd[..., None], torch.minimum(hi, box_hi), hi)
        hi = torch.where((o < alpha_min)[..., None], lo, hi)
    lo = torch.nan_to_num(lo, nan=0.0).clamp(min=0)
    hi = torch.maximum(torch.minimum(torch.nan_to_num(hi, nan=0.0), lim), lo)
    hi = torch.where((radii > 0).all(-1, keepdim=True), hi, lo)
    return torch.stack([lo[..., 0], hi[..., 0], lo[..., 1], hi[..., 1]], -1).long()


@torch.no_grad()
def depth_order(depths: Tensor, windows: Tensor) -> Tensor:
    """Flat ids (c * N + n) of the Gaussians with a non-empty window, sorted by (camera, depth, n).

    depths [C, N] (> 0 where the window is non-empty), windows [C, N, 4] -> int64 [G].
    """
    C, N = depths.shape
    area = (windows[..., 1] - windows[..., 0]) * (windows[..., 3] - windows[..., 2])
    ids = torch.nonzero(area.reshape(-1) > 0).squeeze(1)
    bits = depths.detach().float().contiguous().view(torch.int32).reshape(-1)[ids].long() & 0xFFFFFFFF
    key = ((ids // N) << 32) | bits
    return ids[torch.sort(key, stable=True)[1]]


def _chunks(area: Tensor, target: int) -> list[int]:
    """Boundaries [0, b1, ..., G] splitting Gaussians (in order) into runs of about `target` pixels."""
    G = area.numel()
    if G == 0:
        return [0]
    cum = torch.cumsum(area, 0)
    total = int(cum[-1])
    if total <= target:
        return [0, G]
    marks = torch.arange(target, total, target, dtype=cum.dtype)
    cuts = torch.searchsorted(cum, marks, right=True).clamp(min=1, max=G)
    return [0] + sorted(set(cuts.tolist()) - {G}) + [G]


class _Composite(torch.autograd.Function):
    """out [C*H*W, D+1] = (sum_i w_i f_i, sum_i w_i) per pixel over its depth-ordered pairs."""

    @staticmethod
    def forward(ctx, means2d, conics, opacities, features, windows, order, width, height, alpha_min,
                transmittance_min, chunk):
        C, N, D = features.shape
        HW, CHW = height * width, C * height * width
        dev, dt = means2d.device, means2d.dtype
        m2 = means2d.reshape(C * N, 2)
        con = conics.reshape(C * N, 3)
        op = opacities.reshape(C * N)
        f_aug = torch.cat([features.reshape(C * N, D), torch.ones(C * N, 1, dtype=dt, device=dev)], 1)
        win = windows.reshape(C * N, 4)[order]
        area = (win[:, 1] - win[:, 0]) * (win[:, 3] - win[:, 2])
        bounds = _chunks(area, chunk)

        out = torch.zeros(CHW, D + 1, dtype=dt, device=dev)
        log_t = torch.zeros(CHW, dtype=torch.float64, device=dev)   # log transmittance so far
        done = torch.zeros(CHW, dtype=torch.bool, device=dev)       # stopped pixels
        stop = transmittance_min > 0
        log_tmin = math.log(transmittance_min) if stop else 0.0
        any_done = False
        spans = alpha_min > 0
        if spans:  # q <= ln(o / alpha_min), with a little slack for float32 rounding of q
            lr = torch.log(torch.clamp(op.detach().double() / alpha_min, min=1.0))
            log_ratio = lr * (1 + 1e-5) + 1e-6
        saved = []
        for s, e in zip(bounds[:-1], bounds[1:]):
            gid = order[s:e]
            w4 = win[s:e]
            if any_done:  # drop Gaussians whose rectangle holds only stopped pixels
                alive = (~done).view(C, height, width).int()
                integ = torch.nn.functional.pad(alive.cumsum(1).cumsum(2), (1, 0, 1, 0)).view(-1)
                base = (gid // N) * ((height + 1) * (width + 1))
                x0, x1, y0, y1 = w4.unbind(1)
                cnt = (integ[base + y1 * (width + 1) + x1] - integ[base + y0 * (width + 1) + x1]
                       - integ[base + y1 * (width + 1) + x0] + integ[base + y0 * (width + 1) + x0])
                keep_g = cnt > 0
                if not bool(keep_g.all()):
                    gid, w4 = gid[keep_g], w4[keep_g]
            if gid.numel() == 0:
                continue
            x0, x1, y0, y1 = w4.unbind(1)
            # rows of each rectangle, then on each row the span where q <= ln(o / alpha_min) is possible
            wy = y1 - y0
            rg = torch.repeat_interleave(wy)  # row -> chunk-local Gaussian
            ry = y0.index_select(0, rg) + torch.arange(rg.numel(), device=dev) - (torch.cumsum(wy, 0) - wy).index_select(0, rg)
            gr = gid.index_select(0, rg)
            mr = m2.index_select(0, gr)
            cr = con.index_select(0, gr)
            dy_r = (ry.to(dt) + 0.5) - mr[:, 1]
            xs, xe = x0.index_select(0, rg), x1.index_select(0, rg)
            if spans:
                A, B, Cc = cr.double().unbind(1)
                det = A * Cc - B * B
                pd = (det > 0) & (A > 0) & (Cc > 0)
                dyd = dy_r.double()
                disc = 2 * A * log_ratio.index_select(0, gr) - det * dyd * dyd
                sq = torch.sqrt(disc.clamp(min=0))
                Ad = torch.where(pd, A, torch.ones_like(A))
                mxd = mr[:, 0].double() - 0.5
                lo = torch.ceil(mxd + (-B * dyd - sq) / Ad - 1e-3)
                hi = torch.floor(mxd + (-B * dyd + sq) / Ad + 1e-3) + 1
                lo = torch.nan_to_num(lo, nan=0.0).clamp(-1, width + 1).long()
                hi = torch.nan_to_num(hi, nan=0.0).clamp(-1, width + 1).long()
                ok = pd & (disc >= 0)
                xs = torch.where(ok, torch.maximum(xs, lo), torch.where(pd, xe, xs))
                xe = torch.where(ok, torch.minimum(xe, hi), xe)
            rc = (xe - xs).clamp(min=0)
            rep_row = torch.repeat_interleave(rc)  # pair -> row
            x = (xs - (torch.cumsum(rc, 0) - rc)).index_select(0, rep_row) + torch.arange(rep_row.numel(), device=dev)
            rep = rg.index_select(0, rep_row)
            gg = gr.index_select(0, rep_row)
            pix = (torch.div(gr, N, rounding_mode="floor") * HW + ry * width).index_select(0, rep_row) + x
            dy = dy_r.index_select(0, rep_row)
            dx = (x.to(dt) + 0.5) - mr[:, 0].index_select(0, rep_row)
            A_p, B_p, C_p = (cr[:, i].contiguous().index_select(0, rep_row) for i in range(3))
            q = 0.5 * (A_p * dx * dx + C_p * dy * dy) + B_p * dx * dy
            sig = torch.exp(-q)
            raw = op.index_select(0, gg) * sig
            a = torch.clamp_max(raw, 0.999)
            keep = (q >= 0) & (a >= alpha_min)
            if any_done:
                keep &= ~done.index_select(0, pix)
            k = torch.nonzero(keep).squeeze(1)
            if k.numel() == 0:
                continue
            rep, pix, a = rep.index_select(0, k), pix.index_select(0, k), a.index_select(0, k)
            # d a / d(o, q) is (sig, -o sig) below the 0.999 clamp and 0 above it
            sig = torch.where(raw <= 0.999, sig, torch.zeros_like(sig)).index_select(0, k)
            # pixel-major, depth order inside each pixel (pairs were listed Gaussian by Gaussian, in depth order)
            pix_s, perm = torch.sort(pix.int() if CHW < 2**31 else pix, stable=True)  # int32: a radix sort
            pix_s = pix_s.long()
            a_p = a.index_select(0, perm)
            crow = torch.zeros(CHW + 1, dtype=torch.long, device=dev)
            crow[1:] = torch.cumsum(torch.bincount(pix_s, minlength=CHW), 0)
            lg = torch.log1p(-a_p.double())
            cs0 = torch.zeros(lg.numel() + 1, dtype=torch.float64, device=dev)
            cs0[1:] = torch.cumsum(lg, 0)
            log_te = cs0[:-1] - cs0.index_select(0, crow.index_select(0, pix_s)) + log_t.index_select(0, pix_s)
            t_p = torch.exp(log_te).to(dt)
            if stop:
                used = (log_te + lg) > log_tmin
                if not bool(used.all()):
                    t_p = torch.where(used, t_p, torch.zeros_like(t_p))
                    lg = torch.where(used, lg, torch.zeros_like(lg))
                    done[pix_s[~used]] = True
                    any_done = True
                    cs0[1:] = torch.cumsum(lg, 0)
            log_t += cs0.index_select(0, crow[1:]) - cs0.index_select(0, crow[:-1])
            w_p = a_p * t_p
            g_p = rep.index_select(0, perm)  # chunk-local Gaussian index
            out += _csr(crow, gid.index_select(0, g_p), w_p, (CHW, C * N)) @ f_aug
            cnt_kept = torch.bincount(rep, minlength=gid.numel())  # pairs per Gaussian, Gaussian-major
            saved.append((gid, cnt_kept, pix, perm, crow, pix_s, g_p, a_p, t_p, sig))
        ctx.saved = saved
        ctx.dims = (C, N, D, width, height)
        ctx.save_for_backward(means2d, conics, opacities, features)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out):
        means2d, conics, opacities, features = ctx.saved_tensors
        C, N, D, width, height = ctx.dims
        HW, CHW = height * width, C * height * width
        dev, dt = means2d.device, means2d.dtype
        f_aug = torch.cat([features.reshape(C * N, D), torch.ones(C * N, 1, dtype=dt, device=dev)], 1)
        go = grad_out.contiguous()
        # pixel-centre moments (1, x, y, x^2, xy, y^2): sum_i u_i dx_i^k dy_i^l per Gaussian from one product
        ys, xs = torch.meshgrid(torch.arange(height, dtype=torch.float64, device=dev) + 0.5,
                                torch.arange(width, dtype=torch.float64, device=dev) + 0.5, indexing="ij")
        xs, ys = xs.reshape(-1).repeat(C), ys.reshape(-1).repeat(C)
        basis = torch.stack([torch.ones_like(xs), xs, ys, xs * xs, xs * ys, ys * ys], 1)  # [CHW, 6]
        grad_f = torch.zeros(C * N, D + 1, dtype=dt, device=dev)
        moments = torch.zeros(C * N, 6, dtype=torch.float64, device=dev)
        later = torch.zeros(CHW, dtype=torch.float64, device=dev)  # sum of w G over later chunks
        for gid, cnt, pix, perm, crow, pix_s, g_p, a_p, t_p, sig in reversed(ctx.saved):
            n = gid.numel()
            G = (f_aug.index_select(0, gid.index_select(0, g_p)) * go.index_select(0, pix_s)).sum(1)
            w_p = a_p * t_p
            v = (w_p * G).double()
            cs0 = torch.zeros(v.numel() + 1, dtype=torch.float64, device=dev)
            cs0[1:] = torch.cumsum(v, 0)
            after = (cs0.index_select(0, crow.index_select(0, pix_s + 1)) - cs0[1:]
                     + later.index_select(0, pix_s))
            later += cs0.index_select(0, crow[1:]) - cs0.index_select(0, crow[:-1])
            d_a = t_p * G - (after / (1.0 - a_p.double())).to(dt)
            # back to the Gaussian-major listing (rows = Gaussians of this chunk)
            d_a_g = torch.empty_like(d_a).index_copy_(0, perm, d_a)
            w_g = torch.empty_like(w_p).index_copy_(0, perm, w_p)
            grow = torch.zeros(n + 1, dtype=torch.long, device=dev)
            grow[1:] = torch.cumsum(cnt, 0)
            grad_f.index_add_(0, gid, _csr(grow, pix, w_g, (n, CHW)) @ go)
            u = (d_a_g * sig).double()  # dL/do per pair; dL/dq = -o u
            moments.index_add_(0, gid, _csr(grow, pix, u, (n, CHW)) @ basis)
        # per Gaussian: U = sum u, Ux = sum u dx, ..., with dx = x - mx (moments about the mean)
        m = means2d.detach().reshape(C * N, 2).double()
        mx, my = m[:, 0], m[:, 1]
        U, Sx, Sy, Sxx, Sxy, Syy = moments.unbind(1)
        Ux, Uy = Sx - mx * U, Sy - my * U
        Uxx = Sxx - 2 * mx * Sx + mx * mx * U
        Uxy = Sxy - mx * Sy - my * Sx + mx * my * U
        Uyy = Syy - 2 * my * Sy + my * my * U
        o = opacities.detach().reshape(C * N).double()
        A, B, Cc = conics.detach().reshape(C * N, 3).double().unbind(1)
        # q = 0.5 (A dx^2 + C dy^2) + B dx dy; dq/dmean = -(A dx + B dy, B dx + C dy)
        g_conics = torch.stack([-0.5 * o * Uxx, -o * Uxy, -0.5 * o * Uyy], 1).to(dt).reshape(C, N, 3)
        g_means = torch.stack([o * (A * Ux + B * Uy), o * (B * Ux + Cc * Uy)], 1).to(dt).reshape(C, N, 2)
        g_op = U.to(dt).reshape(C, N)
        g_feat = grad_f[:, :D].reshape(C, N, D)
        return g_means, g_conics, g_op, g_feat, None, None, None, None, None, None, None


def composite_pairs(
    means2d: Tensor,
    conics: Tensor,
    opacities: Tensor,
    features: Tensor,
    radii: Tensor,
    depths: Tensor,
    width: int,
    height: int,
    tile_size: int,
    alpha_min: float = 1.0 / 255.0,
    transmittance_min: float = 1e-4,
    chunk: int | None = None,
) -> tuple[Tensor, Tensor]:
    """Front-to-back compositing, the same result as `composite_tiles` (its thresholds, its tiles).

    means2d [C, N, 2], conics [C, N, 3], opacities [C, N], features [C, N, D], radii [C, N, 2] int
    (the radii `isect_tiles` would bin; 0 = culled), depths [C, N]
    -> render [C, H, W, D], alpha [C, H, W, 1].
    chunk: pixel-window area (candidate pairs) per depth chunk; None = max(2^16, 8 C H W). Smaller
    chunks stop saturated pixels sooner, larger ones have less per-chunk overhead; the result is the same.
    """
    C, N, D = features.shape
    if chunk is None:
        chunk = max(_CHUNK_MIN, 8 * C * height * width)
    with torch.no_grad():
        windows = pixel_windows(means2d, conics, opacities, radii, width, height, tile_size, alpha_min)
        order = depth_order(depths, windows)
    out = _Composite.apply(means2d, conics, opacities, features, windows, order, width, height,
                           float(alpha_min), float(transmittance_min), int(max(1, chunk)))
    out = out.view(C, height, width, D + 1)
    return out[..., :D], out[..., D:]

"""Grid LSTM (Kalchbrenner, Danihelka & Graves 2015) over 1-D sequences or 2-D patch grids.

A grid of S spatial dimensions plus the **depth** dimension (the input axis) is an N-LSTM with
N = S + 1: a 2-D image grid is a 3-LSTM, a sequence a 2-LSTM. The block at one grid cell gets
(h_k, m_k) from its predecessor along every spatial dimension k and (h_d, m_d) from the layer
below, and computes, with H = [h_1, ..., h_S, h_d]:

    (h'_k, m'_k) = LSTM(H, m_k, W_k)              k = 1..S   (sent on to the next cell along k)
    (h'_d, m'_d) = LSTM(H, m_d, W_d)              (sent up to the next layer)
    priority:      LSTM([h'_1..h'_S, h_d], m_d, W_d)   (the depth LSTM sees the new spatial h')

    LSTM(H, m, W):  g_u, g_f, g_o = sigmoid(W_u H), sigmoid(W_f H), sigmoid(W_o H); g_c = tanh(W_c H)
                    m' = g_f * m + g_u * g_c
                    h' = g_o * tanh(m')      ("paper", Kalchbrenner et al.)
                    h' = tanh(g_o * m')      ("seed", as the thesis draft writes it)

States at the grid border are zero. Each layer scans from one corner of the grid (the input is
flipped, scanned from the top-left and flipped back). `multidir="sequential"` stacks the layers,
layer l scanning from corner l mod `directions` (the paper's and the seed's MNIST model);
`"parallel"` runs `directions` scans side by side on the same input, concatenates their depth
outputs and (between groups) projects the concatenation back to `hidden` with a linear layer.

Two kernels compute the same function:

- `"cell"`: the reference, one block call per grid cell in raster order (H*W sequential steps);
- `"wavefront"`: every cell of one anti-diagonal i + j = t in one batched op (H + W - 1 steps).
  It uses that only the spatial LSTMs are recurrent: the depth LSTM's output goes up, never
  sideways, so it is evaluated for all cells at once after the scan, and the h_d part of the
  spatial gates is precomputed for all cells before it.
"""

from __future__ import annotations

import math
from functools import lru_cache

import torch
from torch import nn
import torch.nn.functional as F

from reconbench.families.mono_depth.registry import (CELL_OUTPUTS, KERNELS, MULTIDIR, GridLSTMConfig,  # noqa: F401
                                                     check_patch)

# ----------------------------------------------------------------------------- the cell and the block

def lstm_update(z: torch.Tensor, m: torch.Tensor, cell_output: str = "paper") -> tuple[torch.Tensor, torch.Tensor]:
    """One LSTM update from gate pre-activations.

    z (..., 4, C) pre-activations of [u, f, o, c]; m (..., C) memory -> (h' (..., C), m' (..., C)).
    """
    sig = torch.sigmoid(z[..., :3, :])
    g_u, g_f, g_o = sig.unbind(-2)
    m2 = g_f * m + g_u * torch.tanh(z[..., 3, :])
    h2 = g_o * torch.tanh(m2) if cell_output == "paper" else torch.tanh(g_o * m2)
    return h2, m2


class FusedLSTMUpdate(torch.autograd.Function):
    """`lstm_update` as one autograd node with a hand-written backward (the wavefront kernel's hot
    path: fewer full-size temporaries than autograd's graph of slices, unbinds and products)."""

    @staticmethod
    def forward(ctx, z: torch.Tensor, m: torch.Tensor, seed_output: bool):
        sig = torch.sigmoid(z[..., :3, :])
        g_c = torch.tanh(z[..., 3, :])
        g_u, g_f, g_o = sig.unbind(-2)
        m2 = torch.addcmul(g_f * m, g_u, g_c)
        t = torch.tanh(g_o * m2) if seed_output else torch.tanh(m2)
        h2 = t if seed_output else g_o * t
        ctx.seed_output = seed_output
        ctx.save_for_backward(sig, g_c, m, m2, t)
        return h2, m2

    @staticmethod
    def backward(ctx, dh: torch.Tensor, dm2: torch.Tensor):
        sig, g_c, m, m2, t = ctx.saved_tensors
        g_u, g_f, g_o = sig.unbind(-2)
        dt = dh * (1 - t * t)
        if ctx.seed_output:   # h' = tanh(g_o m')
            d_go, dm2 = dt * m2, dm2 + dt * g_o
        else:                 # h' = g_o tanh(m')
            d_go, dm2 = dh * t, dm2 + dt * g_o
        d_sig = torch.stack([dm2 * g_c, dm2 * m, d_go], -2) * sig * (1 - sig)
        dz = torch.cat([d_sig, (dm2 * g_u * (1 - g_c * g_c)).unsqueeze(-2)], -2)
        return dz, dm2 * g_f, None


class GridBlock(nn.Module):
    """Weights of one N-LSTM block (N = S + 1): S spatial LSTMs and the depth LSTM, each over H (N*C)."""

    def __init__(self, spatial: int, hidden: int, priority: bool, cell_output: str, forget_bias: float = 1.0):
        super().__init__()
        self.S, self.C, self.priority, self.cell_output = spatial, hidden, priority, cell_output
        n_in = (spatial + 1) * hidden
        bound = 1.0 / math.sqrt(n_in)
        self.w_sp = nn.Parameter(torch.empty(spatial, 4 * hidden, n_in).uniform_(-bound, bound))
        self.b_sp = nn.Parameter(torch.zeros(spatial, 4, hidden))
        self.w_d = nn.Parameter(torch.empty(4 * hidden, n_in).uniform_(-bound, bound))
        self.b_d = nn.Parameter(torch.zeros(4, hidden))
        with torch.no_grad():
            self.b_sp[:, 1] = forget_bias
            self.b_d[1] = forget_bias

    def step(self, h_sp: torch.Tensor, m_sp: torch.Tensor, h_d: torch.Tensor, m_d: torch.Tensor):
        """The block at one cell (the definition, used by the reference kernel).

        h_sp, m_sp (B, S, C) states from the predecessors along each spatial dim; h_d, m_d (B, C)
        from the layer below -> (h_sp' (B, S, C), m_sp' (B, S, C), h_d' (B, C), m_d' (B, C)).
        """
        B, S, C = h_sp.shape
        H = torch.cat([h_sp.reshape(B, S * C), h_d], dim=-1)                          # (B, N*C)
        z = torch.einsum("bi,koi->bko", H, self.w_sp).reshape(B, S, 4, C) + self.b_sp
        h2, m2 = lstm_update(z, m_sp, self.cell_output)
        Hd = torch.cat([h2.reshape(B, S * C), h_d], dim=-1) if self.priority else H
        zd = (Hd @ self.w_d.T).reshape(B, 4, C) + self.b_d
        hd2, md2 = lstm_update(zd, m_d, self.cell_output)
        return h2, m2, hd2, md2


# ----------------------------------------------------------------------------- kernels

def scan_cells(block: GridBlock, h_d: torch.Tensor, m_d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reference kernel: the block at every cell in raster order (prod(grid) sequential steps).

    h_d, m_d (B, *grid, C) depth inputs, scanned from index 0 along each spatial dim
    -> depth outputs (h_d' (B, *grid, C), m_d' (B, *grid, C)).
    """
    B, *grid, C = h_d.shape
    S = len(grid)
    zero = h_d.new_zeros(B, C)
    out_h: dict[tuple, torch.Tensor] = {}
    out_m: dict[tuple, torch.Tensor] = {}
    sp_h: dict[tuple, torch.Tensor] = {}
    sp_m: dict[tuple, torch.Tensor] = {}
    for idx in _raster(tuple(grid)):
        hs, ms = [], []
        for k in range(S):
            prev = idx[:k] + (idx[k] - 1,) + idx[k + 1:]
            hs.append(sp_h[prev][:, k] if idx[k] > 0 else zero)
            ms.append(sp_m[prev][:, k] if idx[k] > 0 else zero)
        h2, m2, hd2, md2 = block.step(torch.stack(hs, 1), torch.stack(ms, 1), h_d[(slice(None), *idx)],
                                      m_d[(slice(None), *idx)])
        sp_h[idx], sp_m[idx], out_h[idx], out_m[idx] = h2, m2, hd2, md2
    order = _raster(tuple(grid))
    h_out = torch.stack([out_h[i] for i in order], 1).reshape(B, *grid, C)
    m_out = torch.stack([out_m[i] for i in order], 1).reshape(B, *grid, C)
    return h_out, m_out


def _raster(grid: tuple[int, ...]) -> list[tuple[int, ...]]:
    import itertools

    return list(itertools.product(*(range(n) for n in grid)))


@lru_cache(maxsize=256)
def wavefront_plan(grid: tuple[int, ...], flip: tuple[int, ...] = ()
                   ) -> tuple[list[torch.Tensor], list[torch.Tensor], torch.Tensor, list]:
    """Index plan of the wavefront kernel for a grid shape, scanned from the corner that flipping the
    grid dims `flip` (0-based) moves to index 0 (so the scan needs no flipped copy of the data).

    -> (cells[t]: flat indices (n_t,) of the cells with (flipped) index sum t, in raster order;
        pred[t]: (n_t, S) position of each cell's predecessor along dim k inside cells[t-1], or
                 n_{t-1} (a zero row) at the border;
        inverse: (prod(grid),) position of every flat cell in the concatenation of cells[0..T-1];
        runs[t][k]: (start, stop, pad_before, pad_after): pred[t][:, k] as a slice of step t-1
                 padded with zero rows, which it is on 1-D and 2-D grids in raster order; slicing is
                 much cheaper than a gather, above all in the backward pass).
    """
    S = len(grid)
    strides = [int(math.prod(grid[k + 1:])) for k in range(S)]
    by_t: dict[int, list[tuple[int, ...]]] = {}
    for idx in _raster(grid):
        by_t.setdefault(sum(idx), []).append(idx)
    cells, preds, runs, pos_prev = [], [], [], {}
    for t in range(sum(grid) - S + 1):
        members = by_t[t]
        pos = {idx: i for i, idx in enumerate(members)}
        p = torch.full((len(members), S), len(pos_prev), dtype=torch.long)
        for i, idx in enumerate(members):
            for k in range(S):
                if idx[k] > 0:
                    p[i, k] = pos_prev[idx[:k] + (idx[k] - 1,) + idx[k + 1:]]
        unflipped = [tuple(grid[k] - 1 - a if k in flip else a for k, a in enumerate(idx)) for idx in members]
        cells.append(torch.tensor([sum(a * s for a, s in zip(idx, strides)) for idx in unflipped], dtype=torch.long))
        preds.append(p)
        runs.append([_as_run(p[:, k].tolist(), len(pos_prev)) for k in range(S)])
        pos_prev = pos
    order = torch.cat(cells)
    inverse = torch.empty_like(order)
    inverse[order] = torch.arange(len(order))
    return cells, preds, inverse, runs


def _as_run(pos: list[int], border: int) -> tuple[int, int, int, int]:
    """[border]*a + [s, s+1, ..., e-1] + [border]*b -> (s, e, a, b); anything else is a bug."""
    inner = [i for i, v in enumerate(pos) if v != border]
    if not inner:
        return 0, 0, len(pos), 0
    lo, hi = inner[0], inner[-1] + 1
    s = pos[lo]
    if pos[lo:hi] != list(range(s, s + hi - lo)):
        raise AssertionError(f"wavefront predecessors are not contiguous: {pos}")
    return s, s + hi - lo, lo, len(pos) - hi


@lru_cache(maxsize=256)
def _step_layout(grid: tuple[int, ...], flip: tuple[int, ...]) -> tuple[tuple[int, int, tuple], ...]:
    """Per wavefront step: (offset of its first cell in wavefront order, cell count, its runs, offset of the
    previous step): the plain-int plan the fused scan loops over."""
    cells, _, _, runs = wavefront_plan(grid, flip)
    out, off, prev = [], 0, 0
    for t, c in enumerate(cells):
        out.append((off, len(c), tuple(runs[t]), prev))
        prev, off = off, off + len(c)
    return tuple(out)


class SpatialScan(torch.autograd.Function):
    """The spatial recurrence of one wavefront layer as one autograd node with a hand-written
    backward (back-propagation through the wavefront steps in reverse).

    forward(z_in (G, B, S*4*C): the non-recurrent share of the spatial gates (bias + h_d part), cells in
    wavefront order; w_h (S*4*C, S*C): the recurrent weights; layout: `_step_layout`; priority;
    seed_output) -> seen (G, B, S, C): per cell the spatial h it received (priority: produced).

    Why one node: per step, autograd would record a dozen small ops (slices, pads, gates) and replay
    each in backward; here a step costs a few in-place ops on preallocated buffers, and the weight
    gradient is one matmul over all cells after the reverse scan instead of one per step.
    """

    @staticmethod
    def forward(ctx, z_in: torch.Tensor, w_h: torch.Tensor, layout: tuple, priority: bool, seed_output: bool):
        G, B, F = z_in.shape
        S = len(layout[0][2])
        C = F // (4 * S)
        h_in, m_in = z_in.new_zeros(G, B, S, C), z_in.new_zeros(G, B, S, C)   # zero rows = the border
        h_out, m_out = z_in.new_empty(G, B, S, C), z_in.new_empty(G, B, S, C)
        gates = z_in.new_empty(G, B, S, 4, C)            # after the nonlinearity: sigmoid u, f, o; tanh c
        tanh_out = h_out if seed_output else z_in.new_empty(G, B, S, C)   # tanh(g_o m') resp. tanh(m')
        w_t = w_h.t()
        for o, n, run, p in layout:
            for k, (a, b, lo, hi) in enumerate(run):
                if b > a:
                    h_in[o + lo:o + n - hi, :, k] = h_out[p + a:p + b, :, k]
                    m_in[o + lo:o + n - hi, :, k] = m_out[p + a:p + b, :, k]
            z = gates[o:o + n]
            torch.addmm(z_in[o:o + n].view(n * B, F), h_in[o:o + n].view(n * B, S * C), w_t, out=z.view(n * B, F))
            z[..., :3, :].sigmoid_()
            z[..., 3, :].tanh_()
            m2 = m_out[o:o + n]
            torch.mul(z[..., 1, :], m_in[o:o + n], out=m2)
            m2.addcmul_(z[..., 0, :], z[..., 3, :])
            if seed_output:
                torch.mul(z[..., 2, :], m2, out=h_out[o:o + n]).tanh_()
            else:
                torch.tanh(m2, out=tanh_out[o:o + n])
                torch.mul(z[..., 2, :], tanh_out[o:o + n], out=h_out[o:o + n])
        ctx.layout, ctx.priority, ctx.seed_output = layout, priority, seed_output
        ctx.save_for_backward(w_h, h_in, m_in, m_out, gates, tanh_out)
        return h_out if priority else h_in

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, d_seen: torch.Tensor):
        w_h, h_in, m_in, m_out, gates, tanh_out = ctx.saved_tensors
        layout, priority = ctx.layout, ctx.priority
        G, B, S, C = h_in.shape
        F = 4 * S * C
        # every factor that depends on forward values only, for all cells at once:
        # dm' += dh' * a;  dz_{u,f,c} = dm' * p_{u,f,c};  dz_o = dh' * q   (pre-activation gradients)
        sig = gates[..., :3, :]
        dsig = sig * (1 - sig)
        g_u, g_f, g_o, g_c = gates.unbind(-2)
        one_t2 = 1 - tanh_out * tanh_out
        a = g_o * one_t2
        q = (m_out * one_t2 if ctx.seed_output else tanh_out) * dsig[..., 2, :]
        p = torch.stack([g_c * dsig[..., 0, :], m_in * dsig[..., 1, :], torch.zeros_like(g_c), g_u * (1 - g_c * g_c)], -2)
        d_h = d_seen.clone() if priority else torch.zeros_like(h_in)      # gradients of the produced h', m'
        d_m = torch.zeros_like(m_in)
        dz = torch.empty_like(gates)
        d_in_extra = None if priority else d_seen
        for o, n, run, prev in reversed(layout):
            dh, dm = d_h[o:o + n], d_m[o:o + n]
            dm.addcmul_(dh, a[o:o + n])
            z = dz[o:o + n]
            torch.mul(dm.unsqueeze(-2), p[o:o + n], out=z)
            torch.mul(dh, q[o:o + n], out=z[..., 2, :])
            if o == 0:
                continue
            zf = z.view(n * B, F)
            dh_in = (torch.addmm(d_in_extra[o:o + n].reshape(n * B, S * C), zf, w_h) if d_in_extra is not None
                     else zf @ w_h).view(n, B, S, C)
            gf = g_f[o:o + n]
            for k, (a0, b0, lo, hi) in enumerate(run):
                if b0 > a0:
                    d_h[prev + a0:prev + b0, :, k] += dh_in[lo:n - hi, :, k]
                    d_m[prev + a0:prev + b0, :, k].addcmul_(dm[lo:n - hi, :, k], gf[lo:n - hi, :, k])
        dzf = dz.view(G * B, F)
        d_w = dzf.t() @ h_in.view(G * B, S * C)
        return dz.view(G, B, F), d_w, None, None, None


def scan_wavefront(block: GridBlock, h_d: torch.Tensor, m_d: torch.Tensor, flip: tuple[int, ...] = ()
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Wavefront kernel: all cells with the same index sum in one batched op (sum(grid) - S + 1 steps).

    Same contract as `scan_cells`: h_d, m_d (B, *grid, C) -> (h_d', m_d') (B, *grid, C), scanned
    from the corner given by `flip` (grid dims, 0-based). Internally cell-major, (cells, B, ...), so
    that each step's slices are contiguous and its gates one fused addmm (`SpatialScan`).
    """
    B, *grid, C = h_d.shape
    S = len(grid)
    G = int(math.prod(grid))
    cells, _, inverse, _ = wavefront_plan(tuple(grid), tuple(flip))
    layout = _step_layout(tuple(grid), tuple(flip))
    hd_cm = h_d.reshape(B, G, C).transpose(0, 1)                                  # (G, B, C) views
    md_cm = m_d.reshape(B, G, C).transpose(0, 1)
    # (S, 4C, N*C) -> one matrix per input part: rows k-major over (S, 4, C)
    w_sp_h = block.w_sp[:, :, : S * C].reshape(S * 4 * C, S * C)
    w_sp_d = block.w_sp[:, :, S * C:].reshape(S * 4 * C, C)
    # the h_d share of the spatial gates, for every cell at once, in wavefront order
    order = torch.cat(cells)
    z_in = torch.addmm(block.b_sp.reshape(-1), hd_cm[order].reshape(G * B, C), w_sp_d.T).reshape(G, B, S * 4 * C)
    seen = SpatialScan.apply(z_in, w_sp_h, layout, block.priority, block.cell_output == "seed")
    sp = seen[inverse]                                                            # (G, B, S, C) raster order
    Hd = torch.cat([sp.reshape(G, B, S * C), hd_cm], -1).reshape(G * B, (S + 1) * C)
    zd = torch.addmm(block.b_d.reshape(-1), Hd, block.w_d.T).reshape(G, B, 4, C)
    hd2, md2 = FusedLSTMUpdate.apply(zd, md_cm, block.cell_output == "seed")              # (G, B, C)
    return hd2.transpose(0, 1).reshape(B, *grid, C), md2.transpose(0, 1).reshape(B, *grid, C)


def corner_flips(spatial: int, directions: int) -> list[tuple[int, ...]]:
    """Tensor dims (of a (B, *grid, C) tensor) to flip for each scan corner, in the order used.

    2-D: top-left, bottom-right, top-right, bottom-left (2 directions = opposite corners);
    1-D: forward, backward.
    """
    if spatial == 1:
        corners = [(), (1,)]
    elif spatial == 2:
        corners = [(), (1, 2), (2,), (1,)]
    else:
        raise ValueError(f"Grid LSTM layers scan 1-D or 2-D grids, got {spatial} spatial dims")
    if directions > len(corners):
        raise ValueError(f"{directions} directions asked for, a {spatial}-D grid has {len(corners)} corners")
    return corners[:directions]


def directed_scan(block: GridBlock, h_d: torch.Tensor, m_d: torch.Tensor, flip: tuple[int, ...], kernel: str):
    """Scan from the corner that `flip` (tensor dims) moves to index 0: (B, *grid, C) -> (B, *grid, C) twice."""
    if kernel == "wavefront":  # the plan scans from that corner in place
        return scan_wavefront(block, h_d, m_d, tuple(d - 1 for d in flip))
    if flip:
        h_d, m_d = h_d.flip(flip), m_d.flip(flip)
    h, m = scan_cells(block, h_d, m_d)
    return (h.flip(flip), m.flip(flip)) if flip else (h, m)


class GridLSTM(nn.Module):
    """Multi-directional Grid LSTM encoder over a 1-D or 2-D grid of input vectors.

    forward(x (B, *grid, in_features)) -> (B, *grid, out_features): the last layer's depth
    outputs, h and m concatenated (sequential: 2*hidden; parallel: 2*hidden*directions).
    """

    def __init__(self, in_features: int, cfg: GridLSTMConfig, spatial: int = 2):
        super().__init__()
        self.cfg, self.spatial = cfg, spatial
        self.flips = corner_flips(spatial, cfg.directions)
        C = cfg.hidden
        self.inp = nn.Linear(in_features, C)  # the input enters as the depth h of the first layer (m = 0)
        per_layer = cfg.directions if cfg.multidir == "parallel" else 1
        n_blocks = per_layer if cfg.tie_depth else per_layer * cfg.layers

        def block() -> GridBlock:
            return GridBlock(spatial, C, cfg.priority, cfg.cell_output, cfg.forget_bias)

        self.blocks = nn.ModuleList(block() for _ in range(n_blocks))
        if cfg.multidir == "parallel" and cfg.layers > 1:
            n_merge = 1 if cfg.tie_depth else cfg.layers - 1
            self.merge = nn.ModuleList(nn.Linear(2 * C * cfg.directions, 2 * C) for _ in range(n_merge))
        self.out_features = 2 * C * (cfg.directions if cfg.multidir == "parallel" else 1)

    def _block(self, layer: int, direction: int) -> GridBlock:
        per_layer = self.cfg.directions if self.cfg.multidir == "parallel" else 1
        return self.blocks[direction if self.cfg.tie_depth else layer * per_layer + direction]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != self.spatial + 2:
            raise ValueError(f"GridLSTM expects (B, {'*grid' if self.spatial > 1 else 'T'}, F) with {self.spatial} "
                             f"grid dims, got shape {tuple(x.shape)}")
        cfg = self.cfg
        h = self.inp(x)
        m = torch.zeros_like(h)
        for layer in range(cfg.layers):
            if cfg.multidir == "sequential":
                h, m = directed_scan(self._block(layer, 0), h, m, self.flips[layer % len(self.flips)], cfg.kernel)
                continue
            outs = [directed_scan(self._block(layer, d), h, m, flip, cfg.kernel) for d, flip in enumerate(self.flips)]
            cat = torch.cat([torch.cat([o[0] for o in outs], -1), torch.cat([o[1] for o in outs], -1)], -1)
            if layer == cfg.layers - 1:
                return cat
            merged = self.merge[0 if cfg.tie_depth else layer](cat)
            h, m = merged.chunk(2, -1)
        return torch.cat([h, m], -1)


# ----------------------------------------------------------------------------- patches

def patchify(images: torch.Tensor, p: int) -> torch.Tensor:
    """Non-overlapping p x p patches, flattened: (B, Ch, H, W) -> (B, H/p, W/p, Ch*p*p).

    Raises ValueError when a side is not divisible by p or p exceeds a side.
    """
    if images.dim() != 4:
        raise ValueError(f"patchify expects (B, Ch, H, W), got shape {tuple(images.shape)}")
    B, Ch, H, W = images.shape
    check_patch(H, W, p)
    x = F.unfold(images, kernel_size=p, stride=p)                # (B, Ch*p*p, (H/p)*(W/p))
    return x.transpose(1, 2).reshape(B, H // p, W // p, Ch * p * p)

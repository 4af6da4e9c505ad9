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
from dataclasses import dataclass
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
    path: fewer full-size temporaries than autograd's graph of slices, unbinds and products).
    apply(z, m, paper_output, gate_dim): the gates [u, f, o, c] along `gate_dim` of z (-2 as in
    `lstm_update`, or 0 in the feature-major layout: z (4, C, N), m (C, N))."""

    @staticmethod
    def forward(ctx, z: torch.Tensor, m: torch.Tensor, paper_output: bool, gate_dim: int = -2):
        sig = torch.sigmoid(z.narrow(gate_dim, 0, 3))
        g_c = torch.tanh(z.select(gate_dim, 3))
        g_u, g_f, g_o = sig.unbind(gate_dim)
        m2 = torch.addcmul(g_f * m, g_u, g_c)
        t = torch.tanh(g_o * m2) if paper_output else torch.tanh(m2)
        h2 = t if paper_output else g_o * t
        ctx.paper_output, ctx.gate_dim = paper_output, gate_dim
        ctx.save_for_backward(sig, g_c, m, m2, t)
        return h2, m2

    @staticmethod
    def backward(ctx, dh: torch.Tensor, dm2: torch.Tensor):
        sig, g_c, m, m2, t = ctx.saved_tensors
        gd = ctx.gate_dim
        g_u, g_f, g_o = sig.unbind(gd)
        dt = dh * (1 - t * t)
        if ctx.paper_output:   # h' = tanh(g_o m')
            d_go, dm2 = dt * m2, dm2 + dt * g_o
        else:                 # h' = g_o tanh(m')
            d_go, dm2 = dh * t, dm2 + dt * g_o
        d_sig = torch.stack([dm2 * g_c, dm2 * m, d_go], gd) * sig * (1 - sig)
        dz = torch.cat([d_sig, (dm2 * g_u * (1 - g_c * g_c)).unsqueeze(gd)], gd)
        return dz, dm2 * g_f, None, None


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
                 padded with zero rows, which it is on 1-D and 2-D grids in raster order).
    The kernel uses cells and inverse; pred and runs state the same neighbourhood per step (checked
    by the tests) that `SlotLayout` turns into fixed slot offsets.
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


@dataclass(frozen=True)
class SlotLayout:
    """Where the fused scan keeps the states of a wavefront scan over `grid` (in scan coordinates).

    Cell (i, j) of step t = i + j (a 1-D grid is the 2-D grid (1, L)) owns slot (t + 1) * R + i + 1,
    R = rows + 1, of zero-initialised (features, slots * B) buffers. Its successor along spatial dim k
    owns the slot `-shift[k]` after it (R + 1 along rows, R along columns). A cell writes its h'_k and
    m'_k into its successor's slot (rows of dim k), so every cell finds what it receives, for all k,
    in its own slot: a step's inputs are one slice (one matmul), its outputs one strided view with
    positive strides. A border cell's own slot is never written (it reads zeros); the outputs of
    cells without a successor land on slots no cell owns.

    steps: per step (offset of its first cell in wavefront order, cell count, its first slot);
    own (G,): the slot of every cell in wavefront order; shift (S,); slots: the buffers' length.
    """

    steps: tuple[tuple[int, int, int], ...]
    own: torch.Tensor
    shift: tuple[int, ...]
    slots: int

    @staticmethod
    @lru_cache(maxsize=64)
    def of(grid: tuple[int, ...]) -> "SlotLayout":
        rows, cols = (1, grid[0]) if len(grid) == 1 else grid
        R = rows + 1
        steps, own, off = [], [], 0
        for t in range(rows + cols - 1):
            lo, hi = max(0, t - cols + 1), min(t, rows - 1) + 1
            first = (t + 1) * R + lo + 1
            steps.append((off, hi - lo, first))
            own += range(first, first + hi - lo)
            off += hi - lo
        shift = (-R,) if len(grid) == 1 else (-(R + 1), -R)
        return SlotLayout(tuple(steps), torch.tensor(own, dtype=torch.long), shift, (rows + cols + 2) * R)


def _cells(buf: torch.Tensor, slots: torch.Tensor, B: int) -> torch.Tensor:
    """The columns of the given slots of a (rows, slots * B) buffer: (rows, len(slots) * B)."""
    return buf.reshape(buf.shape[0], -1, B).index_select(1, slots).view(buf.shape[0], -1)


class SpatialScan(torch.autograd.Function):
    """The spatial recurrence of one wavefront layer as one autograd node with a hand-written backward
    (back-propagation through the wavefront steps in reverse).

    forward(h_d (C, G*B): the depth input of every cell (columns: cells in wavefront order, then batch);
    w (F, K): [recurrent weights (S*C) | h_d weights (C) | bias (1)] of the spatial gates, F = 4*S*C rows
    gate-major (4, S, C), gates u, f, o, c, K = (S+1)*C + 1; grid; priority; paper_output)
    -> (K, G*B): per cell [the spatial h it received (priority: produced), h_d, 1], the depth LSTM's input.

    A step's outputs go to its cells' successors through one strided view of a (rows, slots*B) buffer,
    shape (S, C, n*B), strides (C*slots*B - B, slots*B, 1): dim k's rows one slot further per k.
    Feature-major layout: a step's cells and batch are the last, contiguous axis (n*B values in a row),
    so the gate ops run over long contiguous rows, and a step's gates are one (F, K) @ (K, n*B) matmul
    of a slice of the state buffer (`SlotLayout`: received h, h_d and a row of ones in each cell's slot).
    Why one node: per step, autograd would record a dozen small ops and replay each in backward; here a
    step is a few ops on preallocated buffers, the backward's factors that depend on forward values only
    are computed for all cells at once, and the weight gradient is one matmul after the reverse scan.
    """

    @staticmethod
    def forward(ctx, h_d: torch.Tensor, w: torch.Tensor, grid: tuple, priority: bool, paper_output: bool):
        lay = SlotLayout.of(tuple(grid))
        S, d0 = len(lay.shift), lay.shift[0]
        C, GB = h_d.shape
        F, K = w.shape
        B = GB // len(lay.own)
        own, succ = lay.own, [lay.own - d for d in lay.shift]                    # slots (G,) each
        x = h_d.new_zeros(K, lay.slots * B)      # per slot: received h (S*C rows), h_d (C), 1
        x.view(K, lay.slots, B)[S * C:S * C + C].index_copy_(1, own, h_d.view(C, -1, B))
        x[K - 1] = 1.0
        m = h_d.new_zeros(S * C, lay.slots * B)  # received m
        gates = h_d.new_empty(4, S, C, GB)       # after the nonlinearity: sigmoid u, f, o; tanh c
        gates_f = gates.view(F, GB)
        tanh_m = h_d.new_empty(S, C, GB) if not paper_output and any(ctx.needs_input_grad) else None
        SB = lay.slots * B
        keep = any(ctx.needs_input_grad)
        # (the loops are written for few Python-level ops per step: their overhead is most of a step's cost)
        for o, n, s in lay.steps:
            c0, c1 = o * B, (o + n) * B
            shape, at = (S, C, n * B), (s - d0) * B
            torch.mm(w, x[:, s * B:(s + n) * B], out=gates_f[:, c0:c1])
            g = gates[:, :, :, c0:c1]
            g_u, g_f, g_o, g_c = g.unbind(0)
            g[:3].sigmoid_()
            g_c.tanh_()
            m2 = m.as_strided(shape, (C * SB - B, SB, 1), at)                    # to the successors' slots
            h2 = x.as_strided(shape, (C * SB - B, SB, 1), at)
            torch.mul(g_f, m.as_strided(shape, (C * SB, SB, 1), s * B), out=m2)  # received m
            m2.addcmul_(g_u, g_c)
            if paper_output:
                torch.mul(g_o, m2, out=h2).tanh_()
            elif keep:
                t = tanh_m[:, :, c0:c1]
                torch.tanh(m2, out=t)
                torch.mul(g_o, t, out=h2)
            else:
                torch.tanh(m2, out=h2).mul_(g_o)
        x_own = _cells(x, own, B)                                               # (K, G*B): received h, h_d, 1
        h_out = (torch.stack([_cells(x[k * C:(k + 1) * C], succ[k], B) for k in range(S)])
                 if (priority or paper_output) else None)                         # (S, C, G*B) produced h'
        if keep:
            m_out = torch.stack([_cells(m[k * C:(k + 1) * C], succ[k], B) for k in range(S)])
            ctx.grid, ctx.priority, ctx.paper_output = tuple(grid), priority, paper_output
            ctx.save_for_backward(w, x_own, _cells(m, own, B), m_out, gates, h_out if paper_output else tanh_m)
        if priority:
            return torch.cat([h_out.view(S * C, GB), x_own[S * C:]])
        return x_own

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, d_out: torch.Tensor):
        w, x_own, m_in, m_out, gates, tanh_out = ctx.saved_tensors
        lay = SlotLayout.of(ctx.grid)
        S, d0 = len(lay.shift), lay.shift[0]
        F, K = w.shape
        _, C, GB = gates.shape[0], gates.shape[2], gates.shape[3]
        B = GB // len(lay.own)
        own, succ = lay.own, [lay.own - d for d in lay.shift]
        # factors of forward values only, for all cells at once; per cell then
        # dm' += dh' * a;  dz_{u,f,c} = dm' * p_{u,f,c};  dz_o = dh' * q   (pre-activation gradients)
        dsig = gates[:3] * (1 - gates[:3])
        g_u, g_f, g_o, g_c = gates.unbind(0)
        one_t2 = 1 - tanh_out * tanh_out
        a = g_o * one_t2
        q = (m_out * one_t2 if ctx.paper_output else tanh_out) * dsig[2]
        p = torch.stack([g_c * dsig[0], m_in.view(S, C, GB) * dsig[1], torch.zeros_like(g_c),
                         g_u * (1 - g_c * g_c)])
        d_x = x_own.new_zeros(K - 1, lay.slots * B)    # gradients of what the slots hold (h, h_d)
        d_m = x_own.new_zeros(S * C, lay.slots * B)
        d_seen = d_out[:S * C]
        d_x3, d_seen3 = d_x.view(K - 1, lay.slots, B), d_seen.reshape(S * C, -1, B)
        if ctx.priority:     # of the produced h', kept at the successors' slots
            for k in range(S):
                d_x3[k * C:(k + 1) * C].index_add_(1, succ[k], d_seen3[k * C:(k + 1) * C])
        else:                # of the received h, in each cell's own slot
            d_x3[:S * C].index_copy_(1, own, d_seen3)
        dz = torch.empty_like(gates)
        dz_f = dz.view(F, GB)
        w_t = w[:, :K - 1].t()
        SB = lay.slots * B
        for o, n, s in reversed(lay.steps):
            c0, c1 = o * B, (o + n) * B
            shape, at = (S, C, n * B), (s - d0) * B
            dh = d_x.as_strided(shape, (C * SB - B, SB, 1), at)                 # of the produced h', m'
            dm = d_m.as_strided(shape, (C * SB - B, SB, 1), at)
            dm.addcmul_(dh, a[:, :, c0:c1])
            z = dz[:, :, :, c0:c1]
            torch.mul(dm.unsqueeze(0), p[:, :, :, c0:c1], out=z)
            torch.mul(dh, q[:, :, c0:c1], out=z[2])
            d_x[:, s * B:(s + n) * B].addmm_(w_t, dz_f[:, c0:c1])
            d_m.as_strided(shape, (C * SB, SB, 1), s * B).addcmul_(dm, g_f[:, :, c0:c1])
        d_hd = d_out[S * C:S * C + C] + _cells(d_x[S * C:], own, B)
        return d_hd, dz_f @ x_own.t(), None, None, None


def layer_wavefront(block: GridBlock, h: torch.Tensor, m: torch.Tensor, grid: tuple[int, ...],
                    flip: tuple[int, ...] = ()) -> tuple[torch.Tensor, torch.Tensor]:
    """One wavefront layer in the feature-major layout: h, m (C, G, B), cells in raster order ->
    (h_d', m_d') (C, G, B), scanned from the corner given by `flip` (grid dims, 0-based). The spatial
    recurrence is `SpatialScan`; the depth LSTM, which only goes up, runs for all cells at once after it."""
    C, G, B = h.shape
    S = len(grid)
    cells, _, inverse, _ = wavefront_plan(tuple(grid), tuple(flip))
    order = torch.cat(cells)
    hd = h.index_select(1, order).view(C, G * B)
    md = m.index_select(1, order).view(C, G * B)
    # spatial weights with gate-major rows (4, S, C), then the bias column
    w = block.w_sp.reshape(S, 4, C, (S + 1) * C).transpose(0, 1).reshape(4 * S * C, (S + 1) * C)
    w = torch.cat([w, block.b_sp.transpose(0, 1).reshape(4 * S * C, 1)], 1)
    x = SpatialScan.apply(hd, w, tuple(grid), block.priority, block.cell_output == "seed")    # (K, G*B)
    zd = torch.cat([block.w_d, block.b_d.reshape(4 * C, 1)], 1) @ x                     # depth gates (4C, G*B)
    hd2, md2 = FusedLSTMUpdate.apply(zd.view(4, C, G * B), md, block.cell_output == "seed", 0)
    out = torch.stack([hd2, md2]).view(2, C, G, B).index_select(2, inverse)
    return out[0], out[1]


def scan_wavefront(block: GridBlock, h_d: torch.Tensor, m_d: torch.Tensor, flip: tuple[int, ...] = ()
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Wavefront kernel: all cells with the same index sum in one batched op (sum(grid) - S + 1 steps).

    Same contract as `scan_cells`: h_d, m_d (B, *grid, C) -> (h_d', m_d') (B, *grid, C), scanned
    from the corner given by `flip` (grid dims, 0-based); `layer_wavefront` in the (C, G, B) layout.
    """
    B, *grid, C = h_d.shape
    h, m = layer_wavefront(block, to_feature_major(h_d), to_feature_major(m_d), tuple(grid), flip)
    return from_feature_major(h, grid), from_feature_major(m, grid)


def to_feature_major(x: torch.Tensor) -> torch.Tensor:
    """(B, *grid, C) -> (C, G, B) contiguous."""
    B, C = x.shape[0], x.shape[-1]
    return x.reshape(B, -1, C).permute(2, 1, 0).contiguous()


def from_feature_major(x: torch.Tensor, grid) -> torch.Tensor:
    """(C, G, B) -> (B, *grid, C)."""
    C, G, B = x.shape
    return x.permute(2, 1, 0).reshape(B, *grid, C)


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
        if cfg.kernel == "wavefront" and cfg.multidir == "sequential":
            return self._sequential_wavefront(h)
        m = torch.zeros_like(h)
        for layer in range(cfg.layers):
            if cfg.multidir == "sequential":
                h, m = directed_scan(self._block(layer, 0), h, m, self.flips[layer % len(self.flips)], cfg.kernel)
                continue
            if cfg.kernel == "wavefront":   # the input converted to the feature-major layout once for all scans
                grid = tuple(h.shape[1:-1])
                hf, mf = to_feature_major(h), to_feature_major(m)
                outs = [layer_wavefront(self._block(layer, d), hf, mf, grid, tuple(a - 1 for a in flip))
                        for d, flip in enumerate(self.flips)]
                cat = from_feature_major(torch.cat([o[0] for o in outs] + [o[1] for o in outs]), grid)
            else:
                outs = [directed_scan(self._block(layer, d), h, m, flip, cfg.kernel) for d, flip in enumerate(self.flips)]
                cat = torch.cat([torch.cat([o[0] for o in outs], -1), torch.cat([o[1] for o in outs], -1)], -1)
            if layer == cfg.layers - 1:
                return cat
            merged = self.merge[0 if cfg.tie_depth else layer](cat)
            h, m = merged.chunk(2, -1)
        return torch.cat([h, m], -1)

    def _sequential_wavefront(self, h: torch.Tensor) -> torch.Tensor:
        """The sequential layers in the feature-major (C, G, B) layout throughout (one conversion each way)."""
        grid = tuple(h.shape[1:-1])
        h = to_feature_major(h)
        m = torch.zeros_like(h)
        for layer in range(self.cfg.layers):
            flip = tuple(d - 1 for d in self.flips[layer % len(self.flips)])
            h, m = layer_wavefront(self._block(layer, 0), h, m, grid, flip)
        return from_feature_major(torch.cat([h, m]), grid)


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

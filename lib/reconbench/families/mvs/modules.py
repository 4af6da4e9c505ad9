"""Building blocks of the learned MVS models (pure PyTorch, CPU friendly).

Conventions: intrinsics K at the resolution of the tensor they go with, pixel centres at integer
coordinates (OpenCV; resizing by s maps c -> (c + 0.5) s - 0.5); extrinsics E are 4x4
world-to-camera; depth is z-depth. View 0 of every sample is the reference.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
import torch
from torch import nn
import torch.nn.functional as F


class MVSInputError(ValueError):
    """A sample cannot be used (bad cameras, depth range, images); the message names the sample."""


# ----------------------------------------------------------------------------- input checks

def check_shapes(images, intrinsics, extrinsics, depth_min, depth_max) -> None:
    """Raise ValueError unless images (B,V,3,H,W), intrinsics (B,V,3,3), extrinsics (B,V,4,4),
    depth_min and depth_max (B,), with V >= 2."""
    if images.dim() != 5 or images.shape[2] != 3:
        raise ValueError(f"images must be (B,V,3,H,W), got {tuple(images.shape)}")
    B, V = images.shape[:2]
    if V < 2:
        raise ValueError(f"need the reference and at least one source view, got V={V}")
    for name, t, shape in (("intrinsics", intrinsics, (B, V, 3, 3)), ("extrinsics", extrinsics, (B, V, 4, 4)),
                           ("depth_min", depth_min, (B,)), ("depth_max", depth_max, (B,))):
        if tuple(t.shape) != shape:
            raise ValueError(f"{name} must be {shape} to match images {tuple(images.shape)}, got {tuple(t.shape)}")


def sample_names(arrays, n: int) -> list[str]:
    """'<scene>/view<ref>' per sample where the arrays carry scene and ref_view, else 'sample <i>'."""
    get = (lambda k: arrays.get(k)) if isinstance(arrays, dict) else (lambda k: getattr(arrays, k, None))
    scene, ref = get("scene"), get("ref_view")
    if scene is None or ref is None:
        return [f"sample {i}" for i in range(n)]
    return [f"{scene[i]}/view{ref[i]}" for i in range(n)]


def source_overlap(K: np.ndarray, E: np.ndarray, H: int, W: int, depths: Sequence[float], grid: int = 16) -> np.ndarray:
    """Share (V-1,) of a grid x grid lattice of reference pixels that, placed at any of `depths`,
    project in front of and inside each source view. K (V,3,3), E (V,4,4)."""
    u, v = np.meshgrid(np.linspace(0, W - 1, grid), np.linspace(0, H - 1, grid))
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)])                      # (3, P)
    rays = np.linalg.inv(K[0].astype(np.float64)) @ pix                          # camera-frame rays, z = 1
    E0inv = np.linalg.inv(E[0].astype(np.float64))
    seen = np.zeros((len(K) - 1, pix.shape[1]), bool)
    for d in depths:
        Xw = E0inv[:3, :3] @ (rays * d) + E0inv[:3, 3:4]
        for j in range(1, len(K)):
            Xc = E[j, :3, :3].astype(np.float64) @ Xw + E[j, :3, 3:4]
            z = Xc[2]
            with np.errstate(divide="ignore", invalid="ignore"):
                p = (K[j].astype(np.float64) @ Xc)[:2] / z
            seen[j - 1] |= (z > 1e-9) & (p[0] >= -0.5) & (p[0] <= W - 0.5) & (p[1] >= -0.5) & (p[1] <= H - 0.5)
    return seen.mean(axis=1)


def check_sample(images: np.ndarray, K: np.ndarray, E: np.ndarray, depth_min: float, depth_max: float,
                 name: str = "sample") -> None:
    """Raise MVSInputError naming `name` and the fix if one sample (images (V,3,H,W), K (V,3,3),
    E (V,4,4)) cannot give a meaningful depth map."""
    V, _, H, W = images.shape
    if not (np.isfinite(depth_min) and np.isfinite(depth_max) and 0 < depth_min < depth_max):
        raise MVSInputError(f"{name}: depth range [{depth_min}, {depth_max}] is empty, inverted or not positive; "
                            f"it must satisfy 0 < depth_min < depth_max (check the sparse points / scene bounds)")
    for j in range(V):
        if not (K[j, 0, 0] > 0 and K[j, 1, 1] > 0):
            raise MVSInputError(f"{name}: view {j} has a non-positive focal length (fx={K[j, 0, 0]}, "
                                f"fy={K[j, 1, 1]}); fix its camera")
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(E))):
        raise MVSInputError(f"{name}: a camera has non-finite intrinsics or extrinsics")
    if not np.all(np.isfinite(images)):
        raise MVSInputError(f"{name}: an image holds NaN or inf values")
    for j in range(V):
        if float(np.max(images[j])) <= 1e-6:
            raise MVSInputError(f"{name}: view {j} is an all-black image; drop it or re-export the image")
    overlap = source_overlap(K, E, H, W, np.linspace(depth_min, depth_max, 5))
    for j, o in enumerate(overlap, start=1):
        if o == 0.0:
            raise MVSInputError(f"{name}: source view {j} does not overlap the reference view anywhere in the depth "
                                f"range [{depth_min:g}, {depth_max:g}]; choose other source views")


# ----------------------------------------------------------------------------- geometry

def plane_hypotheses(depth_min: torch.Tensor, depth_max: torch.Tensor, D: int, h: int, w: int) -> torch.Tensor:
    """(B,D,h,w) fronto-parallel planes uniform in depth from depth_min (B,) to depth_max (B,)."""
    steps = torch.linspace(0, 1, D, dtype=depth_min.dtype, device=depth_min.device)
    d = depth_min[:, None] + (depth_max - depth_min)[:, None] * steps[None]     # (B,D)
    return d[:, :, None, None].expand(-1, -1, h, w)


def inverse_depth_hypotheses(depth_min: torch.Tensor, depth_max: torch.Tensor, D: int, h: int, w: int) -> torch.Tensor:
    """(B,D,h,w) fronto-parallel planes uniform in inverse depth (R-MVSNet's sampling for deep scenes):
    1/d_k = 1/depth_min + k/(D-1) (1/depth_max - 1/depth_min), k = 0..D-1, so depth increases along D
    and the planes crowd near the camera, where a plane step moves the projection most."""
    steps = torch.linspace(0, 1, D, dtype=depth_min.dtype, device=depth_min.device)
    inv = 1 / depth_min[:, None] + (1 / depth_max - 1 / depth_min)[:, None] * steps[None]   # (B,D)
    return (1 / inv)[:, :, None, None].expand(-1, -1, h, w)


def range_hypotheses(center: torch.Tensor, interval: torch.Tensor, D: int,
                     depth_min: torch.Tensor, depth_max: torch.Tensor) -> torch.Tensor:
    """(B,D,h,w) per-pixel hypotheses spaced `interval` (B,) around `center` (B,h,w), the window
    shifted (not cut) to stay inside [depth_min, depth_max] where it fits."""
    half = (D - 1) / 2 * interval[:, None, None]
    lo = depth_min[:, None, None].expand_as(center)
    hi = (depth_max - (D - 1) * interval)[:, None, None].expand_as(center)
    start = torch.minimum(torch.maximum(center - half, lo), torch.maximum(hi, lo))
    k = torch.arange(D, dtype=center.dtype, device=center.device)
    return start[:, None] + k[None, :, None, None] * interval[:, None, None, None]


def projection(K: torch.Tensor, E: torch.Tensor) -> torch.Tensor:
    """(...,4,4) P = [[K, 0], [0, 1]] @ E: world point -> (d u, d v, d, 1)."""
    P = E.clone()
    P[..., :3, :4] = K @ E[..., :3, :4]
    return P


def homography_warp(src: torch.Tensor, K_ref: torch.Tensor, E_ref: torch.Tensor, K_src: torch.Tensor,
                    E_src: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """Sample source features at the reference pixels placed at each depth hypothesis.

    src (B,C,h,w); K (B,3,3) and E (B,4,4) for reference and source at (h, w); depth (B,D,h,w)
    z-depths in the reference camera (fronto-parallel planes when constant over h, w).
    Returns (B,C,D,h,w); zero where the point falls behind or outside the source view.
    """
    B, C, h, w = src.shape
    D = depth.shape[1]
    T = projection(K_src, E_src) @ torch.linalg.inv(projection(K_ref, E_ref))    # (B,4,4)
    rot, trans = T[:, :3, :3], T[:, :3, 3]
    v, u = torch.meshgrid(torch.arange(h, dtype=src.dtype, device=src.device),
                          torch.arange(w, dtype=src.dtype, device=src.device), indexing="ij")
    pix = torch.stack([u.reshape(-1), v.reshape(-1), torch.ones(h * w, dtype=src.dtype, device=src.device)])
    ray = rot @ pix                                                              # (B,3,hw)
    pts = ray[:, :, None, :] * depth.reshape(B, 1, D, h * w) + trans[:, :, None, None]   # (B,3,D,hw)
    z = pts[:, 2]
    safe_z = torch.where(z > 1e-6, z, torch.ones_like(z))
    gx = pts[:, 0] / safe_z / ((w - 1) / 2 if w > 1 else 1.0) - 1
    gy = pts[:, 1] / safe_z / ((h - 1) / 2 if h > 1 else 1.0) - 1
    behind = z <= 1e-6
    gx = torch.where(behind, torch.full_like(gx, -3.0), gx)
    grid = torch.stack([gx, gy], dim=-1).reshape(B, D * h, w, 2)
    out = F.grid_sample(src, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out.reshape(B, C, D, h, w)


def variance_cost_volume(feats: torch.Tensor, K: torch.Tensor, E: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """MVSNet's variance cost: per channel, Var over views of (reference, warped sources).

    feats (B,V,C,h,w); K (B,V,3,3) at (h,w); E (B,V,4,4); depth (B,D,h,w) -> (B,C,D,h,w).
    Accumulates sum and sum of squares one source view at a time (in place when not training).
    """
    B, V, C, h, w = feats.shape
    D = depth.shape[1]
    ref = feats[:, 0].unsqueeze(2).expand(B, C, D, h, w)
    total, total_sq = ref.clone(), ref.pow(2)
    grad = torch.is_grad_enabled()
    for j in range(1, V):
        warped = homography_warp(feats[:, j], K[:, 0], E[:, 0], K[:, j], E[:, j], depth)
        if grad:
            total, total_sq = total + warped, total_sq + warped.pow(2)
        else:
            total.add_(warped)
            total_sq.add_(warped.pow_(2))
        del warped
    if grad:
        mean = total / V
        return total_sq / V - mean.pow(2)
    return total_sq.div_(V).sub_(total.div_(V).pow_(2))   # in place: two volumes alive, not four


def variance_cost_slice(feats: torch.Tensor, K: torch.Tensor, E: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """One depth slice of the variance cost: depth (B,h,w) -> (B,C,h,w) (R-MVSNet's sequential cost)."""
    return variance_cost_volume(feats, K, E, depth[:, None]).squeeze(2)


def upsample(x: torch.Tensor, H: int, W: int) -> torch.Tensor:
    """(B,h,w) -> (B,H,W) bilinear (pixel-centre aligned)."""
    if x.shape[-2:] == (H, W):
        return x
    return F.interpolate(x[:, None], size=(H, W), mode="bilinear", align_corners=False)[:, 0]


# ----------------------------------------------------------------------------- depth from probabilities

def soft_argmin(prob: torch.Tensor, hyp: torch.Tensor) -> torch.Tensor:
    """Expected depth sum_d p_d * d_d: prob (B,D,h,w) (softmax over D), hyp (B,D,h,w) -> (B,h,w)."""
    return (prob * hyp).sum(dim=1)


def local_expectation(prob: torch.Tensor, hyp: torch.Tensor, center: torch.Tensor, radius: int) -> torch.Tensor:
    """Expected depth over the hypotheses center-radius .. center+radius (clipped to [0, D), the
    probabilities renormalised over that window): sub-hypothesis depth around a winner-take-all index.

    prob, hyp (B,D,h,w); center (B,h,w) long -> (B,h,w). radius 0 is plain winner-take-all.
    """
    D = prob.shape[1]
    offsets = torch.arange(-radius, radius + 1, device=prob.device)[None, :, None, None]
    idx = center[:, None] + offsets                                   # (B,2r+1,h,w)
    inside = (idx >= 0) & (idx < D)
    idx = idx.clamp(0, D - 1)
    p = torch.gather(prob, 1, idx) * inside
    return (p * torch.gather(hyp, 1, idx)).sum(1) / p.sum(1).clamp(min=1e-12)


def probability_mass(prob: torch.Tensor, window: int = 4, center: torch.Tensor | None = None) -> torch.Tensor:
    """MVSNet's confidence: the probability summed over `window` hypotheses around the estimate.

    prob (B,D,h,w); center (B,h,w) hypothesis index of the estimate (default: the expected index).
    The window [floor(c) - window/2 + 1, floor(c) + window/2] is shifted to fit inside [0, D).
    Returns (B,h,w) in [0, 1].
    """
    B, D, h, w = prob.shape
    window = min(window, D)
    if center is None:
        center = (prob * torch.arange(D, dtype=prob.dtype, device=prob.device)[None, :, None, None]).sum(1)
    lo = (center.floor().long() - (window // 2 - 1)).clamp(0, D - window)
    cs = torch.cat([torch.zeros_like(prob[:, :1]), prob.cumsum(dim=1)], dim=1)  # (B,D+1,h,w)
    mass = torch.gather(cs, 1, (lo + window)[:, None]) - torch.gather(cs, 1, lo[:, None])
    return mass[:, 0].clamp(0, 1)


# ----------------------------------------------------------------------------- networks

class _OneDNNConv:
    """Mixin: on CPU float32 call oneDNN (mkldnn) convolution directly. PyTorch's own dispatch
    picks a much slower reference kernel for batch-1 inputs whose N*C*dim0*dim1 is small (e.g. a
    cascade stage with 4 hypotheses, ~30x slower); the result is the same convolution (tested
    against F.conv2d/conv3d) and autograd works through it."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (x.device.type == "cpu" and x.dtype == torch.float32 and self.padding_mode == "zeros"
                and torch.backends.mkldnn.is_available() and isinstance(self.padding, tuple)):
            return torch.ops.aten.mkldnn_convolution(x.contiguous(), self.weight, self.bias, list(self.padding),
                                                     list(self.stride), list(self.dilation), self.groups)
        return super().forward(x)


class Conv2d(_OneDNNConv, nn.Conv2d):
    pass


class Conv3d(_OneDNNConv, nn.Conv3d):
    pass


def _gn(c: int) -> nn.GroupNorm:
    """Group norm with 4 channels per group: no batch statistics, so a sample's prediction does
    not depend on its batch and train/eval behave alike."""
    return nn.GroupNorm(max(1, c // 4), c)


def conv2d(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(Conv2d(cin, cout, k, stride, k // 2, bias=False), _gn(cout), nn.ReLU(inplace=True))


def conv3d(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(Conv3d(cin, cout, 3, stride, 1, bias=False), _gn(cout), nn.ReLU(inplace=True))


class FeatureNet(nn.Module):
    """MVSNet's 2D feature tower: 8 conv layers, stride 2 at the 3rd and 6th -> 1/4 resolution.

    (N,3,H,W) -> (N,out,H/s,W/s), s = 4 (MVSNet), 2 or 1 (`scale`: the cost volume's resolution
    divisor; 1 or 2 only to compare memory at a finer cost volume) for H, W divisible by s.
    """

    def __init__(self, base: int = 8, out: int = 16, scale: int = 4):
        super().__init__()
        if scale not in (1, 2, 4):
            raise ValueError(f"feature scale must be 1, 2 or 4, got {scale}")
        b = base
        s3, s6 = (2 if scale >= 2 else 1), (2 if scale == 4 else 1)
        self.net = nn.Sequential(
            conv2d(3, b), conv2d(b, b),
            conv2d(b, 2 * b, 5, s3), conv2d(2 * b, 2 * b), conv2d(2 * b, 2 * b),
            conv2d(2 * b, 4 * b, 5, s6), conv2d(4 * b, 4 * b),
            Conv2d(4 * b, out, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class FPNFeatures(nn.Module):
    """CasMVSNet's feature pyramid: features at 1/4, 1/2 and full resolution (coarse to fine) with
    4*base, 2*base, base channels; `stages` of them are returned. (N,3,H,W) -> list of (N,C_s,h_s,w_s)."""

    def __init__(self, base: int = 8, stages: int = 3):
        super().__init__()
        b = base
        self.stages = stages
        self.enc0 = nn.Sequential(conv2d(3, b), conv2d(b, b))
        self.enc1 = nn.Sequential(conv2d(b, 2 * b, 5, 2), conv2d(2 * b, 2 * b))
        self.enc2 = nn.Sequential(conv2d(2 * b, 4 * b, 5, 2), conv2d(4 * b, 4 * b))
        self.lat1 = Conv2d(2 * b, 4 * b, 1)
        self.lat0 = Conv2d(b, 4 * b, 1)
        self.out = nn.ModuleList([Conv2d(4 * b, 4 * b, 1), Conv2d(4 * b, 2 * b, 3, padding=1),
                                  Conv2d(4 * b, b, 3, padding=1)][:stages])
        self.out_channels = [4 * b, 2 * b, b][:stages]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        c0 = self.enc0(x)
        c1 = self.enc1(c0)
        c2 = self.enc2(c1)
        outs = [self.out[0](c2)]
        inner = c2
        for s, lat in ((1, self.lat1(c1)), (2, self.lat0(c0)))[: self.stages - 1]:
            inner = F.interpolate(inner, size=lat.shape[-2:], mode="nearest") + lat
            outs.append(self.out[s](inner))
        return outs


class CostRegNet3D(nn.Module):
    """MVSNet's 3D U-Net (three levels of stride-2 convs, skip additions): cost (B,C,D,h,w) ->
    logits (B,D,h,w). Decoder upsamples to each skip's size, so no size needs to divide by 8."""

    def __init__(self, cin: int, base: int = 8):
        super().__init__()
        b = base
        self.c0 = conv3d(cin, b)
        self.c1, self.c2 = conv3d(b, 2 * b, 2), conv3d(2 * b, 2 * b)
        self.c3, self.c4 = conv3d(2 * b, 4 * b, 2), conv3d(4 * b, 4 * b)
        self.c5, self.c6 = conv3d(4 * b, 8 * b, 2), conv3d(8 * b, 8 * b)
        self.u4, self.u2, self.u0 = conv3d(8 * b, 4 * b), conv3d(4 * b, 2 * b), conv3d(2 * b, b)
        self.prob = Conv3d(b, 1, 3, 1, 1)

    @staticmethod
    def _up(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, size=like.shape[-3:], mode="trilinear", align_corners=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x0 = self.c0(x)
        x2 = self.c2(self.c1(x0))
        x4 = self.c4(self.c3(x2))
        x6 = self.c6(self.c5(x4))
        x = x4 + self.u4(self._up(x6, x4))
        x = x2 + self.u2(self._up(x, x2))
        x = x0 + self.u0(self._up(x, x0))
        return self.prob(x).squeeze(1)


class RefineNet(nn.Module):
    """MVSNet's depth-residual network: (image (B,3,H,W), depth (B,H,W)) -> refined depth (B,H,W).

    Depth enters normalised to [0, 1] over the sample's range and the residual is scaled back, so
    the net is scale-free; the last layer starts at zero, so refinement starts as the identity.
    """

    def __init__(self, channels: int = 16):
        super().__init__()
        c = channels
        self.net = nn.Sequential(conv2d(4, c), conv2d(c, c), conv2d(c, c), Conv2d(c, 1, 3, 1, 1))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, image: torch.Tensor, depth: torch.Tensor, depth_min: torch.Tensor,
                depth_max: torch.Tensor) -> torch.Tensor:
        span = (depth_max - depth_min)[:, None, None]
        dn = (depth - depth_min[:, None, None]) / span
        res = self.net(torch.cat([image, dn[:, None]], dim=1))[:, 0]
        return depth + res * span


class ConvGRUCell(nn.Module):
    """Convolutional GRU: x (B,cin,h,w), state (B,hid,h,w) -> new state (B,hid,h,w)."""

    def __init__(self, cin: int, hidden: int, k: int = 3):
        super().__init__()
        self.hidden = hidden
        self.gates = Conv2d(cin + hidden, 2 * hidden, k, padding=k // 2)
        self.cand = Conv2d(cin + hidden, hidden, k, padding=k // 2)

    def forward(self, x: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        if state is None:
            state = x.new_zeros(x.shape[0], self.hidden, *x.shape[-2:])
        r, z = torch.sigmoid(self.gates(torch.cat([x, state], 1))).chunk(2, dim=1)
        cand = torch.tanh(self.cand(torch.cat([x, r * state], 1)))
        return (1 - z) * state + z * cand


class GRURegularizer(nn.Module):
    """R-MVSNet's recurrent regularisation: stacked conv-GRUs swept along depth, one cost slice at a
    time. Iterable of D slices (B,C,h,w) -> logits (B,D,h,w).

    pre_conv: a 2D conv (cin -> channels[0], as the paper's 32 -> 16 reduction) on each slice before
    the first GRU; negate: the GRUs see -C, so a low variance (a good match) is a large input, as in
    the paper (the softmax then reads large as likely)."""

    def __init__(self, cin: int, channels: Sequence[int] = (16, 4, 2), pre_conv: bool = False, negate: bool = False):
        super().__init__()
        self.pre = Conv2d(cin, channels[0], 3, padding=1) if pre_conv else None
        self.negate = negate
        ins = [channels[0] if pre_conv else cin, *channels[:-1]]
        self.cells = nn.ModuleList(ConvGRUCell(i, o) for i, o in zip(ins, channels))
        self.head = Conv2d(channels[-1], 1, 3, padding=1)

    def forward(self, slices: Iterable[torch.Tensor]) -> torch.Tensor:
        states: list[torch.Tensor | None] = [None] * len(self.cells)
        logits = []
        for cost in slices:
            x = -cost if self.negate else cost
            if self.pre is not None:
                x = self.pre(x)
            for i, cell in enumerate(self.cells):
                states[i] = x = cell(x, states[i])
            logits.append(self.head(x))
        return torch.cat(logits, dim=1)


class UNetFeatures(nn.Module):
    """R-MVSNet's 2D U-Net feature net (`UNetDS2GN` in the authors' code): a group-normed U-Net at full
    resolution (4 stride-2 levels down to 1/16, transposed convs up, skips concatenated), then two
    stride-2 5x5 convs to 1/4 resolution. (N,3,H,W) -> (N,out,H/4,W/4), H and W divisible by 16."""

    levels = 4

    def __init__(self, base: int = 8, out: int = 16):
        super().__init__()
        b = base
        w = [b * 2 ** i for i in range(self.levels + 1)]                    # b, 2b, 4b, 8b, 16b
        self.skip0 = nn.Sequential(conv2d(3, b), conv2d(b, b))
        # every level's stride-2 conv reads the previous level's input, the first one the image
        # (the authors' 2dconv1_0 .. 2dconv4_0 chain), two convs per level form its skip
        self.down = nn.ModuleList(conv2d(3 if i == 0 else w[i], w[i + 1], 3, 2) for i in range(self.levels))
        self.enc = nn.ModuleList(nn.Sequential(conv2d(w[i], w[i]), conv2d(w[i], w[i]))
                                 for i in range(1, self.levels + 1))
        self.up = nn.ModuleList(nn.Sequential(nn.ConvTranspose2d(w[i + 1], w[i], 3, 2, 1, output_padding=1, bias=False),
                                              _gn(w[i]), nn.ReLU(inplace=True)) for i in range(self.levels))
        self.dec = nn.ModuleList(nn.Sequential(conv2d(2 * w[i], w[i]), conv2d(w[i], w[i])) for i in range(self.levels))
        self.tail = nn.Sequential(conv2d(b, 2 * b, 5, 2), conv2d(2 * b, 2 * b), conv2d(2 * b, 2 * b),
                                  conv2d(2 * b, 4 * b, 5, 2), conv2d(4 * b, 4 * b), Conv2d(4 * b, out, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-2] % 16 or x.shape[-1] % 16:
            raise ValueError(f"UNetFeatures needs H and W divisible by 16, got {tuple(x.shape[-2:])}")
        skips, y = [self.skip0(x)], x
        for i in range(self.levels):
            y = self.down[i](y)
            skips.append(self.enc[i](y))       # skips[i + 1] at 1 / 2^(i+1)
        y = skips.pop()                        # the bottom level (1/16)
        for i in reversed(range(self.levels)):
            y = self.dec[i](torch.cat([self.up[i](y), skips[i]], dim=1))
        return self.tail(y)


# ----------------------------------------------------------------------------- variational refinement

def zncc_cost(a: torch.Tensor, b: torch.Tensor, valid: torch.Tensor, window: int = 3, eps: float = 1e-4) -> torch.Tensor:
    """1 - ZNCC of grey images a, b (B,1,H,W) over `window` x `window` patches -> (B,1,H,W) in [0, 2];
    pixels where `valid` (B,1,H,W) is 0 (the source does not see them) cost 1, what uncorrelated
    patches cost, so pushing a pixel out of a source's view gains nothing."""
    pool = lambda t: F.avg_pool2d(t, window, 1, window // 2, count_include_pad=False)
    ma, mb = pool(a), pool(b)
    cov = pool(a * b) - ma * mb
    va, vb = (pool(a * a) - ma ** 2).clamp(min=0), (pool(b * b) - mb ** 2).clamp(min=0)
    return (1 - cov / torch.sqrt((va + eps) * (vb + eps))) * valid + (1 - valid)


def warp_source_image(src: torch.Tensor, K_ref: torch.Tensor, E_ref: torch.Tensor, K_src: torch.Tensor,
                      E_src: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A source image (B,C,H,W) resampled at the reference pixels placed at `depth` (B,H,W) -> warped
    (B,C,H,W) and its validity (B,1,H,W) (inside the source and in front of it); differentiable in depth."""
    ones = torch.ones_like(src[:, :1])
    out = homography_warp(torch.cat([src, ones], 1), K_ref, E_ref, K_src, E_src, depth[:, None])[:, :, 0]
    return out[:, :-1], (out[:, -1:] > 0.999).to(src.dtype)


def variational_energy(depth: torch.Tensor, images: torch.Tensor, K: torch.Tensor, E: torch.Tensor,
                       span: torch.Tensor, smooth_weight: float, sigma_color: float) -> torch.Tensor:
    """R-MVSNet's refinement energy of a reference depth map, per sample -> (B,):

        E = mean_p sum_i (1 - ZNCC(I_ref, I_i->ref))(p)                       photometric, sources i
          + smooth_weight * mean_{p~q} w_pq ((d_p - d_q) / span)^2           bilateral smoothness

    with w_pq = exp(-|I_p - I_q|_1 / sigma_color) over 4-neighbours, I_i->ref the source warped into
    the reference through the depth map. depth (B,H,W); images (B,V,3,H,W); K, E (B,V,...) at (H,W);
    span (B,) the depth range, so the weights do not depend on the scene's scale."""
    grey = images.mean(dim=2, keepdim=True)                                     # (B,V,1,H,W)
    photo = depth.new_zeros(depth.shape[0])
    for j in range(1, images.shape[1]):
        warped, valid = warp_source_image(grey[:, j], K[:, 0], E[:, 0], K[:, j], E[:, j], depth)
        photo = photo + zncc_cost(grey[:, 0], warped, valid).mean(dim=(1, 2, 3))
    ref = images[:, 0]
    dn = depth / span[:, None, None]
    smooth = depth.new_zeros(depth.shape[0])
    for dim in (-1, -2):
        dd = dn.diff(dim=dim)
        w = torch.exp(-ref.diff(dim=dim).abs().sum(1) / sigma_color)
        smooth = smooth + (w * dd ** 2).mean(dim=(1, 2))
    return photo + smooth_weight * smooth


def variational_refine(depth: torch.Tensor, images: torch.Tensor, K: torch.Tensor, E: torch.Tensor,
                       depth_min: torch.Tensor, depth_max: torch.Tensor, iters: int = 10, lr: float = 0.001,
                       smooth_weight: float = 1000.0, sigma_color: float = 1.0
                       ) -> tuple[torch.Tensor, list[float]]:
    """R-MVSNet's variational refinement, simply: the depth map (B,H,W) itself optimised with Adam for
    `iters` steps on `variational_energy` (lr in units of the depth range), clamped to the sample's
    range; no learned weights. Runs with gradients even under no_grad; the result is detached.
    Returns (refined depth (B,H,W), the summed energy before each step and after the last)."""
    span = (depth_max - depth_min).detach()
    x = (depth.detach() / span[:, None, None]).clone().requires_grad_(True)   # depth in units of the range
    opt = torch.optim.Adam([x], lr=lr)
    lo, hi = (depth_min / span)[:, None, None], (depth_max / span)[:, None, None]
    energies = []
    with torch.enable_grad():
        for _ in range(iters):
            opt.zero_grad()
            e = variational_energy(x * span[:, None, None], images, K, E, span, smooth_weight, sigma_color).sum()
            energies.append(float(e.detach()))
            e.backward()
            opt.step()
            with torch.no_grad():
                x.copy_(torch.minimum(torch.maximum(x, lo), hi))
        energies.append(float(variational_energy(x.detach() * span[:, None, None], images, K, E, span, smooth_weight,
                                                 sigma_color).sum()))
    return (x * span[:, None, None]).detach(), energies

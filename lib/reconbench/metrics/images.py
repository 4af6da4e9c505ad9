"""Image metrics on [0, 1] images: PSNR and SSIM (11-px Gaussian window), per image then mean.

With x the prediction, y the target, both (H, W, C) in [0, data_range]:

    PSNR = 10 log10(data_range^2 / MSE),  MSE = mean over pixels and channels of (x - y)^2
           (+inf for identical images).

    SSIM = mean over the valid window positions and channels of
           ((2 mu_x mu_y + c1)(2 s_xy + c2)) / ((mu_x^2 + mu_y^2 + c1)(s_x^2 + s_y^2 + c2)),
           mu, s^2, s_xy local means, variances and covariance under an 11x11 Gaussian window
           (sigma 1.5, normalised to sum 1), c1 = (0.01 L)^2, c2 = (0.03 L)^2, L = data_range
           (Wang et al. 2004). "Valid": windows wholly inside the image, i.e. a border of 5 px is
           not scored; this is scikit-image's `structural_similarity(gaussian_weights=True,
           sigma=1.5, use_sample_covariance=False)`, which crops that border.

    LPIPS v0.1 (Zhang et al. 2018), variants "vgg" and "alex":
           LPIPS(x, y) = sum_l 1/(H_l W_l) sum_{h,w} sum_c w_{l,c} (xh_{l,hwc} - yh_{l,hwc})^2,
           f_l the ImageNet backbone's activations at LPIPS's five taps (VGG16 relu1_2, relu2_2,
           relu3_3, relu4_3, relu5_3; AlexNet relu1..relu5) of the image normalised as LPIPS does
           ((2x - 1 - shift) / scale, the same as ImageNet mean / std on [0, 1]), xh = f / (||f||_2 + 1e-10)
           unit-normalised over channels, w_l >= 0 LPIPS's learned linear heads. 0 for identical
           images; lower is more similar. Weights: `reconbench.pretrained` (installed by scripts/setup.sh).

`ssim_torch` is the same SSIM as a differentiable batched function (the D-SSIM loss uses it);
`lpips_torch` is LPIPS batched and differentiable.
"""

from __future__ import annotations

from typing import Iterable

import functools

import numpy as np
import torch
import torch.nn.functional as F

WINDOW = 11
SIGMA = 1.5


def _as_hwc(name: str, x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 2:
        x = x[..., None]
    if x.ndim != 3:
        raise ValueError(f"image metrics: {name} has shape {x.shape}; expected (H, W) or (H, W, C)")
    return x


def _pair(pred, target) -> tuple[np.ndarray, np.ndarray]:
    p, t = _as_hwc("pred", pred), _as_hwc("target", target)
    if p.shape != t.shape:
        raise ValueError(f"image metrics: pred shape {p.shape} != target shape {t.shape}")
    if p.shape[0] == 0 or p.shape[1] == 0:
        raise ValueError(f"image metrics: zero-area image {p.shape}")
    if not (np.isfinite(p).all() and np.isfinite(t).all()):
        raise ValueError("image metrics: NaN/inf pixels in pred or target")
    return p, t


def psnr(pred, target, data_range: float = 1.0) -> float:
    """10 log10(L^2 / mean (x - y)^2); +inf when the images are identical.

    >>> round(psnr(np.full((4, 4), 0.5), np.full((4, 4), 0.6)), 6)   # MSE = 0.01 -> 20 dB
    20.0
    """
    p, t = _pair(pred, target)
    mse = float(np.mean((p - t) ** 2))
    return float("inf") if mse == 0 else float(10 * np.log10(data_range**2 / mse))


def gaussian_window(size: int = WINDOW, sigma: float = SIGMA, dtype=torch.float64) -> torch.Tensor:
    """Normalised 2D Gaussian window [size, size] (outer product of the 1D one)."""
    r = torch.arange(size, dtype=dtype) - (size - 1) / 2
    g = torch.exp(-(r**2) / (2 * sigma**2))
    g = g / g.sum()
    return g[:, None] * g[None, :]


def ssim_torch(x: torch.Tensor, y: torch.Tensor, data_range: float = 1.0) -> torch.Tensor:
    """Differentiable SSIM per image: x, y [B, C, H, W] -> [B] (formula in the module docstring)."""
    if x.shape != y.shape or x.dim() != 4:
        raise ValueError(f"ssim_torch: shapes {tuple(x.shape)} and {tuple(y.shape)}; expected equal [B, C, H, W]")
    B, C, H, W = x.shape
    if H < WINDOW or W < WINDOW:
        raise ValueError(f"ssim: image {H}x{W} is smaller than the {WINDOW}-px window")
    w = gaussian_window(dtype=x.dtype).to(x.device).expand(C, 1, WINDOW, WINDOW)

    def filt(z):
        return F.conv2d(z, w, groups=C)

    mx, my = filt(x), filt(y)
    sxx = filt(x * x) - mx * mx
    syy = filt(y * y) - my * my
    sxy = filt(x * y) - mx * my
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return s.mean(dim=(1, 2, 3))


def ssim(pred, target, data_range: float = 1.0) -> float:
    """SSIM of one (H, W) or (H, W, C) image pair (formula in the module docstring)."""
    p, t = _pair(pred, target)
    tp = torch.from_numpy(p).permute(2, 0, 1)[None]
    tt = torch.from_numpy(t).permute(2, 0, 1)[None]
    return float(ssim_torch(tp, tt, data_range)[0])


LPIPS_NETS = {"vgg": "vgg16", "alex": "alexnet"}
LPIPS_MIN_SIDE = {"vgg": 16, "alex": 31}   # smallest image side whose last tap is still >= 1 px


@functools.lru_cache(maxsize=4)
def _lpips_net(net: str):
    from reconbench import pretrained

    return pretrained.features(LPIPS_NETS[net]), pretrained.lpips_heads(LPIPS_NETS[net])


def lpips_torch(x: torch.Tensor, y: torch.Tensor, net: str = "vgg") -> torch.Tensor:
    """LPIPS per image pair: x, y [B, 3, H, W] RGB in [0, 1] -> [B] (formula in the module docstring)."""
    if net not in LPIPS_NETS:
        raise ValueError(f"lpips: unknown net {net!r}; choose 'vgg' or 'alex'")
    if x.shape != y.shape or x.dim() != 4 or x.shape[1] != 3:
        raise ValueError(f"lpips: shapes {tuple(x.shape)} and {tuple(y.shape)}; expected equal [B, 3, H, W]")
    if min(x.shape[-2:]) < LPIPS_MIN_SIDE[net]:
        raise ValueError(f"lpips: image {x.shape[-2]}x{x.shape[-1]} is smaller than {net}'s "
                         f"{LPIPS_MIN_SIDE[net]}-px minimum")
    trunk, heads = _lpips_net(net)
    trunk, taps = trunk.to(x.device), pretrained_taps(net)
    fx, fy = trunk(x.float(), taps), trunk(y.float(), taps)
    total = x.new_zeros(x.shape[0], dtype=torch.float32)
    for tap, w in zip(taps, heads):
        a = fx[tap] / (fx[tap].pow(2).sum(1, keepdim=True).sqrt() + 1e-10)
        b = fy[tap] / (fy[tap].pow(2).sum(1, keepdim=True).sqrt() + 1e-10)
        total = total + F.conv2d((a - b) ** 2, w.to(x.device)).mean(dim=(1, 2, 3))
    return total


def pretrained_taps(net: str) -> tuple[str, ...]:
    from reconbench.pretrained import LPIPS_TAPS

    return LPIPS_TAPS[LPIPS_NETS[net]]


def lpips(pred, target, net: str = "vgg") -> float:
    """LPIPS of one (H, W, 3) image pair in [0, 1] (formula in the module docstring)."""
    p, t = _pair(pred, target)
    if p.shape[2] != 3:
        raise ValueError(f"lpips: images have {p.shape[2]} channels; expected RGB (3)")
    tp = torch.tensor(p, dtype=torch.float32).permute(2, 0, 1)[None]
    tt = torch.tensor(t, dtype=torch.float32).permute(2, 0, 1)[None]
    with torch.no_grad():
        return float(lpips_torch(tp, tt, net)[0])


def mean_over_images(values: Iterable[float]) -> float:
    """Mean of per-image values (NaN for none)."""
    v = [float(x) for x in values]
    return float(np.mean(v)) if v else float("nan")

"""Gaussian parameters to screen space: covariances, EWA projection, culling, SH colour.

Conventions follow gsplat 1.5 (its PyTorch reference `gsplat.cuda._torch_impl` is what the tests
compare against): quaternions are (w, x, y, z) and normalised here; `viewmats` are world-to-camera
4x4 matrices in OpenCV axes (x right, y down, z forward); pixel (u, v) has its centre at
(u + 0.5, v + 0.5); depth is camera z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

SH_C0 = 0.28209479177387814  # Y_0^0
SH_C1 = 0.4886025119029199  # |Y_1^m| (real SH, degree 1)


def quat_to_rotmat(quats: Tensor) -> Tensor:
    """Rotation matrices of (w, x, y, z) quaternions (normalised first).

    quats: [..., 4] -> [..., 3, 3]
    """
    w, x, y, z = F.normalize(quats, dim=-1).unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]
    return torch.stack(rows, dim=-1).reshape(quats.shape[:-1] + (3, 3))


def covariance_3d(quats: Tensor, scales: Tensor) -> Tensor:
    """Sigma = R S S^T R^T with S = diag(scales).

    quats: [..., 4], scales: [..., 3] -> [..., 3, 3]
    """
    m = (quat_to_rotmat(quats) * scales[..., None, :]).reshape(quats.shape[:-1] + (9,)).unbind(-1)  # R S
    # sum_k m_ik m_lk entry by entry: elementwise, no batched 3x3 products (slow on the CPU)
    rows = [m[3 * i] * m[3 * j] + m[3 * i + 1] * m[3 * j + 1] + m[3 * i + 2] * m[3 * j + 2]
            for i in range(3) for j in range(3)]
    return torch.stack(rows, -1).reshape(quats.shape[:-1] + (3, 3))


@dataclass(frozen=True)
class Projected:
    """Per-camera screen-space Gaussians. C cameras, N Gaussians.

    radii [C, N, 2] int32 (0 = culled), means2d [C, N, 2] pixels, depths [C, N] camera z,
    conics [C, N, 3] upper triangle (a, b, c) of the inverse 2D covariance, cov2d [C, N, 2, 2].
    """

    radii: Tensor
    means2d: Tensor
    depths: Tensor
    conics: Tensor
    cov2d: Tensor


def project_gaussians(
    means: Tensor,
    covars: Tensor,
    viewmats: Tensor,
    Ks: Tensor,
    width: int,
    height: int,
    eps2d: float = 0.3,
    near_plane: float = 0.01,
    far_plane: float = 1e10,
) -> Projected:
    """EWA splatting: Sigma' = J W Sigma W^T J^T + eps2d I, J the pinhole Jacobian at the mean.

    means [N, 3], covars [N, 3, 3], viewmats [C, 4, 4], Ks [C, 3, 3].
    The Jacobian is evaluated at the mean clamped to 1.3x the field of view (as in 3DGS), so
    Gaussians far off-screen do not get huge footprints. A Gaussian is culled (radii 0) when its
    depth is outside (near_plane, far_plane), its 2D covariance is degenerate, or its
    3.33-sigma box misses the image.
    """
    R, t = viewmats[:, :3, :3], viewmats[:, :3, 3]
    mc = torch.einsum("cij,nj->cni", R, means) + t[:, None, :]  # [C, N, 3]
    cc = torch.einsum("cij,njk,clk->cnil", R, covars, R)  # [C, N, 3, 3]
    tx, ty, tz = mc.unbind(-1)
    fx, fy = Ks[:, 0, 0, None], Ks[:, 1, 1, None]
    cx, cy = Ks[:, 0, 2, None], Ks[:, 1, 2, None]
    tan_x, tan_y = 0.5 * width / fx, 0.5 * height / fy
    tx = tz * torch.clamp(tx / tz, min=-(cx / fx + 0.3 * tan_x), max=(width - cx) / fx + 0.3 * tan_x)
    ty = tz * torch.clamp(ty / tz, min=-(cy / fy + 0.3 * tan_y), max=(height - cy) / fy + 0.3 * tan_y)
    zero = torch.zeros_like(tz)
    J = torch.stack([fx / tz, zero, -fx * tx / tz**2, zero, fy / tz, -fy * ty / tz**2], -1)
    J = J.reshape(tz.shape + (2, 3))
    cov2d = J @ cc @ J.transpose(-1, -2) + eps2d * torch.eye(2, dtype=means.dtype, device=means.device)
    means2d = torch.einsum("cij,cnj->cni", Ks[:, :2, :3], mc) / mc[..., 2:3]

    det = (cov2d[..., 0, 0] * cov2d[..., 1, 1] - cov2d[..., 0, 1] * cov2d[..., 1, 0]).clamp(min=1e-10)
    conics = torch.stack(
        [cov2d[..., 1, 1] / det, -(cov2d[..., 0, 1] + cov2d[..., 1, 0]) / 2 / det, cov2d[..., 0, 0] / det], -1
    )
    depths = mc[..., 2]
    with torch.no_grad():
        radius = torch.ceil(3.33 * torch.sqrt(torch.stack([cov2d[..., 0, 0], cov2d[..., 1, 1]], -1)))
        valid = (det > 0) & (depths > near_plane) & (depths < far_plane) & torch.isfinite(radius).all(-1)
        inside = (
            (means2d[..., 0] + radius[..., 0] > 0)
            & (means2d[..., 0] - radius[..., 0] < width)
            & (means2d[..., 1] + radius[..., 1] > 0)
            & (means2d[..., 1] - radius[..., 1] < height)
        )
        radius = torch.where((valid & inside)[..., None], radius, torch.zeros_like(radius))
        radii = torch.nan_to_num(radius, nan=0.0).int()
    return Projected(radii=radii, means2d=means2d, depths=depths, conics=conics, cov2d=cov2d)


def tighten_radii(radii: Tensor, cov2d: Tensor, opacities: Tensor, alpha_min: float) -> Tensor:
    """Shrink the 3.33-sigma boxes to where opacity * exp(-sigma) can still reach alpha_min.

    radii [C, N, 2] int, cov2d [C, N, 2, 2], opacities [C, N] -> radii [C, N, 2] int.
    Outside an axis-aligned box of half-width e*sqrt(Sigma'_xx), the quadratic form d^T Sigma'^-1 d
    is at least e^2 (Schur complement), so with e = sqrt(2 ln(o / alpha_min)) every pixel dropped
    has alpha < alpha_min and the render does not change; fewer tile intersections are built.
    A Gaussian with o < alpha_min can never reach alpha_min and is culled.
    """
    if alpha_min <= 0:
        return radii
    with torch.no_grad():
        o = opacities.detach().clamp(max=1.0)
        extend = torch.sqrt(2 * torch.log(torch.clamp(o / alpha_min, min=1.0))).clamp(max=3.33)
        diag = torch.stack([cov2d[..., 0, 0], cov2d[..., 1, 1]], -1).detach()
        r = torch.ceil(extend[..., None] * torch.sqrt(diag))
        r = torch.where((radii > 0).all(-1, keepdim=True) & (o >= alpha_min)[..., None], r, torch.zeros_like(r))
        return torch.minimum(r.int(), radii)


def sh_to_rgb(coeffs: Tensor, dirs: Tensor) -> Tensor:
    """Colour of SH degree 0 or 1 coefficients seen along `dirs` (gsplat / 3DGS convention).

    coeffs [..., K, 3] with K in {1, 4} (degree 0 or 1), dirs [..., 3] (any length, world frame,
    camera centre -> Gaussian) -> rgb [..., 3] = max(0, sum_k Y_k(d) c_k + 0.5), with
    Y_0 = C0, (Y_1, Y_2, Y_3) = (-C1 y, C1 z, -C1 x) on the unit direction d = (x, y, z).
    """
    k = coeffs.shape[-2]
    if k not in (1, 4):
        raise ValueError(f"sh_to_rgb: {k} SH coefficients per channel; this rasterizer supports degree 0 (1) or 1 (4)")
    out = SH_C0 * coeffs[..., 0, :]
    if k == 4:
        x, y, z = F.normalize(dirs, dim=-1).unbind(-1)
        out = out + SH_C1 * (-y[..., None] * coeffs[..., 1, :] + z[..., None] * coeffs[..., 2, :] - x[..., None] * coeffs[..., 3, :])
    return torch.clamp_min(out + 0.5, 0.0)


def camera_centres(viewmats: Tensor) -> Tensor:
    """World positions of the cameras: -R^T t.  viewmats [C, 4, 4] -> [C, 3]."""
    R, t = viewmats[:, :3, :3], viewmats[:, :3, 3]
    return -torch.einsum("cji,cj->ci", R, t)


def tile_grid(width: int, height: int, tile_size: int) -> tuple[int, int]:
    """(tile_width, tile_height): number of tiles across and down."""
    return math.ceil(width / tile_size), math.ceil(height / tile_size)

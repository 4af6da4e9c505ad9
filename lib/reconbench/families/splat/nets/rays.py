"""Ray maps: the rays of known cameras, cameras recovered from (predicted) rays, reprojection.

Rays are in the world frame, one per pixel centre (u + 0.5, v + 0.5): origin o = camera centre,
direction d = R^T K^-1 [u + 0.5, v + 0.5, 1] (unit camera z), so o + z d is the point at z-depth z.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def pixel_grid(height: int, width: int, dtype=torch.float32) -> Tensor:
    """Homogeneous pixel centres [3, H, W]: (u + 0.5, v + 0.5, 1)."""
    v, u = torch.meshgrid(torch.arange(height, dtype=dtype) + 0.5, torch.arange(width, dtype=dtype) + 0.5, indexing="ij")
    return torch.stack([u, v, torch.ones_like(u)])


def camera_rays(viewmats: Tensor, Ks: Tensor, height: int, width: int) -> tuple[Tensor, Tensor]:
    """viewmats [V, 4, 4] world-to-camera, Ks [V, 3, 3] -> origin, direction [V, 3, H, W]."""
    R, t = viewmats[:, :3, :3], viewmats[:, :3, 3]
    centre = -torch.einsum("vji,vj->vi", R, t)
    cam_dirs = torch.einsum("vij,jhw->vihw", torch.linalg.inv(Ks), pixel_grid(height, width, Ks.dtype))
    d = torch.einsum("vji,vjhw->vihw", R, cam_dirs)
    return centre[:, :, None, None].expand(-1, -1, height, width), d


def pose_from_rays(origin: Tensor, direction: Tensor, K: Tensor, weight: Tensor | None = None) -> Tensor:
    """Recover a world-to-camera 4x4 from one view's ray map (the role of DA3's pose extraction).

    origin, direction [3, H, W], K [3, 3], weight [H, W] (e.g. confidence) -> viewmat [4, 4].
    Centre = weighted mean of the origins; rotation R (camera-to-world) = the Procrustes solution
    of min sum_u w_u |d_u / |d_u| - R c_u / |c_u||^2 with c_u = K^-1 [u + 0.5, v + 0.5, 1] (SVD).
    """
    H, W = origin.shape[-2:]
    w = torch.ones(H, W, dtype=origin.dtype) if weight is None else weight
    w = (w / w.sum()).reshape(-1)
    centre = (origin.reshape(3, -1) * w).sum(1)
    c = F.normalize((torch.linalg.inv(K) @ pixel_grid(H, W, K.dtype).reshape(3, -1)).T, dim=1)  # [HW, 3]
    d = F.normalize(direction.reshape(3, -1).T, dim=1)
    M = (d * w[:, None]).T @ c  # sum w d c^T
    U, _, Vh = torch.linalg.svd(M)
    S = torch.eye(3, dtype=M.dtype)
    S[2, 2] = torch.sign(torch.linalg.det(U @ Vh))
    R_c2w = U @ S @ Vh
    out = torch.eye(4, dtype=origin.dtype)
    out[:3, :3] = R_c2w.T
    out[:3, 3] = -R_c2w.T @ centre
    return out


def project(points: Tensor, viewmat: Tensor, K: Tensor) -> tuple[Tensor, Tensor]:
    """World points [..., 3] -> pixel coordinates [..., 2] (pixel-centre convention) and camera z [...]."""
    pc = points @ viewmat[:3, :3].T + viewmat[:3, 3]
    z = pc[..., 2]
    uv = (pc @ K.T)[..., :2] / z.clamp(min=1e-6)[..., None]
    return uv, z

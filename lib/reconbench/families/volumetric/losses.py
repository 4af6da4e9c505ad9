"""Losses of the volumetric family (seed 003, sections 4.1.2 and 4.2.3, plus the hybrid of its future work).

Voxel losses take logits (B, G, G, G) (the networks output logits; `sigmoid` gives the probability
x_i of the seed's formulas, computed stably inside) and targets (B, G, G, G) in {0, 1}.
Point losses take predicted (B, N, 3) and ground-truth (B, M, 3) points.
Every loss returns a scalar tensor (mean over the batch).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from reconbench.families.volumetric.registry import POINT_LOSSES, VOXEL_LOSSES, LossOptions  # noqa: F401 (re-exported)
from reconbench.geometry import fold_to_triangle, triangle_points


def occupancy_pos_weight(targets: np.ndarray, power: float = 0.5) -> float:
    """WBCE weight of the occupied class from the occupancy frequency f of `targets` (any shape, {0,1}):
    ((1 - f) / f) ** power. Raises ValueError when no voxel (or every voxel) is occupied."""
    f = float(np.mean(targets > 0))
    if not 0.0 < f < 1.0:
        raise ValueError(f"occupancy frequency of the training targets is {f}; WBCE needs both occupied "
                         "and free voxels (check the dataset's target grids)")
    return ((1.0 - f) / f) ** power


def _check_voxels(logits: torch.Tensor, target: torch.Tensor) -> None:
    if logits.shape != target.shape:
        raise ValueError(f"logits {tuple(logits.shape)} and target {tuple(target.shape)} must have the same shape")


def bce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy (seed eq. 4.3/4.4), mean over voxels:
    -mean(y log x + (1-y) log(1-x)), x = sigmoid(logits)."""
    _check_voxels(logits, target)
    return F.binary_cross_entropy_with_logits(logits, target.float())


def wbce(logits: torch.Tensor, target: torch.Tensor, pos_weight: float) -> torch.Tensor:
    """Weighted BCE (seed eq. 4.5), normalised by the total weight:
    -(w_occ sum_occ log x + w_free sum_free log(1-x)) / (w_occ n_occ + w_free n_free),
    with w_free = 1 and w_occ = pos_weight."""
    _check_voxels(logits, target)
    t = target.float()
    w = 1.0 + (pos_weight - 1.0) * t
    return F.binary_cross_entropy_with_logits(logits, t, weight=w, reduction="sum") / w.sum()


def soft_f1(logits: torch.Tensor, target: torch.Tensor, eps: float = 1.0) -> torch.Tensor:
    """Soft F1 loss, per sample then mean: 1 - (2 sum x y + eps) / (sum x + sum y + eps), x = sigmoid(logits).

    eps (in voxels) keeps an empty target/prediction pair at loss 0 instead of 0/0."""
    _check_voxels(logits, target)
    x = torch.sigmoid(logits).flatten(1)
    y = target.float().flatten(1)
    f1 = (2 * (x * y).sum(1) + eps) / (x.sum(1) + y.sum(1) + eps)
    return (1 - f1).mean()


def masked_l1(logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Masked L1 (seed eq. 4.6): sum(m |x - y|) / sum(m), x = sigmoid(logits); m is 1 on the voxels
    not known to be free (unknown or seen occupied), as in the seed. Raises if the mask is empty."""
    _check_voxels(logits, target)
    m = mask.float()
    total = m.sum()
    if total <= 0:
        raise ValueError("masked_l1: the mask selects no voxel (the input has no unknown or occupied voxels)")
    return (m * (torch.sigmoid(logits) - target.float()).abs()).sum() / total


def hybrid(logits: torch.Tensor, target: torch.Tensor, pos_weight: float, f1_weight: float = 1.0) -> torch.Tensor:
    """WBCE + f1_weight * soft-F1 loss (the seed's future-work suggestion)."""
    return wbce(logits, target, pos_weight) + f1_weight * soft_f1(logits, target)


# ---------------------------------------------------------------------------- point losses

def _check_points(pred: torch.Tensor, gt: torch.Tensor) -> None:
    if pred.ndim != 3 or gt.ndim != 3 or pred.shape[-1] != 3 or gt.shape[-1] != 3 or pred.shape[0] != gt.shape[0]:
        raise ValueError(f"point losses expect (B, N, 3) and (B, M, 3), got {tuple(pred.shape)} and {tuple(gt.shape)}")


def chamfer(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Squared Chamfer distance (seed eq. 4.1): mean_x min_y |x-y|^2 + mean_y min_x |y-x|^2, mean over the batch."""
    _check_points(pred, gt)
    d2 = torch.cdist(pred, gt, compute_mode="donot_use_mm_for_euclid_dist").square()
    return (d2.min(2).values.mean(1) + d2.min(1).values.mean(1)).mean()


def emd(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Earth mover's distance (seed eq. 4.2), exact: the mean squared distance of the optimal one-to-one
    matching of equally many points, mean over the batch:

        EMD = min over bijections phi: pred -> gt of (1/N) sum_x |x - phi(x)|^2.

    The matching is solved per sample by scipy's `linear_sum_assignment` on the detached squared
    distances; the gradient flows through the matched distances with the matching held fixed (the
    gradient of the minimum where it is unique, Danskin's theorem). pred and gt: (B, N, 3)."""
    from scipy.optimize import linear_sum_assignment

    _check_points(pred, gt)
    if pred.shape[1] != gt.shape[1]:
        raise ValueError(f"emd: a one-to-one matching needs equally many points, got {pred.shape[1]} predicted "
                         f"and {gt.shape[1]} ground-truth; set the model's point count to the dataset's n_points")
    d2 = torch.cdist(pred, gt, compute_mode="donot_use_mm_for_euclid_dist").square()   # (B, N, N)
    cost = d2.detach().cpu().numpy()
    cols = torch.as_tensor(np.stack([linear_sum_assignment(c)[1] for c in cost]), device=pred.device)
    return d2.gather(2, cols.unsqueeze(2)).squeeze(2).mean(1).mean()


def dcd(pred: torch.Tensor, gt: torch.Tensor, alpha: float = 40.0) -> torch.Tensor:
    """Density-aware Chamfer distance (Wu et al. 2021), in [0, 1), mean over the batch:

        DCD = 1/2 [ mean_{x in S1} (1 - exp(-alpha |x - y^|) / n_y^)
                  + mean_{y in S2} (1 - exp(-alpha |y - x^|) / n_x^) ]

    y^ = nearest neighbour of x in S2, n_y^ = how many points of S1 have y^ as nearest neighbour
    (and symmetrically), so points crowding onto one neighbour are penalised."""
    _check_points(pred, gt)
    d = torch.cdist(pred, gt, compute_mode="donot_use_mm_for_euclid_dist")                     # (B, N, M)

    def one_side(dist: torch.Tensor) -> torch.Tensor:  # dist (B, Q, R): query Q against reference R
        nn_d, nn_i = dist.min(2)                  # (B, Q)
        counts = torch.zeros(dist.shape[0], dist.shape[2], device=dist.device, dtype=dist.dtype)
        counts.scatter_add_(1, nn_i, torch.ones_like(nn_d))
        n = counts.gather(1, nn_i)                # (B, Q), >= 1
        return (1 - torch.exp(-alpha * nn_d) / n).mean(1)

    return (0.5 * (one_side(d) + one_side(d.transpose(1, 2)))).mean()


def mesh_edge_length(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Mean squared edge length of (B, V, 3) vertices with (F, 3) faces (keeps a deformed template smooth)."""
    edges = torch.cat([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 0)
    return (verts[:, edges[:, 0]] - verts[:, edges[:, 1]]).square().sum(-1).mean()


def sample_mesh_surface(verts: torch.Tensor, faces: torch.Tensor, n: int, generator: torch.Generator | None = None
                        ) -> torch.Tensor:
    """n points per mesh on the triangles of (B, V, 3) vertices, faces (F, 3), area-weighted, differentiable
    in the vertices -> (B, n, 3): the torch variant of `reconbench.geometry.sample_mesh_surface`."""
    tri = verts[:, faces]                                        # (B, F, 3, 3)
    area = torch.linalg.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0]).norm(dim=-1)
    idx = torch.multinomial(area.detach() + 1e-12, n, replacement=True, generator=generator)  # (B, n)
    u, v = fold_to_triangle(*torch.rand(2, verts.shape[0], n, 1, generator=generator, device=verts.device))
    t = torch.gather(tri, 1, idx[..., None, None].expand(-1, -1, 3, 3))  # (B, n, 3, 3)
    return triangle_points(t, u, v)



# name -> loss(pred, target, mask, opts, pos_weight); one signature so train.py can call any of them.
LOSSES: dict[str, Callable[..., torch.Tensor]] = {
    "bce": lambda p, t, m, o, w: bce(p, t),
    "wbce": lambda p, t, m, o, w: wbce(p, t, w),
    "f1": lambda p, t, m, o, w: soft_f1(p, t),
    "masked_l1": lambda p, t, m, o, w: masked_l1(p, t, m),
    "hybrid": lambda p, t, m, o, w: hybrid(p, t, w, o.f1_weight),
    "chamfer": lambda p, t, m, o, w: chamfer(p, t),
    "emd": lambda p, t, m, o, w: emd(p, t),
    "dcd": lambda p, t, m, o, w: dcd(p, t, o.dcd_alpha),
}

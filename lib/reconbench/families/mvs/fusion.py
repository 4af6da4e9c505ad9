"""Depth-map fusion by geometric consistency, and the pinhole geometry it needs.

A pixel p of view i with depth d_i(p) and confidence c_i(p) >= min_confidence is checked against
each neighbour view j: the 3D point X = backproject_i(p, d_i(p)) projects to p_j in view j; the
neighbour's depth there, d_j(p_j) (nearest pixel), is back-projected to X_j and projected into view i
at p', depth z'. View j is consistent when |p' - p| < reproj_px and |z' - d_i(p)| / d_i(p) < rel_depth.
Pixels with at least `min_consistent` consistent neighbours are kept; their 3D point is the mean of
X and the consistent X_j (MVSNet / Gipuma style). The fused cloud is the union over views.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def pixel_grid(H: int, W: int) -> np.ndarray:
    """(H, W, 3) homogeneous pixel coordinates [u, v, 1], pixel centres at integers."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    return np.stack([u, v, np.ones_like(u)], axis=-1)


def backproject(depth: np.ndarray, K: np.ndarray, E: np.ndarray) -> np.ndarray:
    """World points of every pixel: depth (H, W) z-depth, K (3, 3), E (4, 4) world-to-camera -> (H, W, 3)."""
    H, W = depth.shape
    rays = pixel_grid(H, W) @ np.linalg.inv(K).T        # camera-frame rays with z = 1
    X_cam = rays * depth[..., None]
    R, t = E[:3, :3], E[:3, 3]
    return (X_cam - t) @ R                               # R^T (X - t), as row vectors


def project(points: np.ndarray, K: np.ndarray, E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (..., 3) -> pixel coordinates (..., 2) and camera z-depth (...,)."""
    X = points @ E[:3, :3].T + E[:3, 3]
    z = X[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (X @ K.T)[..., :2] / z[..., None]
    return uv, z


def sample_nearest(img: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values of img (H, W) at the nearest pixel of uv (..., 2) -> (values (...,), inside mask (...,))."""
    H, W = img.shape
    with np.errstate(invalid="ignore"):
        u = np.round(uv[..., 0])
        v = np.round(uv[..., 1])
        inside = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    ui = np.where(inside, u, 0).astype(np.int64)
    vi = np.where(inside, v, 0).astype(np.int64)
    return np.where(inside, img[vi, ui], np.nan), inside


@dataclass
class FusedCloud:
    points: np.ndarray     # (P, 3) world
    colors: np.ndarray     # (P, 3) float in [0, 1]
    view: np.ndarray       # (P,) source view index (position in the input arrays)
    per_view_kept: np.ndarray  # (M,) share of each view's pixels kept


def consistency(i: int, depths: np.ndarray, K: np.ndarray, E: np.ndarray, neighbors: list[int],
                reproj_px: float, rel_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """For view i: (count (H, W) of consistent neighbours, sum (H, W, 3) of their back-projected points).

    depths (M, H, W), K (M, 3, 3), E (M, 4, 4); `neighbors` are positions in these arrays.
    """
    d = depths[i]
    H, W = d.shape
    X = backproject(np.nan_to_num(d, nan=0.0), K[i], E[i])
    count = np.zeros((H, W), np.int64)
    acc = np.zeros((H, W, 3))
    pix = pixel_grid(H, W)[..., :2]
    for j in neighbors:
        uv_j, z_j = project(X, K[j], E[j])
        d_j, inside = sample_nearest(depths[j], uv_j)
        ok = inside & (z_j > 0) & np.isfinite(d_j) & (d_j > 0)
        # back-project the neighbour's depth at its pixel, then reproject into view i
        u = np.round(np.where(ok, uv_j[..., 0], 0))
        v = np.round(np.where(ok, uv_j[..., 1], 0))
        rays_j = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(K[j]).T
        X_j = (rays_j * np.where(ok, d_j, 0)[..., None] - E[j][:3, 3]) @ E[j][:3, :3]
        uv_back, z_back = project(X_j, K[i], E[i])
        with np.errstate(invalid="ignore"):
            err = np.linalg.norm(uv_back - pix, axis=-1)
            rel = np.abs(z_back - d) / d
            good = ok & (err < reproj_px) & (rel < rel_depth)
        count += good
        acc += np.where(good[..., None], X_j, 0.0)
    return count, acc


def fuse(depths: np.ndarray, confidences: np.ndarray, images: np.ndarray, K: np.ndarray, E: np.ndarray,
         neighbors: np.ndarray, min_consistent: int = 2, reproj_px: float = 1.0, rel_depth: float = 0.01,
         min_confidence: float = 0.3, max_neighbors: int = 6) -> FusedCloud:
    """Fuse the depth maps of one scene into a point cloud.

    depths, confidences (M, H, W) (NaN depth = no estimate); images (M, 3, H, W) in [0, 1];
    K (M, 3, 3); E (M, 4, 4); neighbors (M, k) positions (0..M-1) of the views to check, -1 padded.
    """
    M, H, W = depths.shape
    if not (confidences.shape == depths.shape and images.shape[:1] == (M,) and K.shape == (M, 3, 3)):
        raise ValueError(f"fuse: inconsistent shapes depths {depths.shape}, confidences {confidences.shape}, "
                         f"images {images.shape}, K {K.shape}")
    pts, cols, src, kept = [], [], [], np.zeros(M)
    for i in range(M):
        nb = [int(j) for j in neighbors[i] if 0 <= j < M and j != i][:max_neighbors]
        d = depths[i]
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(d) & (d > 0) & (confidences[i] >= min_confidence)
        count, acc = consistency(i, depths, K, E, nb, reproj_px, rel_depth)
        keep = valid & (count >= min_consistent)
        X = backproject(np.nan_to_num(d, nan=0.0), K[i], E[i])
        mean = (X + acc) / (1 + count)[..., None]
        pts.append(mean[keep])
        cols.append(images[i].transpose(1, 2, 0)[keep])
        src.append(np.full(int(keep.sum()), i))
        kept[i] = keep.mean()
    return FusedCloud(np.concatenate(pts), np.concatenate(cols).astype(np.float32), np.concatenate(src), kept)

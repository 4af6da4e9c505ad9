"""Small pure geometry helpers: Sim(3) alignment, projection, reprojection error, triangulation,
intrinsics and nearest-pixel resizing for resized images, and area-uniform mesh surface sampling.

Conventions (docs/design.md): world-to-camera `x_cam = R @ x_world + t`, OpenCV camera axes
(x right, y down, z forward), pixel coordinates with the centre of the top-left pixel at (0, 0).
Every function takes numpy arrays; `scale_intrinsics`, `fold_to_triangle` and `triangle_points` also
take torch tensors (and keep autograd), without this module importing torch.
"""

from __future__ import annotations

import numpy as np


def _check_points(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {a.shape}")
    return a


def umeyama_sim3(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity transform with `dst ≈ s * R @ src + t` (Umeyama 1991).

    With centroids mu_s, mu_d, centred points X = src - mu_s, Y = dst - mu_d and the
    cross-covariance Sigma = Y^T X / N = U D V^T (SVD):
        S = diag(1, 1, det(U V^T))          (reflection guard)
        R = U S V^T
        s = trace(D S) / var_s,  var_s = mean ||X_i||^2
        t = mu_d - s R mu_s
    It minimises sum_i ||dst_i - (s R src_i + t)||^2.

    Args:
        src: (N, 3) points, N >= 3 and not all collinear.
        dst: (N, 3) corresponding points.
    Returns:
        s (float > 0), R (3, 3) rotation with det +1, t (3,).

    >>> src = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> s, R, t = umeyama_sim3(src, 2 * src + [1, 2, 3])
    >>> round(s, 6), np.allclose(R, np.eye(3)), np.allclose(t, [1, 2, 3])
    (2.0, True, True)
    """
    src, dst = _check_points("src", src), _check_points("dst", dst)
    if src.shape != dst.shape:
        raise ValueError(f"src and dst must have the same shape, got {src.shape} and {dst.shape}")
    if len(src) < 3:
        raise ValueError(f"Sim(3) alignment needs at least 3 point pairs, got {len(src)}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    X, Y = src - mu_s, dst - mu_d
    var_s = (X ** 2).sum(1).mean()
    if var_s < 1e-20:
        raise ValueError("src points all coincide; a Sim(3) alignment is undefined")
    U, D, Vt = np.linalg.svd(Y.T @ X / len(src))
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt)) or 1.0])
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / var_s)
    t = mu_d - s * R @ mu_s
    return s, R, t


def apply_sim3(s: float, R: np.ndarray, t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points mapped by x -> s R x + t."""
    return s * _check_points("points", points) @ np.asarray(R).T + np.asarray(t)


def project(K: np.ndarray, R: np.ndarray, t: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection u = pi(K (R X + t)) of (N, 3) world points.

    Returns:
        uv (N, 2) pixel coordinates and z (N,) camera-space depth (points with z <= 0 are
        behind the camera; their uv is still computed but meaningless).
    """
    X = _check_points("points", points)
    K, R, t = np.asarray(K, float).reshape(3, 3), np.asarray(R, float).reshape(3, 3), np.asarray(t, float).reshape(3)
    cam = X @ R.T + t
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uvw = cam @ K.T
        uv = uvw[:, :2] / uvw[:, 2:3]
    return uv, z


def reprojection_errors(K: np.ndarray, R: np.ndarray, t: np.ndarray, points: np.ndarray, uv_obs: np.ndarray) -> np.ndarray:
    """(N,) pixel distances ||pi(K (R X_i + t)) - uv_obs_i|| for (N, 3) points and (N, 2) observations."""
    uv_obs = np.asarray(uv_obs, dtype=np.float64)
    if uv_obs.ndim != 2 or uv_obs.shape[1] != 2 or len(uv_obs) != len(points):
        raise ValueError(f"uv_obs: expected shape ({len(points)}, 2), got {uv_obs.shape}")
    uv, _ = project(K, R, t, points)
    return np.linalg.norm(uv - uv_obs, axis=1)


def triangulate_dlt(projections, uvs: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of points seen in M >= 2 views.

    Each 3x4 projection P_k = K_k [R_k | t_k] and pixel (u_k, v_k) give two rows
    u_k P_k[2] - P_k[0] and v_k P_k[2] - P_k[1] of A (2M, 4); X is the right singular vector of A
    with the smallest singular value, dehomogenised.

    Args:
        projections: M matrices (3, 4) (a list or an (M, 3, 4) array).
        uvs: (M, 2) pixels of one point, or (M, N, 2) pixels of N points.
    Returns:
        (3,) world point for (M, 2) input; it raises ValueError when the point is at infinity
        (parallel rays). (N, 3) world points for (M, N, 2) input, with inf/NaN rows at infinity
        (callers filter them with their own cheirality and reprojection checks).
    """
    uvs = np.asarray(uvs, dtype=np.float64)
    single = uvs.ndim == 2
    if single:
        uvs = uvs[:, None]
    if len(projections) < 2 or uvs.ndim != 3 or uvs.shape[0] != len(projections) or uvs.shape[2] != 2:
        raise ValueError(f"need M >= 2 projections and uvs of shape (M, 2) or (M, N, 2); "
                         f"got {len(projections)} and {np.shape(uvs)}")
    rows = []
    for P, uv in zip(projections, uvs):
        P = np.asarray(P, dtype=np.float64).reshape(3, 4)
        rows += [uv[:, 0:1] * P[2] - P[0], uv[:, 1:2] * P[2] - P[1]]
    _, _, Vt = np.linalg.svd(np.stack(rows, axis=1))              # A (N, 2M, 4)
    Xh = Vt[:, -1]
    if single:
        if abs(Xh[0, 3]) < 1e-12:
            raise ValueError("triangulation is at infinity (parallel rays)")
        return Xh[0, :3] / Xh[0, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        return Xh[:, :3] / Xh[:, 3:]


# ----------------------------------------------------------------------------- resized images

def _is_tensor(x) -> bool:
    """A torch tensor, recognised without importing torch (numpy arrays have no `clone`)."""
    return not isinstance(x, np.ndarray) and hasattr(x, "clone") and hasattr(x, "detach")


def scale_intrinsics(K, sx: float, sy: float):
    """Intrinsics K (..., 3, 3) of an image resized by (sx, sy) = (new / old width, new / old height).

    Pixel-centre convention: a pixel edge u_e maps to sx u_e, so a centre u maps to (u + 0.5) sx - 0.5:
        fx' = sx fx,  skew' = sx skew,  cx' = (cx + 0.5) sx - 0.5,
        fy' = sy fy,                    cy' = (cy + 0.5) sy - 0.5.
    A torch tensor gives a new tensor of its dtype and device (differentiable); anything else a new
    float64 numpy array.

    >>> scale_intrinsics(np.array([[10., 0, 3.5], [0, 10, 3.5], [0, 0, 1]]), 0.5, 0.5).tolist()
    [[5.0, 0.0, 1.5], [0.0, 5.0, 1.5], [0.0, 0.0, 1.0]]
    """
    K = K.clone() if _is_tensor(K) else np.array(K, dtype=np.float64)
    if tuple(K.shape[-2:]) != (3, 3):
        raise ValueError(f"scale_intrinsics: expected K of shape (..., 3, 3), got {tuple(K.shape)}")
    K[..., 0, 0] *= sx
    K[..., 1, 1] *= sy
    K[..., 0, 1] *= sx
    K[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    K[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return K


def nearest_indices(n_out: int, n_in: int) -> np.ndarray:
    """(n_out,) int64: for each pixel of an axis resized from n_in to n_out pixels, the source pixel
    whose centre is nearest its centre, i.e. round((i + 0.5) n_in / n_out - 0.5) (half to even),
    clipped to [0, n_in - 1]. (i + 0.5) n_in is exact and divided once, so exact ties stay exact.

    >>> nearest_indices(2, 4).tolist(), nearest_indices(4, 2).tolist()   # 4 -> 2: centres 0.5, 2.5 (ties)
    ([0, 2], [0, 0, 1, 1])
    """
    if n_out < 1 or n_in < 1:
        raise ValueError(f"nearest_indices: sizes must be >= 1, got n_out={n_out}, n_in={n_in}")
    return np.clip(np.round((np.arange(n_out) + 0.5) * n_in / n_out - 0.5), 0, n_in - 1).astype(np.int64)


def resize_nearest(arr: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, ...) array -> (height, width, ...) by nearest-neighbour sampling at pixel centres
    (`nearest_indices` per axis). For depth / disparity maps: values are never blended, so NaN
    unknowns and depth edges stay sharp. The dtype is kept; the result is always a new array."""
    arr = np.asarray(arr)
    if arr.ndim < 2:
        raise ValueError(f"resize_nearest: expected an (H, W, ...) array, got shape {arr.shape}")
    h, w = arr.shape[:2]
    return arr[np.ix_(nearest_indices(height, h), nearest_indices(width, w))]


# ----------------------------------------------------------------------------- mesh surface sampling

def fold_to_triangle(u, v):
    """Uniform (u, v) on the unit square -> uniform on the triangle u, v >= 0, u + v <= 1, by reflecting
    the half with u + v > 1 through (0.5, 0.5). numpy arrays or torch tensors of one shape."""
    flip = u + v > 1
    if _is_tensor(u):
        return (1 - u).where(flip, u), (1 - v).where(flip, v)
    return np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)


def triangle_points(tri, u, v):
    """Points t0 + u (t1 - t0) + v (t2 - t0) of triangles tri (..., 3, 3) [corner, xyz] at barycentric
    (u, v) (..., 1) -> (..., 3). Linear in the corners: a torch input stays differentiable."""
    # t0 indexed three times, not bound once: the autograd graph (and so the gradient's summation
    # order, to the last bit) stays that of the volumetric mesh loss it was written for
    return tri[..., 0, :] + u * (tri[..., 1, :] - tri[..., 0, :]) + v * (tri[..., 2, :] - tri[..., 0, :])


def sample_mesh_surface(vertices: np.ndarray, faces: np.ndarray, n: int,
                        seed: int | np.random.Generator = 0) -> np.ndarray:
    """`n` points drawn uniformly by area from a triangle mesh -> (n, 3) float64.

    A face is drawn with probability area_f / sum(area), area_f = |(t1 - t0) x (t2 - t0)| / 2, then a
    point uniform on it (`fold_to_triangle`, `triangle_points`). vertices (V, 3), faces (F, 3) integer
    indices. `seed`: an int, or a numpy Generator to draw from (it advances); the same seed gives the
    same points. (The torch sampler of the volumetric losses is the differentiable variant.)

    >>> p = sample_mesh_surface(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]), 1000)
    >>> p.shape, bool(np.all(p[:, 2] == 0) and np.all(p[:, :2] >= 0) and np.all(p[:, :2].sum(1) <= 1))
    ((1000, 3), True)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or not np.issubdtype(faces.dtype, np.integer):
        raise ValueError(f"sample_mesh_surface: expected (F, 3) integer faces with F > 0, got {faces.dtype} "
                         f"of shape {faces.shape}")
    tri = vertices[faces]  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not area.sum() > 0:
        raise ValueError("sample_mesh_surface: the mesh has zero (or non-finite) surface area")
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(faces), size=n, p=area / area.sum())
    u, v = fold_to_triangle(rng.random(n), rng.random(n))
    return triangle_points(tri[idx], u[:, None], v[:, None])

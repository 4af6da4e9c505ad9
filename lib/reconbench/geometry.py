"""Small pure geometry helpers: Sim(3) alignment, projection, reprojection error, triangulation.

Conventions (DESIGN.md): world-to-camera `x_cam = R @ x_world + t`, OpenCV camera axes
(x right, y down, z forward), pixel coordinates with the centre of the top-left pixel at (0, 0).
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


def triangulate_dlt(projections: list[np.ndarray], uvs: np.ndarray) -> np.ndarray:
    """One 3D point from M >= 2 views by linear (DLT) triangulation.

    Each 3x4 projection P_k = K_k [R_k | t_k] and pixel (u_k, v_k) give two rows
    u_k P_k[2] - P_k[0] and v_k P_k[2] - P_k[1] of A; X is the right singular vector of A
    with the smallest singular value, dehomogenised.

    Args:
        projections: M matrices (3, 4).
        uvs: (M, 2) pixel observations.
    Returns:
        (3,) world point.
    """
    uvs = np.asarray(uvs, dtype=np.float64)
    if len(projections) < 2 or uvs.shape != (len(projections), 2):
        raise ValueError(f"need M >= 2 projections and uvs of shape (M, 2); got {len(projections)} and {uvs.shape}")
    rows = []
    for P, (u, v) in zip(projections, uvs):
        P = np.asarray(P, dtype=np.float64).reshape(3, 4)
        rows += [u * P[2] - P[0], v * P[2] - P[1]]
    _, _, Vt = np.linalg.svd(np.stack(rows))
    X = Vt[-1]
    if abs(X[3]) < 1e-12:
        raise ValueError("triangulation is at infinity (parallel rays)")
    return X[:3] / X[3]

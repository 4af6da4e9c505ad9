"""The shared geometry helpers (reconbench.geometry) and the PLY I/O of reconbench.scene, against known answers."""

import doctest

import numpy as np
import pytest
import torch

from reconbench import geometry as G
from reconbench.scene import Camera, look_at, read_ply_points, write_ply


def test_doctests():
    assert doctest.testmod(G).failed == 0


# ----------------------------------------------------------------------------- intrinsics of a resized image

def test_scale_intrinsics_maps_pixel_centres_numpy_and_torch():
    # the centre of an 8 px image (3.5) is the centre of the 4 px one (1.5); skew scales with x
    K = np.array([[10.0, 0.2, 3.5], [0, 10, 3.5], [0, 0, 1]])
    assert np.allclose(G.scale_intrinsics(K, 0.5, 0.5), [[5, 0.1, 1.5], [0, 5, 1.5], [0, 0, 1]])
    assert G.scale_intrinsics(K.astype(np.float32), 0.5, 0.5).dtype == np.float64
    # a 128x96 image whose principal point is the image centre -> 32x24, centre (15.5, 11.5); batched (..., 3, 3)
    Kt = torch.tensor([[100.0, 0, 63.5], [0, 100.0, 47.5], [0, 0, 1]]).expand(2, 3, 3, 3)
    k = G.scale_intrinsics(Kt, 0.25, 0.25)
    assert k.shape == (2, 3, 3, 3) and k.dtype == torch.float32
    assert torch.allclose(k[1, 2], torch.tensor([[25.0, 0, 15.5], [0, 25.0, 11.5], [0, 0, 1]]))
    assert Kt[0, 0, 0, 2] == 63.5                                  # the input is not modified


def test_scale_intrinsics_moves_a_projected_point_with_the_pixel_grid():
    """A world point projects to u in the original image and to (u + 0.5) s - 0.5 in the resized one."""
    K = np.array([[300.0, 0, 211.3], [0, 280, 150.8], [0, 0, 1]])
    X = np.array([0.3, -0.2, 2.0])
    uv = (K @ X)[:2] / X[2]
    sx, sy = 160 / 423, 120 / 301
    uv2 = (G.scale_intrinsics(K, sx, sy) @ X)[:2] / X[2]
    assert np.allclose(uv2, (uv + 0.5) * [sx, sy] - 0.5)


def test_scale_intrinsics_is_differentiable_and_checks_shape():
    K = torch.eye(3, requires_grad=True)
    G.scale_intrinsics(K, 2.0, 3.0).sum().backward()
    assert torch.allclose(K.grad, torch.tensor([[2.0, 2.0, 2.0], [1.0, 3.0, 3.0], [1.0, 1.0, 1.0]]))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        G.scale_intrinsics(np.eye(4), 0.5, 0.5)


def test_camera_scaled_uses_the_pixel_centre_convention():
    R, t = look_at(np.array([0.0, -3.0, 1.0]), np.zeros(3))
    cam = Camera(0, 640, 480, 500.0, 510.0, 319.5, 239.5, R, t)
    half = cam.scaled(0.5)
    assert (half.width, half.height, half.fx, half.fy, half.cx, half.cy) == (320, 240, 250.0, 255.0, 159.5, 119.5)
    assert np.array_equal(half.R, cam.R) and np.array_equal(half.t, cam.t)


# ----------------------------------------------------------------------------- nearest resize

def test_nearest_indices_known_answers_and_exact_ties():
    assert G.nearest_indices(2, 4).tolist() == [0, 2]             # centres 0.5 and 2.5: ties to even
    assert G.nearest_indices(4, 2).tolist() == [0, 0, 1, 1]
    assert G.nearest_indices(5, 5).tolist() == [0, 1, 2, 3, 4]
    # 4 -> 3 px: the middle centre sits exactly on 1.5, which rounds to 2 (computed as 1.5 * 4 / 3 - 0.5)
    assert G.nearest_indices(3, 4).tolist() == [0, 2, 3]
    with pytest.raises(ValueError, match="n_out=0"):
        G.nearest_indices(0, 4)


def test_nearest_indices_match_exact_rational_rounding():
    """Against integer arithmetic: source centre = ((2i + 1) n_in - n_out) / (2 n_out), rounded half to even."""
    from fractions import Fraction

    for n_in, n_out in [(4, 3), (480, 96), (375, 96), (640, 128), (96, 24), (7, 11), (1600, 1067), (33, 64)]:
        want = [min(max(round(Fraction((2 * i + 1) * n_in - n_out, 2 * n_out)), 0), n_in - 1) for i in range(n_out)]
        assert G.nearest_indices(n_out, n_in).tolist() == want, (n_in, n_out)


def test_resize_nearest_keeps_values_nan_dtype_and_channels():
    d = np.arange(16, dtype=np.float32).reshape(4, 4)
    d[0, 0] = np.nan
    r = G.resize_nearest(d, 2, 2)                                  # picks rows/cols 0 and 2
    assert r.dtype == np.float32 and np.isnan(r[0, 0])
    assert r[np.isfinite(r)].tolist() == [2.0, 8.0, 10.0]
    img = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    up = G.resize_nearest(img, 12, 8)                              # (height, width, C) = (8, 12, 3)
    assert up.shape == (8, 12, 3) and np.array_equal(up[::2, ::2], img)
    assert G.resize_nearest(img, 6, 4) is not img and np.array_equal(G.resize_nearest(img, 6, 4), img)


# ----------------------------------------------------------------------------- triangulation

def _views(K):
    Ps = []
    for c in (np.array([0.0, 0, 0]), np.array([0.5, 0, 0]), np.array([0.0, 0.4, 0.2])):
        R, t = look_at(c, np.array([0.1, 0.0, 3.0]), up=np.array([0.0, -1.0, 0.0]))
        Ps.append(K @ np.hstack([R, t[:, None]]))
    return Ps


def test_triangulate_dlt_batched_and_single_known_points():
    K = np.array([[100.0, 0, 50], [0, 100, 40], [0, 0, 1]])
    X = np.array([[0.2, -0.1, 3.0], [0.0, 0.3, 2.0], [-0.4, 0.1, 4.5]])
    Ps = _views(K)
    uv = np.stack([(X @ P[:, :3].T + P[:, 3]) for P in Ps])
    uv = uv[..., :2] / uv[..., 2:]                                  # (3 views, 3 points, 2)
    assert np.allclose(G.triangulate_dlt(Ps[:2], uv[:2]), X, atol=1e-9)
    assert np.allclose(G.triangulate_dlt(np.stack(Ps), uv), X, atol=1e-9)
    assert np.allclose(G.triangulate_dlt(Ps, uv[:, 1]), X[1], atol=1e-9)


def test_triangulate_dlt_parallel_rays():
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([np.eye(3), [[-1.0], [0.0], [0.0]]])
    with pytest.raises(ValueError, match="infinity"):
        G.triangulate_dlt([P1, P2], np.zeros((2, 2)))
    assert not np.all(np.isfinite(G.triangulate_dlt([P1, P2], np.zeros((2, 1, 2)))))
    with pytest.raises(ValueError, match="M >= 2"):
        G.triangulate_dlt([P1], np.zeros((1, 2)))


# ----------------------------------------------------------------------------- mesh sampling

SQUARES_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [4, 0, 0], [4, 2, 0], [2, 2, 0]], float)
SQUARES_F = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])


def test_sample_mesh_surface_is_on_the_mesh_and_area_weighted():
    # two squares side by side in z=0: a 1x1 one (2 triangles) and a 2x2 one (2 triangles)
    p = G.sample_mesh_surface(SQUARES_V, SQUARES_F, 20000, seed=3)
    assert np.allclose(p[:, 2], 0)
    small = (p[:, 0] <= 1) & (p[:, 1] <= 1)
    big = (p[:, 0] >= 2) & (p[:, 0] <= 4) & (p[:, 1] <= 2)
    assert np.all(small | big)
    assert small.mean() == pytest.approx(1 / 5, abs=0.01)  # areas 1 : 4
    assert np.array_equal(p, G.sample_mesh_surface(SQUARES_V, SQUARES_F, 20000, seed=3))
    # a Generator is drawn from (and advanced): the same stream as its seed, then new points
    rng = np.random.default_rng(3)
    assert np.array_equal(G.sample_mesh_surface(SQUARES_V, SQUARES_F, 20000, rng), p)
    assert not np.array_equal(G.sample_mesh_surface(SQUARES_V, SQUARES_F, 20000, rng), p)


def test_sample_mesh_surface_bad_meshes():
    with pytest.raises(ValueError, match="zero"):
        G.sample_mesh_surface(np.zeros((3, 3)), np.array([[0, 1, 2]]), 5)
    with pytest.raises(ValueError, match=r"\(F, 3\) integer faces"):
        G.sample_mesh_surface(SQUARES_V, SQUARES_F.astype(float), 5)


def test_torch_and_numpy_share_the_triangle_maths():
    rng = np.random.default_rng(0)
    u, v = G.fold_to_triangle(rng.random(1000), rng.random(1000))
    assert np.all((u >= 0) & (v >= 0) & (u + v <= 1))
    tri = rng.normal(size=(1000, 3, 3))
    ut, vt = G.fold_to_triangle(torch.as_tensor(rng.random(1000)), torch.as_tensor(rng.random(1000)))
    assert bool(((ut + vt) <= 1).all())
    tri_t = torch.tensor(tri, requires_grad=True)
    pts = G.triangle_points(tri_t, torch.as_tensor(u)[:, None], torch.as_tensor(v)[:, None])
    assert np.allclose(pts.detach().numpy(), G.triangle_points(tri, u[:, None], v[:, None]))
    pts[0, 0].backward()  # d x / d corners = the barycentric weights (1 - u - v, u, v)
    assert np.allclose(tri_t.grad[0, :, 0].numpy(), [1 - u[0] - v[0], u[0], v[0]])


# ----------------------------------------------------------------------------- PLY

def test_write_ply_bytes_and_round_trip(tmp_path):
    import open3d as o3d

    pts = np.random.default_rng(0).normal(size=(50, 3))
    write_ply(tmp_path / "c.ply", pts, np.full((50, 3), 0.5))
    raw = (tmp_path / "c.ply").read_bytes()
    header = (b"ply\nformat binary_little_endian 1.0\nelement vertex 50\nproperty float x\nproperty float y\n"
              b"property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    assert raw.startswith(header) and len(raw) == len(header) + 50 * 15
    assert np.allclose(read_ply_points(tmp_path / "c.ply"), pts, atol=1e-6)
    assert np.allclose(np.asarray(o3d.io.read_point_cloud(str(tmp_path / "c.ply")).colors), 128 / 255)
    # uint8 colours are written as they are; identical to the [0, 1] floats they stand for
    write_ply(tmp_path / "u.ply", pts, np.full((50, 3), 128, np.uint8))
    assert (tmp_path / "u.ply").read_bytes() == raw
    write_ply(tmp_path / "p.ply", pts)
    assert b"red" not in (tmp_path / "p.ply").read_bytes()[:200] and len(read_ply_points(tmp_path / "p.ply")) == 50
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []   # no temp files left


def test_write_ply_mismatch_keeps_the_old_file(tmp_path):
    write_ply(tmp_path / "c.ply", np.zeros((2, 3)))
    before = (tmp_path / "c.ply").read_bytes()
    with pytest.raises(ValueError, match="3 points but 2 colours"):
        write_ply(tmp_path / "c.ply", np.zeros((3, 3)), np.zeros((2, 3), np.uint8))
    assert (tmp_path / "c.ply").read_bytes() == before

"""reconstruct.gaussians: the 3DGS PLY of a fused cloud, the camera path, its novel views (PNG, MP4), the stage's
manifest entries and missing products, and `reconbench export --format splat`."""

import dataclasses
import json
import os

import numpy as np
import pytest

from reconbench.reconstruct.export import export_scene
from reconbench.reconstruct.gaussians import (PLY_PROPERTIES, SH_C0, camera_path, init_gaussians, path_intrinsics,
                                              read_splat_ply, render_path, tour_order, write_mp4, write_splat_ply)
from reconbench.scene import look_at
from test_reconstruct import CFG, make_capture, run

os.environ.setdefault("OMP_NUM_THREADS", "1")


def test_ply_round_trips_in_the_3dgs_layout_with_knn_scales_and_sh_colour(tmp_path):
    import open3d as o3d

    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, (500, 3))
    cols = np.tile([1.0, 0.5, 0.0], (500, 1))
    g = init_gaussians(pts, cols, 1000, 0.9)
    write_splat_ply(tmp_path / "g.ply", g)
    head = (tmp_path / "g.ply").read_bytes().split(b"end_header\n")[0].decode().splitlines()
    assert head[:3] == ["ply", "format binary_little_endian 1.0", "element vertex 500"]
    assert head[3:] == [f"property float {p}" for p in PLY_PROPERTIES]
    names, v = read_splat_ply(tmp_path / "g.ply")
    assert names == list(PLY_PROPERTIES) and v.shape == (500, 17)
    col = {n: v[:, i] for i, n in enumerate(names)}
    assert np.allclose(np.c_[col["x"], col["y"], col["z"]], pts, atol=1e-6)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    knn = np.sort(d, 1)[:, 1:4].mean(1)                      # brute force, self excluded
    knn = np.minimum(knn, 3 * np.median(knn))                 # the documented cap on stray points
    for k in range(3):
        assert np.allclose(np.exp(col[f"scale_{k}"]), knn, rtol=1e-5)
    assert np.allclose(np.c_[col["f_dc_0"], col["f_dc_1"], col["f_dc_2"]], [0.5 / SH_C0, 0, -0.5 / SH_C0], atol=1e-5)
    assert np.allclose(1 / (1 + np.exp(-col["opacity"])), 0.9, atol=1e-6)
    assert np.allclose(np.c_[col["rot_0"], col["rot_1"], col["rot_2"], col["rot_3"]], [1, 0, 0, 0])
    assert np.allclose(np.c_[col["nx"], col["ny"], col["nz"]], 0)
    pc = o3d.io.read_point_cloud(str(tmp_path / "g.ply"))     # an independent reader agrees on the positions
    assert np.allclose(np.asarray(pc.points), pts, atol=1e-6)
    sub = init_gaussians(pts, cols, 100, 0.9)                 # the cap subsamples, deterministically
    assert len(sub["means"]) == 100 and np.array_equal(sub["means"], init_gaussians(pts, cols, 100, 0.9)["means"])


def _ring(n, radius=1.0):
    Rs, Cs = [], []
    for k in range(n):
        a = 2 * np.pi * k / n
        eye = np.array([radius * np.cos(a), radius * np.sin(a), 1.5])
        R, t = look_at(eye, np.zeros(3), np.array([0.0, 0.0, 1.0]))
        Rs.append(R)
        Cs.append(-R.T @ t)
    return np.array(Rs), np.array(Cs)


def _second_diff(x):
    return np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1)


@pytest.mark.parametrize("closed", [True, False])
def test_path_starts_at_the_first_camera_and_is_smooth(closed):
    R, C = _ring(8)
    if not closed:                       # a half ring: the cameras do not come back
        R, C = R[:4], C[:4]
    Rp, Cp, is_closed = camera_path(R, C, 36)
    assert is_closed == closed and Rp.shape == (36, 3, 3) and Cp.shape == (36, 3)
    assert np.allclose(Rp[0], R[0], atol=1e-6) and np.allclose(Cp[0], C[0], atol=1e-6)
    assert np.allclose(Rp @ Rp.transpose(0, 2, 1), np.eye(3), atol=1e-9)
    if not closed:
        assert np.allclose(Cp[-1], C[-1], atol=1e-6) and np.allclose(Rp[-1], R[-1], atol=1e-6)
    seq = np.concatenate([Cp, Cp[:2]]) if closed else Cp          # the seam of a closed path counts too
    step = np.linalg.norm(np.diff(seq, axis=0), axis=1)
    assert step.max() < 1.5 * step.mean()                          # even speed along the path
    assert _second_diff(seq).max() < 0.25 * step.mean()            # no kinks (a circle: ~ step^2 / r)
    z = np.concatenate([Rp, Rp[:2]])[:, 2] if closed else Rp[:, 2]   # viewing directions turn smoothly too
    assert _second_diff(z).max() < 0.25 * np.linalg.norm(np.diff(z, axis=0), axis=1).mean()
    assert list(tour_order(C[[0, 2, 1, 3]])) == [0, 2, 1, 3]


def test_render_of_a_plane_of_gaussians_lands_where_the_camera_projects_it():
    """A red unit square of Gaussians at z = 0 seen from (0, 0, -2) looking at +z, f = 50 px, 64 x 64: it
    covers u, v in 31.5 +- 12.5 px, red inside, black outside."""
    u = np.linspace(-0.5, 0.5, 41)
    pts = np.stack(np.meshgrid(u, u), -1).reshape(-1, 2)
    pts = np.c_[pts, np.zeros(len(pts))]
    g = init_gaussians(pts, np.tile([1.0, 0.0, 0.0], (len(pts), 1)), 10000, 0.9)
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 31.5], [0, 0, 1]])
    img = render_path(g, np.eye(3)[None], np.array([[0.0, 0.0, -2.0]]), K, 64, 64)[0]
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    assert (img[22:42, 22:42, 0] > 200).all() and (img[22:42, 22:42, 1:] < 30).all()
    lit = np.argwhere(img[..., 0] > 100)
    assert abs(lit[:, 0].min() - 19) <= 1 and abs(lit[:, 0].max() - 44) <= 1
    assert abs(lit[:, 1].min() - 19) <= 1 and abs(lit[:, 1].max() - 44) <= 1
    assert img[:12].max() == 0 and img[:, :12].max() == 0
    W, H, Kp = path_intrinsics(640, 427, K, 256)
    assert (W, H) == (256, 170) and W % 2 == 0 == H % 2


def test_mp4_decodes_with_every_frame_and_is_deterministic(tmp_path):
    import imageio_ffmpeg

    rng = np.random.default_rng(0)
    frames = (rng.random((7, 48, 64, 3)) * 255).astype(np.uint8)
    write_mp4(tmp_path / "a.mp4", frames, 12)
    write_mp4(tmp_path / "b.mp4", frames, 12)
    assert (tmp_path / "a.mp4").read_bytes() == (tmp_path / "b.mp4").read_bytes()
    gen = imageio_ffmpeg.read_frames(str(tmp_path / "a.mp4"))
    meta = next(gen)
    got = [np.frombuffer(f, np.uint8) for f in gen]
    assert tuple(meta["size"]) == (64, 48) and len(got) == 7 and got[0].size == 48 * 64 * 3


def test_stage_writes_gaussians_and_novel_views_listed_in_the_manifest_and_the_same_twice(tmp_path):
    import imageio_ffmpeg

    cams = make_capture(tmp_path, n_views=4)
    cfg = dataclasses.replace(CFG, long_side=64, num_depth=12, novel_frames=6, novel_long_side=64)
    s = run(tmp_path, cfg=cfg)["scenes"]["cap"]
    out = tmp_path / "data" / "reconstructions" / "cap"
    files = {f["path"]: f for f in s["files"]}
    assert {"gaussians.ply", "novel_views/", "novel_views.mp4"} <= set(files)
    assert files["gaussians.ply"]["units"] == "arbitrary (SfM)" and "not fitted" in files["gaussians.ply"]["what"]
    assert not [m for m in s["missing"] if m["product"] in ("gaussians", "novel views")]
    names, v = read_splat_ply(out / "gaussians.ply")
    assert names == list(PLY_PROPERTIES) and len(v) == files["gaussians.ply"]["gaussians"] == min(
        s["fused_points"]["plane_sweep"], cfg.splat_max_gaussians)
    pngs = sorted((out / "novel_views").glob("*.png"))
    assert len(pngs) == 6
    vc = json.loads((out / "novel_views" / "cameras.json").read_text())
    first = next(c for c in cams if c.view == vc["through_views"][0])
    assert np.allclose(np.array(vc["frames"][0])[:3, :3], first.R, atol=1e-6)
    assert np.allclose(np.array(vc["frames"][0])[:3, 3], first.t, atol=1e-6)
    gen = imageio_ffmpeg.read_frames(str(out / "novel_views.mp4"))
    meta = next(gen)
    assert tuple(meta["size"]) == (vc["width"], vc["height"]) and sum(1 for _ in gen) == 6
    from PIL import Image

    im = np.asarray(Image.open(pngs[0]))
    assert im.shape == (vc["height"], vc["width"], 3) and im.std() > 5        # the textured plane, not blank
    snap = {p.name: p.read_bytes() for p in [out / "gaussians.ply", out / "novel_views.mp4", *pngs]}
    d = tmp_path / "data"
    from reconbench.families.mvs.config import MVSConfig
    from reconbench.reconstruct.run import reconstruct_source

    reconstruct_source("cap", cfg, MVSConfig(), d / "scenes", d / "poses", d / "models" / "mvs", out, reuse=False)
    assert snap == {p.name: p.read_bytes() for p in [out / "gaussians.ply", out / "novel_views.mp4", *pngs]}
    e = export_scene(tmp_path, "cap", "splat", tmp_path / "export")
    assert e["gaussians"] == len(v) and e["properties"] == list(PLY_PROPERTIES)
    assert (tmp_path / "export" / "gaussians.ply").read_bytes() == (out / "gaussians.ply").read_bytes()

    from reconbench.reconstruct.report import section

    text = section(tmp_path / "data" / "reconstructions", tmp_path / "figures" / "scenes")
    assert "[novel views of cap (MP4)](figures/scenes/cap_novel_views.mp4)" in text
    assert "![novel views of cap](figures/scenes/cap_novel_views.png)" in text
    assert (tmp_path / "figures" / "scenes" / "cap_novel_views.mp4").is_file()


def test_a_scene_without_a_fused_cloud_lists_gaussians_and_novel_views_as_missing(tmp_path):
    from reconbench.reconstruct.export import ExportError
    from reconbench.reconstruct.gaussians import splat_products
    from reconbench.reconstruct.run import Products

    make_capture(tmp_path, registered=1, n_views=3)
    s = run(tmp_path)["scenes"]["cap"]
    missing = {m["product"]: m["reason"] for m in s["missing"]}
    assert "1 registered view(s)" in missing["gaussians"] and "novel views" in missing
    assert not any(f["path"].startswith(("gaussians", "novel_views")) for f in s["files"])
    with pytest.raises(ExportError, match="no gaussians.ply"):
        export_scene(tmp_path, "cap", "splat", tmp_path / "x")
    out = Products(tmp_path / "p", "")
    splat_products(out, "empty", [], np.zeros((0, 3)), np.zeros((0, 3)), "fused_x.ply", "metres", CFG)
    assert [m["product"] for m in out.missing] == ["gaussians", "novel views"] and out.files == []

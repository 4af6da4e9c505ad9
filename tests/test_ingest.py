"""Unit tests of the ingest stage library on small hand-made inputs with known answers."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from PIL import Image

from reconbench.config import ConfigError, from_dict
from reconbench.ingest import IngestConfig, IngestContext, IngestError, SourceConfig, detect_format, run_ingest
from reconbench.ingest.common import up_from_cameras
from reconbench.ingest.readers.colmap import colmap_intrinsics, read_colmap
from reconbench.ingest.readers.images import read_images
from reconbench.ingest.readers.middlebury import parse_bbox, parse_par_file, resize_disparity
from reconbench.ingest.readers.pointcloud import read_pointcloud
from reconbench.ingest.readers.rgbd import decode_nyu_depth, decode_sun_depth, read_pgm_little_endian
from reconbench.ingest.readers.strecha import parse_strecha_camera, read_strecha
from reconbench.scene import Camera, Scene, look_at, read_cameras, read_scene_info
from reconbench.synthetic.ring_scene import MeshRenderer, RingSceneConfig, build_ring_scene, render_mesh

TINY_RING = {"n_views": 4, "width": 64, "height": 48, "n_objects": 3}


def cfg_of(sources: list[dict], **kw) -> IngestConfig:
    return from_dict(IngestConfig, {"sources": sources, **kw}, "ingest")


def ctx_for(root: Path, **kw) -> IngestContext:
    return IngestContext(seed=0, repo_root=root, **kw)


def noise_image(w: int, h: int, seed: int = 0) -> Image.Image:
    return Image.fromarray(np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8))


def project(cam: Camera, X: np.ndarray) -> tuple[np.ndarray, float]:
    x = cam.R @ X + cam.t
    return (cam.K @ x)[:2] / x[2], x[2]


# --------------------------------------------------------------------------- config and registry

def test_unknown_kind_lists_valid_kinds():
    with pytest.raises(ConfigError) as e:
        cfg_of([{"name": "a", "kind": "photogrammetry", "path": "x"}])
    msg = str(e.value)
    assert "photogrammetry" in msg and "strecha" in msg and "synthetic_ring" in msg and "pointcloud" in msg


def test_unknown_source_key_and_option_are_errors(tmp_path):
    with pytest.raises(ConfigError, match="valid keys"):
        cfg_of([{"name": "a", "kind": "images", "paht": "x"}])
    cfg = cfg_of([{"name": "r", "kind": "synthetic_ring", "options": {"n_veiws": 3}}])
    with pytest.raises(ConfigError, match="n_veiws.*valid keys"):
        run_ingest(cfg, tmp_path / "scenes", seed=0, repo_root=tmp_path)


def test_duplicate_source_names_rejected():
    with pytest.raises(ConfigError, match="duplicate source name"):
        cfg_of([{"name": "a", "kind": "synthetic_ring"}, {"name": "a", "kind": "synthetic_ring"}])


def test_path_required_for_file_kinds():
    with pytest.raises(ConfigError, match="needs a `path`"):
        cfg_of([{"name": "a", "kind": "strecha"}])


# --------------------------------------------------------------------------- images

def make_photo_folder(folder: Path, n: int, size=(40, 30)) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        noise_image(*size, seed=i).save(folder / f"p{i}.jpg", quality=95)


def test_images_exif_orientation_downscale_and_focal(tmp_path):
    folder = tmp_path / "photos"
    make_photo_folder(folder, 2)
    # 200x100 image, red marker at the top-left; EXIF orientation 6 = rotate 90 degrees clockwise to display
    arr = np.zeros((100, 200, 3), np.uint8)
    arr[:20, :20] = (255, 0, 0)
    exif = Image.Exif()
    exif[0x0112] = 6
    exif.get_ifd(0x8769)[0xA405] = 28  # 35 mm-equivalent focal length
    Image.fromarray(arr).save(folder / "p9_rot.jpg", exif=exif, quality=95)
    src = SourceConfig("photos", "images", "photos")
    names = read_images(src, tmp_path / "scenes", ctx_for(tmp_path, max_image_size=50))
    scene = Scene.open(tmp_path / "scenes" / names[0])
    assert scene.cameras() == [] and not scene.info.has_gt_cameras
    img = scene.load_image(2)
    assert img.shape == (50, 25, 3)  # rotated to portrait 100x200, then long side 200 -> 50
    assert img[1, -2, 0] > 180 and img[1, -2, 1] < 80  # marker now top-right after a clockwise turn
    view = scene.info.extra["views"][2]
    assert view["focal_35mm"] == 28.0
    assert view["focal_px_prior"] == pytest.approx(28 / 36 * 50)
    assert scene.load_image(0).shape == (30, 40, 3)  # small images keep their size


def test_images_truncated_file_named(tmp_path, caplog):
    folder = tmp_path / "photos"
    make_photo_folder(folder, 4)
    data = (folder / "p2.jpg").read_bytes()
    (folder / "p2.jpg").write_bytes(data[: len(data) // 2])
    src = SourceConfig("photos", "images", "photos")
    with pytest.raises(IngestError, match="p2.jpg"):
        read_images(src, tmp_path / "s1", ctx_for(tmp_path))
    src_skip = SourceConfig("photos", "images", "photos", options={"skip_bad": True})
    with caplog.at_level(logging.WARNING, logger="reconbench.ingest"):
        read_images(src_skip, tmp_path / "s2", ctx_for(tmp_path))
    info = read_scene_info(tmp_path / "s2" / "photos")
    assert [v["file"] for v in info.extra["views"]] == ["p0.jpg", "p1.jpg", "p3.jpg"]
    assert info.extra["skipped"][0]["file"] == "p2.jpg"
    assert any("p2.jpg" in r.getMessage() for r in caplog.records)


def test_images_too_few_names_folder(tmp_path):
    make_photo_folder(tmp_path / "two", 2)
    with pytest.raises(IngestError, match=r"two.*at least 3"):
        read_images(SourceConfig("two", "images", "two"), tmp_path / "s", ctx_for(tmp_path))


# --------------------------------------------------------------------------- strecha

def write_strecha_camera(path: Path, cam: Camera) -> None:
    """The Strecha layout: K, distortion, R camera-to-world (= R_wc^T), centre C, size."""
    Rc2w = cam.R.T
    rows = [cam.K[0], cam.K[1], cam.K[2], [0, 0, 0], Rc2w[0], Rc2w[1], Rc2w[2], cam.center]
    text = "\n".join(" ".join(f"{v:.12g}" for v in r) for r in rows) + f"\n{cam.width} {cam.height}\n"
    path.write_text(text)


def make_strecha(root: Path, n: int = 3) -> list[Camera]:
    (root / "images").mkdir(parents=True)
    (root / "gt_dense_cameras").mkdir()
    cams = []
    for i in range(n):
        R, t = look_at(np.array([5.0 * np.cos(i), 5.0 * np.sin(i), 1.0]), np.zeros(3))
        cam = Camera(i, 64, 48, 60.0, 61.0, 31.5, 23.5, R, t)
        noise_image(64, 48, i).save(root / "images" / f"{i:04d}.jpg")
        write_strecha_camera(root / "gt_dense_cameras" / f"{i:04d}.jpg.camera", cam)
        cams.append(cam)
    return cams


def test_strecha_reader_converts_camera_to_world_and_scales(tmp_path):
    truth = make_strecha(tmp_path / "st")
    names = read_strecha(SourceConfig("st", "strecha", "st"), tmp_path / "s", ctx_for(tmp_path, max_image_size=32))
    cams = read_cameras(tmp_path / "s" / names[0] / "cameras.parquet")
    assert len(cams) == 3 and all(c.source == "gt" for c in cams)
    for c, g in zip(cams, truth):
        assert (c.width, c.height) == (32, 24)
        assert c.fx == pytest.approx(30.0) and c.fy == pytest.approx(30.5)
        assert c.cx == pytest.approx(15.5) and c.cy == pytest.approx(11.5)  # (31.5 + 0.5) / 2 - 0.5
        np.testing.assert_allclose(c.R, g.R, atol=1e-9)
        np.testing.assert_allclose(c.center, g.center, atol=1e-9)
        uv, z = project(c, np.zeros(3))  # all cameras look at the origin: it lands in the image centre
        assert z > 0 and np.allclose(uv, [15.5, 11.5], atol=1e-6)
    assert Scene.open(tmp_path / "s" / "st").load_image(0).shape == (24, 32, 3)


def test_strecha_missing_and_malformed_camera_named(tmp_path):
    make_strecha(tmp_path / "st")
    (tmp_path / "st" / "gt_dense_cameras" / "0001.jpg.camera").unlink()
    with pytest.raises(IngestError, match="0001.jpg.camera.*missing"):
        read_strecha(SourceConfig("st", "strecha", "st"), tmp_path / "s1", ctx_for(tmp_path))
    bad = tmp_path / "st" / "gt_dense_cameras" / "0002.jpg.camera"
    bad.write_text("\n".join(bad.read_text().splitlines()[:7]))  # drop C and size
    with pytest.raises(IngestError, match="0002.jpg.camera.*malformed"):
        parse_strecha_camera(bad)
    bad.write_text(bad.read_text().replace("0 0 0", "0 zero 0"))
    with pytest.raises(IngestError, match="0002.jpg.camera.*non-numeric"):
        parse_strecha_camera(bad)


# --------------------------------------------------------------------------- middlebury parsing

def test_middlebury_par_and_bbox(tmp_path):
    par = tmp_path / "x_par.txt"
    R = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])  # det +1
    line = "a.png 100 0 10 0 110 20 0 0 1 " + " ".join(map(str, R.ravel())) + " 0.1 0.2 0.3"
    par.write_text(f"1\n{line}\n")
    [(name, K, R2, t)] = parse_par_file(par)
    assert name == "a.png" and K[1, 1] == 110 and np.allclose(R2, R) and np.allclose(t, [0.1, 0.2, 0.3])
    par.write_text(f"2\n{line}\n")
    with pytest.raises(IngestError, match="x_par.txt.*2 views but 1"):
        parse_par_file(par)
    par.write_text(f"1\n{line[:-4]}\n")
    with pytest.raises(IngestError, match=r"x_par.txt:2"):
        parse_par_file(par)
    readme = tmp_path / "README.txt"
    readme.write_text("box is\n(-0.5 1e-2 3)\n(1, 2, 3.5)\n")
    assert parse_bbox(readme) == [[-0.5, 0.01, 3.0], [1.0, 2.0, 3.5]]


def test_resize_disparity_scales_values_and_keeps_unknowns():
    d = np.full((30, 40), 8.0, np.float32)
    d[:, :10] = np.nan  # unknown left strip
    r = resize_disparity(d, 20, 15)
    assert r.shape == (15, 20)
    assert np.all(np.isnan(r[:, :5])) and np.allclose(r[:, 5:], 4.0)  # half the width -> half the disparity


# --------------------------------------------------------------------------- rgbd

def test_nyu_decoding_known_values():
    raw = np.array([[741.2, 2047, 1100], [0, 1000, 500]])
    d = decode_nyu_depth(raw)
    assert d.dtype == np.float32
    assert d[0, 0] == pytest.approx(1.0, abs=1e-6)
    assert np.isnan(d[0, 1]) and np.isnan(d[0, 2])  # invalid marker and past the asymptote
    assert d[1, 0] == pytest.approx(351.3 / 1092.5)
    assert d[1, 1] == pytest.approx(351.3 / 92.5) and d[1, 2] == pytest.approx(351.3 / 592.5)


def test_sun_decoding_bit_rotation():
    metres = np.array([0.5, 2.5, 9.999])
    stored = np.array([((int(m * 1000) << 3) | (int(m * 1000) >> 13)) & 0xFFFF for m in metres], np.uint16)
    np.testing.assert_allclose(decode_sun_depth(stored[None]), [[0.5, 2.5, 9.999]], rtol=1e-6)
    assert np.isnan(decode_sun_depth(np.zeros((1, 1), np.uint16))[0, 0])
    # without the rotation 2.5 m would read as 20 m
    assert stored[1] / 1000 == pytest.approx(20.0)


def test_pgm_read_as_little_endian(tmp_path):
    values = np.array([[1, 256, 700], [2047, 0, 65535]], dtype="<u2")
    p = tmp_path / "d.pgm"
    p.write_bytes(b"P5\n# kinect\n3 2\n65535\n" + values.tobytes())
    np.testing.assert_array_equal(read_pgm_little_endian(p), values)
    p.write_bytes(b"P5 3 2 65535\n" + values.tobytes()[:-3])
    with pytest.raises(IngestError, match="d.pgm.*truncated"):
        read_pgm_little_endian(p)


# --------------------------------------------------------------------------- point clouds

def test_pointcloud_file_and_folder(tmp_path):
    pts = np.array([[0, 0, 0], [1, 2, 3], [-1, 0.5, 2]], float)
    (tmp_path / "clouds").mkdir()
    np.savetxt(tmp_path / "clouds" / "a.xyz", pts)
    np.savetxt(tmp_path / "clouds" / "b b.xyz", pts * 2, header="a comment")
    names = read_pointcloud(SourceConfig("t", "pointcloud", "clouds"), tmp_path / "s", ctx_for(tmp_path))
    assert names == ["t_a", "t_b_b"]
    cloud = o3d.io.read_point_cloud(str(tmp_path / "s" / "t_b_b" / "geometry" / "points.ply"))
    np.testing.assert_allclose(np.asarray(cloud.points), pts * 2)
    info = read_scene_info(tmp_path / "s" / "t_a")
    assert info.extra["run_sfm"] is False and info.extra["n_points"] == 3
    assert read_pointcloud(SourceConfig("one", "pointcloud", "clouds/a.xyz"), tmp_path / "s2",
                           ctx_for(tmp_path)) == ["one"]
    (tmp_path / "clouds" / "bad.xyz").write_text("1 2 x\n")
    with pytest.raises(IngestError, match="bad.xyz"):
        read_pointcloud(SourceConfig("t", "pointcloud", "clouds"), tmp_path / "s3", ctx_for(tmp_path))


# --------------------------------------------------------------------------- colmap

def make_colmap(root: Path) -> None:
    (root / "sparse").mkdir(parents=True)
    (root / "images").mkdir()
    (root / "sparse" / "cameras.txt").write_text("# cams\n1 PINHOLE 64 48 50 52 32.5 24.5\n")
    # quaternion (w, x, y, z) of 90 degrees about z; t = (1, 2, 3)
    (root / "sparse" / "images.txt").write_text(
        "# images\n1 0.7071067811865476 0 0 0.7071067811865476 1 2 3 1 a.png\n10.0 20.0 7\n")
    (root / "sparse" / "points3D.txt").write_text("# points\n7 0.5 0.25 4.0 255 0 0 0.1 1 0\n")
    noise_image(64, 48).save(root / "images" / "a.png")


def test_colmap_reader(tmp_path):
    make_colmap(tmp_path / "proj")
    names = read_colmap(SourceConfig("c", "colmap", "proj/sparse"), tmp_path / "s", ctx_for(tmp_path))
    [cam] = read_cameras(tmp_path / "s" / names[0] / "cameras.parquet")
    np.testing.assert_allclose(cam.R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(cam.t, [1, 2, 3])
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (50, 52, 32.0, 24.0)  # COLMAP (0.5, 0.5) pixel centre shifted
    cloud = o3d.io.read_point_cloud(str(tmp_path / "s" / "c" / "geometry" / "points.ply"))
    np.testing.assert_allclose(np.asarray(cloud.points), [[0.5, 0.25, 4.0]])
    assert read_scene_info(tmp_path / "s" / "c").has_gt_cameras
    assert colmap_intrinsics("SIMPLE_RADIAL", np.array([100, 10.5, 20.5, 0.1])) == (100, 100, 10, 20,
                                                                                    (0.1, 0.0, 0.0, 0.0))
    with pytest.raises(IngestError, match="FISHEYE"):
        colmap_intrinsics("OPENCV_FISHEYE", np.zeros(8))


# --------------------------------------------------------------------------- detect_format

def test_detect_format(tmp_path):
    make_strecha(tmp_path / "st")
    make_colmap(tmp_path / "proj")
    make_photo_folder(tmp_path / "photos", 3)
    (tmp_path / "mb").mkdir()
    (tmp_path / "mb" / "x_par.txt").write_text("0\n")
    (tmp_path / "clouds").mkdir()
    (tmp_path / "clouds" / "a.xyz").write_text("0 0 0\n")
    assert detect_format(tmp_path / "st") == "strecha"
    assert detect_format(tmp_path / "proj") == "colmap"
    assert detect_format(tmp_path / "proj" / "sparse") == "colmap"
    assert detect_format(tmp_path / "photos") == "images"
    assert detect_format(tmp_path / "mb") == "middlebury_mvs"
    assert detect_format(tmp_path / "clouds") == "pointcloud"
    assert detect_format(tmp_path / "clouds" / "a.xyz") == "pointcloud"
    (tmp_path / "empty").mkdir()
    with pytest.raises(IngestError, match="no known layout"):
        detect_format(tmp_path / "empty")


# --------------------------------------------------------------------------- run_ingest

def test_optional_missing_skipped_required_missing_fails(tmp_path, caplog):
    cfg = cfg_of([{"name": "ring", "kind": "synthetic_ring", "options": TINY_RING},
                  {"name": "gone", "kind": "strecha", "path": "nowhere/strecha", "optional": True}])
    with caplog.at_level(logging.INFO, logger="reconbench.ingest"):
        names = run_ingest(cfg, tmp_path / "scenes", seed=0, repo_root=tmp_path)
    assert names == ["ring"] and sorted(p.name for p in (tmp_path / "scenes").iterdir()) == [
        ".benchmark.json", ".contents.json", ".ingest_sources.json", ".source.gone.json", ".source.ring.json",
        ".sources.json", "ring"]
    # the skipped source still has its (empty) digest view, which its reconstruct@gone stage depends on
    assert json.loads((tmp_path / "scenes" / ".source.gone.json").read_text()) == {}
    skips = [r for r in caplog.records if "gone" in r.getMessage()]
    assert len(skips) == 1 and "nowhere/strecha" in skips[0].getMessage()
    cfg = cfg_of([{"name": "gone", "kind": "strecha", "path": "nowhere/strecha"}])
    with pytest.raises(IngestError, match=r"'gone'.*nowhere/strecha.*does not exist"):
        run_ingest(cfg, tmp_path / "scenes", seed=0, repo_root=tmp_path)


def test_duplicate_scene_names_from_two_sources(tmp_path):
    (tmp_path / "clouds").mkdir()
    np.savetxt(tmp_path / "clouds" / "x.xyz", np.eye(3))
    cfg = cfg_of([{"name": "t", "kind": "pointcloud", "path": "clouds"},
                  {"name": "t_x", "kind": "pointcloud", "path": "clouds/x.xyz"}])
    with pytest.raises(IngestError, match="duplicate scene name 't_x'"):
        run_ingest(cfg, tmp_path / "scenes", seed=0, repo_root=tmp_path)


def test_failure_midway_leaves_previous_scenes(tmp_path, monkeypatch):
    import reconbench.ingest.run as run_mod

    scenes = tmp_path / "scenes"
    run_ingest(cfg_of([{"name": "old", "kind": "synthetic_ring", "options": TINY_RING}]), scenes, 0, tmp_path)
    before = {p.relative_to(scenes): p.read_bytes() for p in scenes.rglob("*") if p.is_file()}

    def broken_reader(src, scenes_root, ctx):
        (scenes_root / src.name / "images").mkdir(parents=True)
        (scenes_root / src.name / "images" / "0000.png").write_bytes(b"half")
        raise RuntimeError("disk full")

    real = run_mod.get_reader
    monkeypatch.setattr(run_mod, "get_reader", lambda kind: broken_reader if kind == "synthetic_trees" else real(kind))
    cfg = cfg_of([{"name": "new", "kind": "synthetic_ring", "options": TINY_RING},
                  {"name": "trees", "kind": "synthetic_trees"}])
    with pytest.raises(RuntimeError, match="disk full"):
        run_ingest(cfg, scenes, seed=0, repo_root=tmp_path)
    after = {p.relative_to(scenes): p.read_bytes() for p in scenes.rglob("*") if p.is_file()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenes"]  # no temp folder left behind


# --------------------------------------------------------------------------- renderer and ring scene

def plane(z: float = 0.0, half: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_render_plane_at_known_depth():
    v, f = plane(0.0)
    R, t = look_at(np.array([0.0, 0.0, 2.5]), np.zeros(3), up=np.array([0.0, 1.0, 0.0]))
    cam = Camera(0, 40, 30, 30.0, 30.0, 19.5, 14.5, R, t)
    rgb, depth = render_mesh(v, f, np.full((4, 3), 0.5), cam, light_dir=(0, 0, 1), ambient=0.2)
    np.testing.assert_allclose(depth, 2.5, atol=1e-5)  # z-depth, constant over a fronto-parallel plane
    assert np.all(np.abs(rgb.astype(int) - 128) <= 1)  # grey 0.5 fully lit (normal along the light)


def test_render_tilted_plane_depth_and_miss():
    v, f = plane(0.0, half=3.0)
    eye = np.array([0.0, -4.0, 3.0])
    R, t = look_at(eye, np.zeros(3))
    cam = Camera(0, 48, 36, 40.0, 40.0, 23.5, 17.5, R, t)
    _, depth = render_mesh(v, f, np.ones((4, 3)), cam)
    # analytic: pixel ray X = C + s * R^T K^-1 (u, v, 1); hits z = 0 at s = -C_z / d_z, and s is the z-depth
    u, w = np.meshgrid(np.arange(48.0), np.arange(36.0))
    d = np.stack([(u - 23.5) / 40, (w - 17.5) / 40, np.ones_like(u)], -1) @ R
    s = -eye[2] / d[..., 2]
    X = eye + s[..., None] * d
    inside = (s > 0) & (np.abs(X[..., 0]) < 2.99) & (np.abs(X[..., 1]) < 2.99)
    outside = (s <= 0) | (np.abs(X[..., 0]) > 3.01) | (np.abs(X[..., 1]) > 3.01)
    assert inside.sum() > 500 and outside.sum() > 50
    np.testing.assert_allclose(depth[inside], s[inside], rtol=1e-5)
    assert np.all(np.isnan(depth[outside]))


def test_vertex_colours_interpolate_barycentrically():
    v = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    colors = np.eye(3)  # red, green, blue corners
    R, t = look_at(np.array([0.0, 0.0, 3.0]), np.zeros(3), up=np.array([0.0, 1.0, 0.0]))
    cam = Camera(0, 101, 101, 120.0, 120.0, 50.0, 50.0, R, t)
    rgb, _ = MeshRenderer(v, np.array([[0, 1, 2]]), colors, light_dir=(0, 0, 1)).render(cam)
    for corner, channel in zip(v, range(3)):
        toward = corner * 0.9 + v.mean(0) * 0.1  # just inside the triangle near this corner
        (uu, vv), _ = project(cam, toward)
        px = rgb[int(round(vv)), int(round(uu))].astype(int)
        assert px[channel] > 200 and px.sum() - px[channel] < 60
    (uu, vv), _ = project(cam, v.mean(0))  # centroid: equal thirds
    np.testing.assert_allclose(rgb[int(round(vv)), int(round(uu))], 85, atol=4)


def backproject(cam: Camera, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) of the valid pixels and their (N, 2) pixel coordinates."""
    v, u = np.nonzero(np.isfinite(depth))
    z = depth[v, u].astype(np.float64)
    x_cam = np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], -1)
    return (x_cam - cam.t) @ cam.R, np.stack([u, v], -1)


def test_ring_scene_depth_lies_on_mesh_and_reprojects():
    cfg = RingSceneConfig(n_views=8, width=96, height=72, n_objects=4)
    scene = build_ring_scene(cfg, seed=3)
    renderer = MeshRenderer(scene.vertices, scene.faces, scene.texture)
    (rgb0, d0), (_, d1) = renderer.render(scene.cameras[0]), renderer.render(scene.cameras[1])
    assert 0.3 < np.isfinite(d0).mean() < 0.95  # ground and objects, plus some background
    X, _ = backproject(scene.cameras[0], d0)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)), o3d.core.Tensor(scene.faces.astype(np.uint32)))
    dist = rc.compute_distance(o3d.core.Tensor(X.astype(np.float32))).numpy()
    assert np.percentile(dist, 99) < 2e-3
    # view 0 points seen by view 1: projected z matches view 1's depth where not occluded
    c1 = scene.cameras[1]
    x1 = X @ c1.R.T + c1.t
    uv = (x1 @ c1.K.T)[:, :2] / x1[:, 2:3]
    # inverse depth of a plane is linear in pixel coordinates, so interpolate 1/d bilinearly
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    ok = (x1[:, 2] > 0) & (u0 >= 0) & (u0 < c1.width - 1) & (v0 >= 0) & (v0 < c1.height - 1)
    a, b = uv[ok, 0] - u0[ok], uv[ok, 1] - v0[ok]
    inv = 1.0 / d1
    inv1 = ((1 - a) * (1 - b) * inv[v0[ok], u0[ok]] + a * (1 - b) * inv[v0[ok], u0[ok] + 1]
            + (1 - a) * b * inv[v0[ok] + 1, u0[ok]] + a * b * inv[v0[ok] + 1, u0[ok] + 1])
    rel = np.abs(1.0 / inv1 - x1[ok, 2]) / x1[ok, 2]
    assert ok.sum() > 1000
    assert np.nanmedian(rel) < 1e-3 and np.mean(rel < 0.01) > 0.85
    # textured enough for feature matching: strong local contrast on surfaces
    gray = rgb0.astype(float).mean(-1)
    grad = np.hypot(np.diff(gray, axis=0)[:, :-1], np.diff(gray, axis=1)[:-1])
    assert np.median(grad[np.isfinite(d0[:-1, :-1])]) > 3.0


def test_ring_ingest_deterministic_and_seeded(tmp_path):
    def files(root: Path) -> dict:
        return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}

    cfg = cfg_of([{"name": "ring", "kind": "synthetic_ring", "options": TINY_RING}])
    run_ingest(cfg, tmp_path / "a", seed=5, repo_root=tmp_path)
    run_ingest(cfg, tmp_path / "b", seed=5, repo_root=tmp_path)
    run_ingest(cfg, tmp_path / "c", seed=6, repo_root=tmp_path)
    a, b, c = files(tmp_path / "a"), files(tmp_path / "b"), files(tmp_path / "c")
    assert a == b
    assert a[Path("ring/images/0000.png")] != c[Path("ring/images/0000.png")]
    assert {str(k) for k in a} >= {"ring/scene.json", "ring/cameras.parquet", "ring/images/0003.png",
                                   "ring/depth/0003.npy", "ring/geometry/mesh.ply"}
    scene = Scene.open(tmp_path / "a" / "ring")
    cams = scene.cameras()
    assert [c.image for c in cams] == [f"images/{i:04d}.png" for i in range(4)]
    assert scene.load_depth(0).dtype == np.float32 and scene.load_image(0).shape == (48, 64, 3)
    assert scene.info.has_gt_cameras and scene.info.extra["seed"] == 5
    assert up_from_cameras(cams) == scene.info.up == "z"

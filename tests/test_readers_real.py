"""Readers on the real captures in ../shared/data (see its README).

These tests FAIL (never skip) when ../shared/data is missing: the real-data checks are part of CI.
"""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from PIL import Image

from reconbench.config import REPO_ROOT
from reconbench.ingest import IngestContext, SourceConfig, detect_format
from reconbench.ingest.common import up_from_cameras
from reconbench.ingest.readers.images import read_images
from reconbench.ingest.readers.middlebury import read_middlebury_mvs, read_middlebury_stereo
from reconbench.ingest.readers.pointcloud import read_pointcloud
from reconbench.ingest.readers.rgbd import read_pgm_little_endian, read_rgbd
from reconbench.ingest.readers.strecha import parse_strecha_camera, read_strecha
from reconbench.scene import Camera, Scene

DATA = REPO_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="module")
def data() -> Path:
    assert DATA.is_dir(), f"real data folder {DATA} is missing; the real-data tests need ../shared/data"
    return DATA


def ctx(max_image_size: int = 1600) -> IngestContext:
    return IngestContext(seed=0, max_image_size=max_image_size, repo_root=REPO_ROOT)


def axis_closest_points(a: Camera, b: Camera) -> tuple[np.ndarray, float, float, float]:
    """Midpoint and gap of the closest points of two optical-axis lines, and the ray parameters."""
    da, db = a.R[2], b.R[2]  # third row of world-to-camera R = optical axis in world coordinates
    ca, cb = a.center, b.center
    w = ca - cb
    A, B, C, D, E = da @ da, da @ db, db @ db, da @ w, db @ w
    den = A * C - B * B
    s, t = (B * E - C * D) / den, (A * E - B * D) / den
    pa, pb = ca + s * da, cb + t * db
    return (pa + pb) / 2, float(np.linalg.norm(pa - pb)), s, t


def axes_meeting(cams: list[Camera], min_angle_deg: float = 5.0) -> tuple[list[float], list[np.ndarray]]:
    gaps, mids = [], []
    for a, b in combinations(cams, 2):
        if np.degrees(np.arccos(np.clip(a.R[2] @ b.R[2], -1, 1))) < min_angle_deg:
            continue  # near-parallel axes have an ill-defined closest point
        mid, gap, s, t = axis_closest_points(a, b)
        assert s > 0 and t > 0, "optical axes must meet in front of both cameras"
        gaps.append(gap)
        mids.append(mid)
    return gaps, mids


# fountain: the README's "axes meet within 0.3-0.8 m" (pairs up to ~0.95 m); Herz-Jesus: a facade
# 21-24 m away that the views aim across, so pairs miss by up to ~3.4 m (< 0.2 x the distance)
@pytest.mark.parametrize("folder,max_gap", [("strecha_fountain-P11", 1.0), ("strecha_Herz-Jesus-P8", 3.6)])
def test_strecha_axes_meet_near_object(data, folder, max_gap):
    files = sorted((data / folder / "gt_dense_cameras").glob("*.camera"))
    cams = [parse_strecha_camera(f) for f in files]
    gaps, mids = axes_meeting(cams)
    assert len(gaps) >= 10 and max(gaps) < max_gap, f"axis gaps {sorted(gaps)[-3:]}"
    X = np.median(np.array(mids), axis=0)
    assert all(c.R[2] @ (X - c.center) > 5.0 for c in cams)  # the object is metres in front of every view
    assert up_from_cameras(cams) == "-z"  # Strecha worlds have z pointing down
    # reading R as world-to-camera instead (the wrong convention) puts meeting points behind cameras
    wrong = [Camera(c.view, c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.R.T, -c.R.T @ c.center) for c in cams]
    behind = [min(s, t) < 0 for _, _, s, t in (axis_closest_points(a, b) for a, b in combinations(wrong, 2))]
    assert any(behind)


def test_strecha_ingest_scaled_cameras_reproject(data, tmp_path):
    src = SourceConfig("herz", "strecha", str(data / "strecha_Herz-Jesus-P8"))
    [name] = read_strecha(src, tmp_path, ctx(max_image_size=512))
    scene = Scene.open(tmp_path / name)
    cams = scene.cameras()
    assert len(cams) == 8 and all((c.width, c.height) == (512, 341) for c in cams)
    full = parse_strecha_camera(data / "strecha_Herz-Jesus-P8" / "gt_dense_cameras" / "0000.jpg.camera")
    assert cams[0].fx == pytest.approx(full.fx * 512 / 3072, rel=1e-9)
    assert scene.load_image(0).shape == (341, 512, 3)
    # the point where the optical axes meet is on the facade: every view sees it near the image middle
    _, mids = axes_meeting(cams)
    X = np.median(np.array(mids), axis=0)
    for c in cams:
        x = c.R @ X + c.t
        u, v = (c.K @ x)[:2] / x[2]
        assert x[2] > 1.0 and 0.2 * c.width < u < 0.8 * c.width and 0.2 * c.height < v < 0.8 * c.height


def test_middlebury_temple_axes_and_bbox_reprojection(data, tmp_path):
    src = SourceConfig("temple", "middlebury_mvs", str(data / "middlebury_mvs" / "templeSparseRing"))
    [name] = read_middlebury_mvs(src, tmp_path, ctx())
    scene = Scene.open(tmp_path / name)
    cams = scene.cameras()
    lo, hi = (np.array(b) for b in scene.info.extra["bbox"])
    np.testing.assert_allclose(lo, [-0.073568, 0.021728, -0.012445])
    assert len(cams) == 16 and all(c.source == "gt" for c in cams)
    gaps, mids = axes_meeting(cams)
    margin = 0.03
    inside = [np.all(m > lo - margin) and np.all(m < hi + margin) for m in mids]
    assert np.mean(inside) > 0.9 and np.median(gaps) < 0.03
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    for i, c in enumerate(cams):
        x = corners @ c.R.T + c.t
        uv = (x @ c.K.T)[:, :2] / x[:, 2:3]
        assert np.all(x[:, 2] > 0) and np.all((uv > -5) & (uv < [c.width + 5, c.height + 5]))
        # the lit plaster temple (on a black background) lies inside the projected bounding box
        (u0, v0), (u1, v1) = np.floor(uv.min(0)).astype(int) - 3, np.ceil(uv.max(0)).astype(int) + 3
        img = scene.load_image(i).astype(float).mean(-1)
        bright = img > 60
        in_box = np.zeros_like(bright)
        in_box[max(v0, 0):v1 + 1, max(u0, 0):u1 + 1] = True
        assert bright.sum() > 2000
        assert bright[in_box].sum() / bright.sum() > 0.97, f"view {i}: temple pixels outside the projected bbox"


def test_middlebury_stereo_disparity_consistent(data, tmp_path):
    src = SourceConfig("cones", "middlebury_stereo", str(data / "middlebury_stereo" / "cones"))
    [name] = read_middlebury_stereo(src, tmp_path, ctx())
    scene = Scene.open(tmp_path / name)
    d2 = np.load(tmp_path / name / "geometry" / "disp2.npy")
    d6 = np.load(tmp_path / name / "geometry" / "disp6.npy")
    raw2 = np.asarray(Image.open(data / "middlebury_stereo" / "cones" / "disp2.pgm"))
    assert d2.dtype == np.float32 and d2.shape == (375, 450)
    np.testing.assert_array_equal(np.isnan(d2), raw2 == 0)
    assert 0 < np.nanmin(d2) and np.nanmax(d2) <= 255 / 4
    # left-right consistency: left pixel x with disparity d sits at x - d in the right view, same disparity
    v, u = np.nonzero(np.isfinite(d2))
    ur = np.rint(u - d2[v, u]).astype(int)
    ok = ur >= 0
    agree = np.abs(d6[v[ok], ur[ok]] - d2[v[ok], u[ok]]) <= 1.0
    assert np.nanmean(agree) > 0.8
    # and the images agree photometrically under that mapping far better than with no shift
    left, right = scene.load_image(0).astype(float), scene.load_image(1).astype(float)
    err = np.abs(left[v[ok], u[ok]] - right[v[ok], ur[ok]]).mean()
    err0 = np.abs(left[v[ok], u[ok]] - right[v[ok], u[ok]]).mean()
    assert err < 0.5 * err0
    cams = scene.cameras()
    assert np.allclose(cams[1].center, [0.1, 0, 0]) and scene.info.extra["run_sfm"] is False


def test_rgbd_frames_decoded_to_plausible_metres(data, tmp_path):
    names = read_rgbd(SourceConfig("rgbd", "rgbd", str(data / "rgbd_real")), tmp_path, ctx())
    assert names == ["rgbd_nyu", "rgbd_sun"]
    for name in names:
        scene = Scene.open(tmp_path / name)
        depth = scene.load_depth(0)
        assert depth.shape == (480, 640) and depth.dtype == np.float32
        valid = np.isfinite(depth)
        assert valid.mean() > 0.6
        assert np.nanmin(depth) > 0.3 and np.nanmax(depth) < 10.0 and 1.0 < np.nanmedian(depth) < 5.0
        [cam] = scene.cameras()
        assert (cam.fx, cam.cx, cam.cy) == (525.0, 319.5, 239.5) and np.allclose(cam.R, np.eye(3))
        assert scene.info.extra["run_sfm"] is False
    raw = read_pgm_little_endian(data / "rgbd_real" / "NYU_depth.pgm")
    nyu = Scene.open(tmp_path / "rgbd_nyu").load_depth(0)
    assert np.all(np.isnan(nyu[raw == 2047])) and (raw == 2047).any()


def test_tree_pointclouds(data, tmp_path):
    names = read_pointcloud(SourceConfig("trees", "pointcloud", str(data / "tree_pointclouds_real")), tmp_path, ctx())
    assert len(names) == 6 and "trees_tree1" in names
    for name in names:
        cloud = o3d.io.read_point_cloud(str(tmp_path / name / "geometry" / "points.ply"))
        n = len(cloud.points)
        assert 6000 <= n <= 30000  # the README's '7k-29k points' (tree13 has 6992)
        pts = np.asarray(cloud.points)
        assert 2.0 < np.ptp(pts[:, 2]) < 40.0  # a tree is metres tall, Z up


def test_sacre_coeur_images_unposed(data, tmp_path):
    src = SourceConfig("sc", "images", str(data / "sacre_coeur_unposed" / "mapping"))
    [name] = read_images(src, tmp_path, ctx(max_image_size=800))
    scene = Scene.open(tmp_path / name)
    assert len(scene.image_paths()) == 10 and scene.cameras() == []
    sizes = [Image.open(p).size for p in scene.image_paths()]
    assert max(max(s) for s in sizes) == 800 and min(min(s) for s in sizes) > 400


def test_detect_format_on_real_folders(data):
    assert detect_format(data / "strecha_fountain-P11") == "strecha"
    assert detect_format(data / "middlebury_mvs" / "templeSparseRing") == "middlebury_mvs"
    assert detect_format(data / "middlebury_stereo" / "cones") == "middlebury_stereo"
    assert detect_format(data / "rgbd_real") == "rgbd"
    assert detect_format(data / "tree_pointclouds_real") == "pointcloud"
    assert detect_format(data / "sacre_coeur_unposed" / "mapping") == "images"


def test_repo_params_sources_all_ingest(data, tmp_path):
    """params.yaml's default profile, images shrunk for speed: every real source reads, none is skipped."""
    from reconbench.config import from_dict, load_raw, resolve
    from reconbench.ingest import IngestConfig, run_ingest

    raw = load_raw(REPO_ROOT / "params.yaml")
    for profile in ("tiny", "large"):
        from_dict(IngestConfig, resolve(raw, profile)["ingest"], f"params.yaml {profile}")
    base = resolve(raw, "default")["ingest"]
    base["max_image_size"] = 256
    # the procedural training sets have their own tests (test_trees.py, test_mvs_data.py)
    base["sources"] = [s for s in base["sources"] if s["kind"] not in ("synthetic_trees", "synthetic_tabletop")]
    ring = next(s for s in base["sources"] if s["kind"] == "synthetic_ring")
    ring["options"].update(n_views=3, width=64, height=48)
    names = run_ingest(from_dict(IngestConfig, base, "params.yaml default"), tmp_path / "scenes", seed=0)
    # 14 scenes + 45 mOSD tabletop frames + 3 NYU frames (one scene per RGB-D frame)
    assert len(names) == 62 and {"ring", "fountain_p11", "herzjesu_p8", "temple_sparse_ring", "cones",
                                 "rgbd_real_nyu", "rgbd_real_sun", "sacre_coeur", "trees_real_tree1",
                                 "osd_tabletop_learn0", "osd_tabletop_learn44", "nyu_frames_00100"} <= set(names)
    for name in names:
        scene = Scene.open(tmp_path / "scenes" / name)
        assert scene.name == name and scene.info.units == "metres"
        for p in scene.image_paths():
            assert max(Image.open(p).size) <= 256

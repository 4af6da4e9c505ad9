"""Tabletop scenes, view selection, depth ranges, sample building and loading, bad input, real data."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from reconbench.config import ConfigError, from_dict
from reconbench.families import StageContext
from reconbench.families.mvs import data, dataset
from reconbench.families.mvs.config import MVSConfig
from reconbench.scene import Camera, Scene, SceneError, look_at, read_cameras, write_cameras
from reconbench.synthetic import tabletop

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"
TINY = {"n_scenes": 3, "views": 6, "width": 48, "height": 32, "objects": [2, 3], "supersample": 1}


@pytest.fixture(scope="module")
def scenes_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("mvs") / "data" / "scenes"
    names = tabletop.ingest(SimpleNamespace(name="tt", options=dict(TINY)), root, SimpleNamespace(seed=0))
    assert names == ["tt_00", "tt_01", "tt_02"]
    return root


def tiny_cfg(**data_overrides) -> MVSConfig:
    d = {"height": 32, "width": 48, "size_multiple": 16, "n_src": 2, "val_scenes": 1, "test_scenes": 1,
         "real_scenes": [], "stereo_scenes": [], **data_overrides}
    return from_dict(MVSConfig, {"data": d}, "mvs")


# ----------------------------------------------------------------------------- tabletop

def test_tabletop_is_deterministic_and_depth_lies_on_the_mesh(scenes_root, tmp_path):
    import open3d as o3d

    again = tabletop.ingest(SimpleNamespace(name="tt", options={**TINY, "n_scenes": 1}), tmp_path, SimpleNamespace(seed=0))
    a, b = scenes_root / "tt_00", tmp_path / again[0]
    assert (a / "images" / "0003.png").read_bytes() == (b / "images" / "0003.png").read_bytes()
    assert np.array_equal(np.load(a / "depth" / "0003.npy"), np.load(b / "depth" / "0003.npy"), equal_nan=True)
    other = tabletop.ingest(SimpleNamespace(name="x", options={**TINY, "n_scenes": 1}), tmp_path, SimpleNamespace(seed=1))
    assert (tmp_path / other[0] / "images" / "0003.png").read_bytes() != (a / "images" / "0003.png").read_bytes()

    scene = Scene.open(a)
    cams = scene.cameras()
    assert len(cams) == 6 and scene.info.kind == "synthetic_tabletop"
    mesh = o3d.t.geometry.TriangleMesh.from_legacy(o3d.io.read_triangle_mesh(str(a / "geometry" / "mesh.ply")))
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(mesh)
    for i in (0, 4):
        d = scene.load_depth(i)
        assert d.shape == (32, 48) and np.isfinite(d).mean() > 0.5
        from reconbench.families.mvs.fusion import backproject

        X = backproject(np.nan_to_num(d), cams[i].K, cams[i].world_to_cam)[np.isfinite(d)]
        dist = rs.compute_distance(o3d.core.Tensor(X.astype(np.float32))).numpy()
        assert np.percentile(dist, 99) < 1e-4  # z-depth (not ray length) of the true surface
        img = scene.load_image(i)
        assert img.shape == (32, 48, 3) and img.max() > 100


def test_tabletop_options_are_checked():
    with pytest.raises(ConfigError, match="valid keys"):
        tabletop.ingest(SimpleNamespace(name="t", options={"n_scene": 2}), Path("/nonexistent"), SimpleNamespace(seed=0))
    with pytest.raises(ValueError, match="elevation"):
        tabletop.TabletopConfig(elevation_deg=(50.0, 20.0))


# ----------------------------------------------------------------------------- view selection, ranges

def test_view_selection_score_known_angles():
    # one point at the origin; cameras on a circle of radius 1 at 0, 5 and 30 degrees around it
    ang = np.radians([0.0, 5.0, 30.0])
    centers = np.stack([np.sin(ang), np.zeros(3), -np.cos(ang)], axis=1)
    pts = np.zeros((1, 3))
    vis = np.ones((3, 1), bool)
    S = dataset.view_selection_scores(pts, vis, centers, theta0_deg=5, sigma1_deg=1, sigma2_deg=10)
    assert S[0, 1] == pytest.approx(1.0)                               # theta = theta0
    assert S[0, 2] == pytest.approx(np.exp(-(30 - 5) ** 2 / 200))      # sigma2 side
    assert S[1, 2] == pytest.approx(np.exp(-(25 - 5) ** 2 / 200))
    assert np.all(np.diag(S) == 0) and np.allclose(S, S.T)
    vis[2] = False
    S2 = dataset.view_selection_scores(pts, vis, centers)
    assert S2[0, 2] == 0 and dataset.ranked_views(S2, 0, 1e-3) == [1]


def test_view_selection_small_angle_side_uses_sigma1():
    ang = np.radians([0.0, 3.0])
    centers = np.stack([np.sin(ang), np.zeros(2), -np.cos(ang)], axis=1)
    S = dataset.view_selection_scores(np.zeros((1, 3)), np.ones((2, 1), bool), centers, 5, 1, 10)
    assert S[0, 1] == pytest.approx(np.exp(-4 / 2))


def test_depth_range_percentiles_and_margin():
    z = np.concatenate([np.linspace(1, 2, 101), [np.nan, -1]])
    lo, hi = dataset.depth_range(z, (0, 100), 0.1)
    assert lo == pytest.approx(0.9) and hi == pytest.approx(2.1)
    assert all(np.isnan(dataset.depth_range(np.array([np.nan, 1.0]), (0, 100), 0.1)))


# ----------------------------------------------------------------------------- build + load

def test_build_and_load_samples(scenes_root, tmp_path):
    ctx = StageContext(root=scenes_root.parent.parent, family="mvs")
    summary = dataset.build(tiny_cfg(), ctx)
    assert set(summary["splits"]) == {"train", "val", "test"}
    assert summary["splits"]["test"]["scenes"] == ["tt_02"] and summary["splits"]["train"]["scenes"] == ["tt_00"]
    a = data.load_samples(ctx.dataset, "test")
    n = len(a)
    assert a.images.shape == (n, 3, 3, 32, 48) and a.images.dtype == np.float32
    assert a.intrinsics.shape == (n, 3, 3, 3) and a.extrinsics.shape == (n, 3, 4, 4) and a.depth_gt.shape == (n, 32, 48)
    assert 0 <= a.images.min() and a.images.max() <= 1
    assert np.all(a.depth_min > 0) and np.all(a.depth_max > a.depth_min)
    for i in range(n):
        assert a.ref_view[i] not in a.src_views[i] and len(set(a.src_views[i])) == 2
    # the stored reference is the scene's view, its depth and camera unchanged (stored at native size)
    sc = Scene.open(scenes_root / "tt_02")
    v = int(a.ref_view[0])
    assert np.array_equal(a.depth_gt[0], sc.load_depth(v), equal_nan=True)
    assert np.allclose(a.extrinsics[0, 0], sc.cameras()[v].world_to_cam, atol=1e-6)
    assert np.allclose(a.images[0, 0], sc.load_image(v).transpose(2, 0, 1) / 255.0, atol=1e-6)
    # most GT depths lie inside the sample's hypothesis range (1-99 percentiles + margin)
    inside = (a.depth_gt >= a.depth_min[:, None, None]) & (a.depth_gt <= a.depth_max[:, None, None])
    assert inside.sum() / np.isfinite(a.depth_gt).sum() > 0.97
    views = data.scene_views(a, "tt_02")
    assert list(views["view"]) == sorted(views["view"])
    with pytest.raises(data.DatasetError, match="available"):
        data.load_samples(ctx.dataset, "nope")


def test_bad_inputs_are_skipped_or_rejected(scenes_root, tmp_path):
    import shutil

    root = tmp_path / "data" / "scenes"
    for n in ("tt_00", "tt_01", "tt_02"):
        shutil.copytree(scenes_root / n, root / n)
    # an all-black reference image in tt_00 view 1
    from PIL import Image

    Image.fromarray(np.zeros((32, 48, 3), np.uint8)).save(root / "tt_00" / "images" / "0001.png")
    # a camera of tt_01 turned to look away from the table: its sources do not overlap
    cams = read_cameras(root / "tt_01" / "cameras.parquet")
    c = cams[2]
    R, t = look_at(c.center, c.center + (c.center - np.array([0, 0, 0.04])), up=np.array([0.0, 0.0, 1.0]))
    cams[2] = Camera(c.view, c.width, c.height, c.fx, c.fy, c.cx, c.cy, R, t, c.image)
    write_cameras(root / "tt_01" / "cameras.parquet", cams)
    ctx = StageContext(root=tmp_path, family="mvs")
    summary = dataset.build(tiny_cfg(), ctx)
    text = "\n".join(summary["skipped"])
    assert "tt_00/view1: reference image is all black" in text
    assert "tt_01/view2: only 0 source view(s) overlap" in text
    train = data.load_samples(ctx.dataset, "train")
    assert not any((s == "tt_00" and r == 1) for s, r in zip(train.scene, train.ref_view))
    assert not np.any(train.src_views[train.scene == "tt_00"] == 1)  # nor used as a source
    # an inverted depth range on disk is caught by the loader, naming the sample
    import pyarrow.parquet as pq

    # a non-positive focal length cannot even be constructed as a camera
    with pytest.raises(SceneError, match="focal length"):
        Camera(0, 10, 10, 0.0, 5.0, 5, 5, np.eye(3), np.zeros(3))
    z = dict(np.load(ctx.dataset / "arrays" / "test.npz"))
    z["depth_max"][0] = z["depth_min"][0] - 0.1
    np.savez(ctx.dataset / "arrays" / "test.npz", **z)
    with pytest.raises(data.DatasetError, match=r"tt_02/view\d+ has depth range"):
        data.load_samples(ctx.dataset, "test")


def test_too_few_tabletop_scenes_is_a_clear_error():
    with pytest.raises(data.DatasetError, match="n_scenes"):
        dataset.split_tabletop(["a", "b"], 1, 1)


# ----------------------------------------------------------------------------- real data

def test_real_stereo_pair_becomes_a_two_view_sample(tmp_path):
    from reconbench.ingest.common import IngestContext
    from reconbench.ingest.config import SourceConfig
    from reconbench.ingest.registry import get_reader

    src = SourceConfig(name="cones", kind="middlebury_stereo", path=str(SHARED / "middlebury_stereo" / "cones"))
    get_reader("middlebury_stereo")(src, tmp_path, IngestContext())
    cfg = tiny_cfg(stereo_width=224)
    arr, rows, scale = dataset.stereo_sample(Scene.open(tmp_path / "cones"), cfg.data)
    assert arr.images.shape == (1, 2, 3, 192, 224) and scale == pytest.approx(224 / 450)
    # GT depth turned back into disparity is the scaled Middlebury disparity (disp2.pgm / 4 * scale)
    from PIL import Image

    raw = np.asarray(Image.open(SHARED / "middlebury_stereo" / "cones" / "disp2.pgm")).astype(np.float64) / 4
    disp = arr.disp_scale[0] / arr.depth_gt[0]
    ok = np.isfinite(disp)
    assert ok.mean() > 0.8
    assert disp[ok].max() <= raw.max() * scale + 1e-3 and disp[ok].min() >= raw[raw > 0].min() * scale - 1e-3
    assert arr.depth_min[0] < np.nanmedian(arr.depth_gt) < arr.depth_max[0]


def test_triangulated_temple_points_lie_in_its_bounding_box():
    folder = SHARED / "middlebury_mvs" / "templeSparseRing"
    from reconbench.ingest.readers.middlebury import parse_par_file
    from PIL import Image

    views = parse_par_file(folder / "templeSR_par.txt")[:3]
    cams, imgs = [], []
    for i, (name, K, R, t) in enumerate(views):
        img = np.asarray(Image.open(folder / name).convert("RGB"))
        imgs.append(img)
        cams.append(Camera(i, img.shape[1], img.shape[0], K[0, 0], K[1, 1], K[0, 2], K[1, 2], R, t))
    pts = dataset.triangulate_gt_points(imgs, cams, max_points=5000)
    assert len(pts) > 100
    lo = np.array([-0.073568, 0.021728, -0.012445])
    hi = np.array([0.028855, 0.181892, 0.062736])
    inside = np.all((pts >= lo - 0.01) & (pts <= hi + 0.01), axis=1)
    assert inside.mean() > 0.9

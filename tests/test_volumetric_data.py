"""Volumetric dataset: voxelisation and carving with known answers, build + load_split on tiny trees,
frame alignment, determinism, evaluation with an oracle model, real-tree partial grids, report."""

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from reconbench import config
from reconbench.families import StageContext
from reconbench.families.volumetric import data as Dt
from reconbench.families.volumetric import dataset as D
from reconbench.families.volumetric.config import VolumetricConfig
from reconbench.scene import Camera
from reconbench.synthetic import trees as T

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def forward_camera(size=64, f=32.0) -> Camera:
    """Camera at the origin looking along +z (world = camera frame)."""
    return Camera(0, size, size, f, f, (size - 1) / 2, (size - 1) / 2, np.eye(3), np.zeros(3))


# ----------------------------------------------------------------------------- known answers

def test_voxelize_points_counts_per_voxel():
    pts = np.array([[0.05, 0.05, 0.05], [0.06, 0.04, 0.01], [0.95, 0.15, 0.55], [1.5, 0, 0]])
    g = D.voxelize_points(pts, np.zeros(3), 0.1, 10)
    assert g.shape == (10, 10, 10) and g.sum() == 3                    # the outside point is dropped
    assert g[0, 0, 0] == 2 and g[5, 1, 9] == 1                         # index [z, y, x]


def test_backproject_a_plane_at_known_depth():
    cam = forward_camera()
    depth = np.full((64, 64), 2.0, np.float32)
    depth[:10] = np.nan
    pts, flat = D.backproject(depth, cam)
    assert len(pts) == 54 * 64 and pts[:, 2] == pytest.approx(2.0)
    # pixel (u=63, v=63) -> x = (63 - 31.5) / 32 * 2
    assert pts[:, 0].max() == pytest.approx((63 - 31.5) / 32 * 2)


def test_carving_in_front_of_a_wall_is_free_behind_is_unknown():
    # wall at z = 1.0 filling the image; grid covers z in [0.5, 1.5] around the optical axis
    cam = forward_camera(64, 32.0)
    depth = np.full((64, 64), 1.0, np.float32)
    G, pitch = 10, 0.05
    origin = np.array([-0.25, -0.25, 0.5])
    free = D.carve_free(depth, cam, origin, pitch, G)
    zc = origin[2] + (np.arange(G) + 0.5) * pitch
    half_diag = pitch * math.sqrt(3) / 2
    expect = zc + half_diag < 1.0
    assert np.array_equal(free.any(axis=(1, 2)), expect)
    assert np.all(free[expect]) and not free[~expect].any()


def test_carving_keeps_a_thin_post_that_only_one_ray_hits():
    # background everywhere except one pixel that sees a post at depth 0.8: voxels around the
    # post must not be carved free even though the neighbouring rays pass by
    cam = forward_camera(64, 32.0)
    depth = np.full((64, 64), np.nan, np.float32)
    depth[32, 32] = 0.8
    G, pitch = 10, 0.05
    origin = np.array([-0.25, -0.25, 0.5])
    pts, _ = D.backproject(depth, cam)
    free = D.carve_free(depth, cam, origin, pitch, G)
    k = np.floor((pts[0] - origin) / pitch).astype(int)
    assert not free[k[2], k[1], k[0]]
    assert free[0, 0, 0]                                                # far from the post: free


def test_partial_grid_encoding_and_empty_depth():
    cam = forward_camera(64, 32.0)
    depth = np.full((64, 64), 1.0, np.float32)
    label = np.zeros((64, 64), np.int8)
    # grid z in [0.5, 1.1]: the wall at z = 1.0 falls in slab 10, slab 11 lies behind it
    code, bark = D.partial_grid(depth, label, cam, np.array([-0.25, -0.25, 0.5]), 0.05, 12)
    occ = code == D.OCCUPIED
    assert np.array_equal(occ.any(axis=(1, 2)), np.arange(12) == 10) and occ[10].all()
    assert np.all(code[11] == D.UNKNOWN)
    assert np.all(code[:9] == D.FREE)                                   # far extent 0.5+0.05k+0.093 < 1
    assert np.all((bark > 0) == occ)                                    # every hit is bark here
    with pytest.raises(D.DatasetError, match="empty depth"):
        D.partial_grid(np.full((64, 64), np.nan, np.float32), label, cam, np.zeros(3), 0.05, 10)


def test_dense_surface_sampling_covers_a_triangle():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    pts = D.sample_surface_dense(v, np.array([[0, 1, 2]]), 0.1)
    assert np.all(pts[:, 0] + pts[:, 1] <= 1 + 1e-9)
    g = D.voxelize_points(pts, np.array([0, 0, -0.05]), 0.1, 10)
    # every voxel whose lower corner is strictly below the hypotenuse is touched
    ij = np.array([(i, j) for i in range(10) for j in range(10) if i + j <= 9])
    assert np.all(g[0, ij[:, 1], ij[:, 0]] > 0)


def test_splits_are_by_tree_and_views_spread():
    labels = D.split_of_trees(20, {"train": 0.7, "val": 0.15, "test": 0.15}, seed=0)
    assert labels.count("val") == 3 and labels.count("test") == 3
    assert D.view_indices(24, 6, 0) == [0, 4, 8, 12, 16, 20]
    assert D.view_indices(24, 6, 1) == [1, 5, 9, 13, 17, 21]


# ----------------------------------------------------------------------------- tiny dataset

def tiny_cfg(**data) -> VolumetricConfig:
    return config.from_dict(VolumetricConfig, {
        "trees": {"n_trees": 5, "flushes": [4, 5]},
        "render": {"n_views": 8, "view_step_deg": 45, "image_size": 48},
        "data": {"grid": 16, "views_per_tree": 2, "depth_size": 96, "image_size": 16, "n_points": 64,
                 "shard_size": 3, "scan": {"enabled": True, "points": [2000, 4000], "angular_step_deg": 0.2},
                 **data}}, "volumetric")


def build_tiny(root: Path, cfg: VolumetricConfig, seed: int = 0) -> StageContext:
    src = SimpleNamespace(name="trees", options={"trees": dataclasses.asdict(cfg.trees),
                                                 "render": dataclasses.asdict(cfg.render)})
    scenes = root / "data" / "scenes"
    scenes.mkdir(parents=True, exist_ok=True)
    if not any(scenes.iterdir()):
        T.ingest(src, scenes, SimpleNamespace(seed=seed, max_image_size=1600))
    ctx = StageContext(root=root, family="volumetric", seed=seed)
    D.build(cfg, ctx)
    return ctx


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("vol") / "repo"
    cfg = tiny_cfg()
    return cfg, build_tiny(root, cfg)


def test_build_and_load_split_shapes(tiny):
    cfg, ctx = tiny
    meta = Dt.grid_meta(ctx.dataset)
    assert meta["G"] == 16 and meta["pitch"] == pytest.approx(cfg.data.grid_extent / 16)
    seen_trees = {}
    total = 0
    for split in ("train", "val", "test"):
        s = Dt.load_split(ctx.dataset, split)
        n = len(s)
        total += n
        assert s.partial.shape == (n, 16, 16, 16) and s.partial.dtype == np.float32
        assert set(np.unique(s.partial)) <= {0.0, 0.5, 1.0}
        assert np.array_equal(s.unknown_mask, s.partial == 0.5)
        assert s.target.dtype == np.uint8 and s.target.max() == 1
        assert s.image_leafy.shape == (n, 3, 16, 16) and s.image_leafless.shape == (n, 3, 16, 16)
        assert s.image_leafy.min() >= 0 and s.image_leafy.max() <= 1
        assert s.points.shape == (n, 64, 3) and s.points.min() >= 0 and s.points.max() <= 1
        for t in set(s.tree_id):
            assert t not in seen_trees, "a tree is in two splits"
            seen_trees[t] = split
    assert total == 5 * 2
    man = Dt.read_manifest(ctx.dataset)
    assert set(man.columns) >= {"sample", "split", "tree", "species", "view", "n_target", "n_seen", "n_foliage"}
    d = Dt.read_meta(ctx.dataset)["difficulty"]
    assert 0 < d["skeleton_seen_share"] < 1 and 0 < d["foliage_share_of_input"] < 1
    assert d["target_carved_share"] < 0.01                             # carving never eats the tree
    with pytest.raises(Dt.DataError, match="valid splits"):
        Dt.load_split(ctx.dataset, "training")


def test_leafy_input_is_dominated_by_foliage(tiny):
    _, ctx = tiny
    man = Dt.read_manifest(ctx.dataset)
    # leaves sit on the outer twigs and cover the crown: most occupied input voxels are leaf-only
    assert man.n_foliage.sum() / man.n_occupied.sum() > 0.5


def test_leafless_input_aligns_with_the_target_voxel_for_voxel(tmp_path):
    # with the leafless tree as input, every occupied input voxel comes from a bark point, so it must
    # be a ground-truth voxel: this checks that input and target share the view-aligned frame
    cfg = tiny_cfg(d3d_input="leafless")
    ctx = build_tiny(tmp_path / "repo", cfg)
    s = Dt.load_split(ctx.dataset, "train")
    occ = s.partial == 1.0
    assert (occ & (s.target > 0)).sum() / occ.sum() > 0.97
    # and the surface points fall into target voxels too
    G = s.grid
    idx = np.clip(np.floor(s.points * G).astype(int), 0, G - 1)
    hit = s.target[np.arange(len(s))[:, None], idx[..., 2], idx[..., 1], idx[..., 0]]
    assert hit.mean() > 0.97
    # a different view of the same tree is a different (rotated) grid
    assert not np.array_equal(s.target[0], s.target[1]) or s.tree_id[0] != s.tree_id[1]


def test_build_is_deterministic(tiny, tmp_path):
    cfg, ctx = tiny
    import shutil

    root2 = tmp_path / "repo"
    shutil.copytree(ctx.scenes, root2 / "data" / "scenes")
    ctx2 = StageContext(root=root2, family="volumetric", seed=ctx.seed)
    D.build(cfg, ctx2)
    a, b = Dt.load_split(ctx.dataset, "train"), Dt.load_split(ctx2.dataset, "train")
    for k in ("partial", "target", "points", "image_leafy", "partial_scan", "target_scan"):
        assert np.array_equal(getattr(a, k), getattr(b, k))


def test_binvox_export_round_trip(tmp_path):
    g = np.zeros((4, 4, 4), bool)
    g[1, 2, 3] = True                      # [z, y, x]
    g[0, 0, 0] = True
    p = tmp_path / "a.binvox"
    D.write_binvox(p, g, np.array([0.1, 0.2, 0.3]), 0.66)
    raw = p.read_bytes()
    header, body = raw.split(b"data\n", 1)
    assert b"dim 4 4 4" in header and b"scale 0.66" in header
    vals = np.frombuffer(body, np.uint8).reshape(-1, 2)
    flat = np.repeat(vals[:, 0], vals[:, 1]).astype(bool)
    xzy = flat.reshape(4, 4, 4)            # binvox order: x slowest, then z, then y
    assert xzy[3, 1, 2] and xzy[0, 0, 0] and xzy.sum() == 2


def test_missing_scenes_is_a_clear_error(tmp_path):
    ctx = StageContext(root=tmp_path, family="volumetric")
    with pytest.raises(D.DatasetError, match="synthetic_trees"):
        D.build(tiny_cfg(), ctx)


def test_bad_data_config_is_a_clear_error():
    with pytest.raises(config.ConfigError, match="d2d_input"):
        config.from_dict(VolumetricConfig, {"data": {"d2d_input": "infrared"}}, "volumetric")
    with pytest.raises(config.ConfigError, match="splits"):
        config.from_dict(VolumetricConfig, {"data": {"splits": {"train": 0.9, "val": 0.2, "test": 0.1}}}, "volumetric")
    with pytest.raises(config.ConfigError, match="valid keys"):
        config.from_dict(VolumetricConfig, {"data": {"grid_size": 32}}, "volumetric")


def test_rgbd_and_depth_images_have_the_right_channels(tmp_path):
    cfg = tiny_cfg(d2d_input="rgbd")
    cfg.trees.n_trees = 3
    ctx = build_tiny(tmp_path / "repo", cfg)
    s = Dt.load_split(ctx.dataset, "train")
    assert s.image_leafless.shape[1] == 4
    depth = s.image_leafless[:, 3]
    assert depth.max() == pytest.approx(1.0)                           # background is "far"
    assert depth.min() < 0.9                                           # the tree is nearer


# ----------------------------------------------------------------------------- evaluation

def oracle(monkeypatch, noise: float = 0.0):
    """Replace the model side with an oracle that returns the ground truth as probabilities."""
    import reconbench.families.base as base_mod
    import reconbench.families.volumetric.predict as predict_mod

    def load_model(run_dir, run=None, device=None):
        return SimpleNamespace(run=run)

    def predict(model, split, *, batch_size=8, progress=False, run=None):   # families.base.Predict
        if model.run.model in ("m2d_points", "m2d_mesh"):
            return split.points.copy()
        return split.target.astype(np.float32) * 0.8 + 0.1

    monkeypatch.setattr(base_mod, "load_model", load_model)
    monkeypatch.setattr(predict_mod, "predict", predict)


def test_evaluate_all_with_an_oracle(tiny, monkeypatch):
    from reconbench.families.volumetric import evaluate as E
    from reconbench.families.volumetric import figures as F
    from reconbench.families.volumetric import report as R

    cfg, ctx = tiny
    oracle(monkeypatch)
    scan_run = dataclasses.replace(cfg.models["m3d_s_wbce"], input="scan")
    cfg = dataclasses.replace(cfg, models={**cfg.models, "m3d_s_scan_wbce": scan_run},
                              eval=dataclasses.replace(cfg.eval, real_trees=dataclasses.replace(
                                  cfg.eval.real_trees, enabled=False)))
    m = E.evaluate_all(cfg, ctx, progress=False)
    # the scan-input run is scored against its own target (the oracle returns it): perfect, and its
    # copy baseline is the scan-like input's, kept apart from the studies' baselines
    assert m["runs"]["m3d_s_scan_wbce"]["f1@calibrated"] == pytest.approx(1.0)
    assert m["runs"]["m3d_s_scan_wbce"]["input"] == "scan"
    scan_test = Dt.load_split(ctx.dataset, "test").for_input("scan")
    from reconbench.metrics.voxels import f1 as f1_of

    expect_scan = np.mean([f1_of(p >= 0.75, t > 0) for p, t in zip(scan_test.partial, scan_test.target)])
    assert m["baselines_scan"]["copy"]["f1@0.3"] == pytest.approx(expect_scan)
    assert set(m["baselines"]) == {"copy", "copy_dilated"}
    runs = m["runs"]
    assert set(runs) == set(cfg.models)                                  # keyed by run name, every run
    assert all(runs[n]["steps"] == cfg.models[n].train.steps for n in runs)
    main = next(v for v in runs.values() if v["model"] == "m3d_s" and v["loss"] == "wbce")
    pts = next(v for v in runs.values() if v["model"] == "m2d_points")
    # the oracle's probabilities are 0.9 on the target and 0.1 elsewhere: perfect at every t in (0.1, 0.9]
    for t in ("0.3", "0.4", "0.5", "0.55", "calibrated"):
        assert main[f"f1@{t}"] == pytest.approx(1.0) and main[f"iou@{t}"] == pytest.approx(1.0)
    assert 0.1 < main["threshold_calibrated"] <= 0.9
    assert pts["chamfer"] == pytest.approx(0.0)
    assert pts["fscore@0.02"] == pytest.approx(1.0)
    assert pts["emd"] == pytest.approx(0.0, abs=1e-9)
    assert pts["dcd@40"] == pytest.approx(0.0, abs=1e-9)
    # copy baseline: the input's occupied voxels, scored independently here
    test = Dt.load_split(ctx.dataset, "test")
    from reconbench.metrics.voxels import f1

    expect = np.mean([f1(p >= 0.75, t > 0) for p, t in zip(test.partial, test.target)])
    assert m["baselines"]["copy"]["f1@0.3"] == pytest.approx(expect)
    assert m["baselines"]["copy"]["f1_unknown@0.3"] == pytest.approx(0.0)   # occupied voxels are never unknown
    assert set(m["difficulty"]) >= {"skeleton_seen_share", "foliage_share_of_input"}
    assert (ctx.eval / "per_sample.parquet").is_file()
    for name in F.FIGURES:
        assert (ctx.eval / "figures" / name).is_file()
    md = R.section(m, ctx, ctx.root / "reports" / "figures" / "volumetric")
    assert "Table 5.2" in md and "0.870" in md and "figures/volumetric/study3_losses.png" in md
    assert "| steps |" in md or "| run | steps |" in md
    assert (ctx.root / "reports" / "figures" / "volumetric" / "qualitative.png").is_file()
    assert any("meets" in s for s in R.findings(m))


def test_normalize_scan_places_the_tree_like_a_synthetic_one():
    from reconbench.families.volumetric.dataset import normalize_scan

    rng = np.random.default_rng(0)
    trunk = np.c_[rng.normal(10, 0.01, 200), rng.normal(-5, 0.01, 200), rng.uniform(100, 104, 200)]
    crown = np.c_[rng.uniform(8, 12, 800), rng.uniform(-7, -3, 800), rng.uniform(104, 110, 800)]
    p = normalize_scan(np.concatenate([trunk, crown]), 0.6)
    height = p[:, 2].max() - p[:, 2].min()
    diameter = 2 * np.hypot(p[:, 0], p[:, 1]).max()
    assert max(height, diameter) == pytest.approx(0.6)
    assert (p[:, 2].max() + p[:, 2].min()) / 2 == pytest.approx(0.5)


def test_real_scans_become_partial_grids(tmp_path):
    """Real data: the AdTree laser scans in ../shared/data (fails, not skips, when missing), read as the
    pipeline reads them: ingested as `pointcloud` scenes."""
    from reconbench.config import from_dict
    from reconbench.families.volumetric.evaluate import real_tree_samples, scan_scenes
    from reconbench.ingest import IngestConfig, run_ingest

    folder = SHARED / "data" / "tree_pointclouds_real"
    assert folder.is_dir(), f"{folder} missing: the real-data tests need ../shared/data"
    icfg = from_dict(IngestConfig, {"sources": [{"name": "trees_real", "kind": "pointcloud", "path": str(folder)}]},
                     "ingest")
    run_ingest(icfg, tmp_path / "scenes", seed=0, repo_root=tmp_path)
    cfg = tiny_cfg()
    split, rows = real_tree_samples(cfg, scan_scenes(tmp_path / "scenes", "trees_real"), views=(0,))
    assert len(split) == len(list(folder.glob("*.xyz"))) == 6
    assert {r["scan"] for r in rows} == {f.stem for f in folder.glob("*.xyz")}
    assert set(np.unique(split.partial)) <= {0.0, 0.5, 1.0}
    for r in rows:
        assert 0 < r["n_visible"] < r["n_points"]                        # hidden-point removal removed some
        assert 0 < r["n_seen"] <= r["n_target"]
    # the visible points are part of the scan, so occupied input voxels are (almost) all target voxels
    occ = split.partial == 1.0
    assert (occ & (split.target > 0)).sum() / occ.sum() > 0.97


def test_a_scan_input_run_trains_on_the_scan_grids(tiny, tmp_path):
    """An `input: scan` run reads partial_scan / target_scan: its WBCE weight comes from the scan targets'
    occupancy, and it trains through the real hooks (2 steps)."""
    from reconbench.families.volumetric.losses import occupancy_pos_weight
    from reconbench.families.volumetric.train import train_run

    cfg, ctx = tiny
    train, val = Dt.load_split(ctx.dataset, "train"), Dt.load_split(ctx.dataset, "val")
    run = config.from_dict(type(cfg.models["m3d_s_wbce"]), {
        "model": "m3d_s", "loss": "wbce", "input": "scan", "options": {"widths": [16, 16], "convs_per_level": 1},
        "device": "cpu", "train": {"steps": 2, "batch_size": 2, "checkpoint_every": 2, "val_every": 2}}, "run")
    summary = train_run("scan", run, train, val, tmp_path / "scan", progress=False)
    assert summary["input"] == "scan"
    assert summary["pos_weight"] == pytest.approx(occupancy_pos_weight(train.target_scan, 0.5))
    assert summary["pos_weight"] != pytest.approx(occupancy_pos_weight(train.target, 0.5))
    assert "train_f1_best" in summary["final_val"]

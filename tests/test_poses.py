"""The poses stage: real SfM runs on tiny scenes, failure reasons, skipping, caching, config, report."""

import dataclasses
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from reconbench.config import ConfigError, from_dict
from reconbench.poses import PosesConfig, PosesStageError, check_registration, run_poses
from reconbench.poses.fixtures import middlebury_scene
from reconbench.poses.report import section
from reconbench.scene import SceneInfo, read_cameras, write_cameras, write_scene_info
from reconbench.synthetic.ring_scene import MeshRenderer, RingSceneConfig, build_ring_scene

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def render_ring(dst: Path, views=range(6), width=320, height=240, seed=0) -> Path:
    """Views of the synthetic ring scene (24-view ring, 15 degrees apart) as a canonical scene with GT."""
    cfg = RingSceneConfig(n_views=24, width=width, height=height)
    ring = build_ring_scene(cfg, seed)
    renderer = MeshRenderer(ring.vertices, ring.faces, ring.texture, light_dir=tuple(cfg.light_dir), ambient=cfg.ambient)
    cams = []
    for k, v in enumerate(views):
        cam = ring.cameras[v]
        rgb, _ = renderer.render(cam)
        (dst / "images").mkdir(parents=True, exist_ok=True)
        Image.fromarray(rgb).save(dst / "images" / f"{k:04d}.png")
        cam.view, cam.image = k, f"images/{k:04d}.png"
        cams.append(cam)
    write_cameras(dst / "cameras.parquet", cams)
    write_scene_info(dst, SceneInfo(name=dst.name, kind="synthetic_ring", has_gt_cameras=True))
    return dst


def image_scene(dst: Path, images: list[np.ndarray], **extra) -> Path:
    (dst / "images").mkdir(parents=True)
    for k, im in enumerate(images):
        Image.fromarray(im).save(dst / "images" / f"{k:04d}.png")
    write_scene_info(dst, SceneInfo(name=dst.name, kind="image_folder", extra=extra))
    return dst


@pytest.fixture(scope="module")
def ring_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("poses")
    render_ring(root / "scenes" / "ring6")
    # no intrinsics prior: the focal length is estimated, so the test below can check it
    metrics = run_poses(PosesConfig(intrinsics_prior="none"), root / "scenes", root / "out")
    return root, metrics


def test_synthetic_ring_registers_and_scores(ring_run):
    root, metrics = ring_run
    m = metrics["scenes"]["ring6"]
    assert m["status"] == "ok" and m["registered_ratio"] == 1.0 and m["num_images"] == 6
    # rendered images are exact: SfM recovers the 15-degree steps to well under a degree
    assert m["auc@5"] > 0.8 and m["auc@20"] > 0.9
    # ring radius 4 m: centre errors are a few centimetres at most
    assert m["center_err_max_m"] < 0.05 and m["center_err_rel"] < 0.01
    assert 0 < m["reproj_err_px"] < 1.0 and m["sec_per_image"] > 0
    out = root / "out" / "ring6"
    cams = read_cameras(out / "cameras.parquet")
    assert [c.view for c in cams] == list(range(6)) and all(c.source == "sfm" for c in cams)
    assert cams[0].image == "images/0000.png" and cams[0].width == 320
    # SIMPLE_RADIAL focal close to the rendered one (60 deg horizontal field of view); the principal
    # point stays at COLMAP's image centre (160, 120), which is (159.5, 119.5) in OpenCV pixels
    assert cams[0].fx == pytest.approx(160 / np.tan(np.radians(30)), rel=0.03)
    assert (cams[0].cx, cams[0].cy) == (159.5, 119.5)
    pairs = pq.read_table(out / "pairs.parquet").to_pydict()
    assert len(pairs["i"]) == 15 and max(pairs["rot_err_deg"]) < 2.0
    header = (out / "sparse.ply").read_bytes()[:300].decode("ascii", "ignore")
    assert f"element vertex {m['num_points']}" in header and "property uchar red" in header
    assert "kept model: 6/6 registered" in (out / "log.txt").read_text()
    assert check_registration(metrics, PosesConfig(intrinsics_prior="none")) == 1.0
    # this run saw no ground-truth K, so it is its own uncalibrated run
    assert m["uncalibrated"] == {k: m[k] for k in ("auc@5", "auc@10", "auc@20", "center_err_median_m",
                                                   "registered_ratio", "sec_per_image")}


def test_cache_reuses_unchanged_scenes_and_recomputes_changed(ring_run, tmp_path):
    root, metrics = ring_run
    scenes, out = tmp_path / "scenes", tmp_path / "out"
    shutil.copytree(root / "scenes", scenes)
    shutil.copytree(root / "out", out)
    stamp = (out / "ring6" / "result.json").stat().st_mtime_ns
    image_scene(scenes / "tiny", [np.zeros((40, 40, 3), np.uint8)] * 2)  # adding a scene ...
    again = run_poses(PosesConfig(intrinsics_prior="none"), scenes, out)
    assert again["scenes"]["ring6"] == metrics["scenes"]["ring6"]
    assert (out / "ring6" / "result.json").stat().st_mtime_ns == stamp  # ... does not recompute the others
    # a different config is a different input: recomputed; the fixed GT intrinsics come back unchanged
    changed = run_poses(PosesConfig(intrinsics_prior="fixed"), scenes, out, only=["ring6"])
    assert (out / "ring6" / "result.json").stat().st_mtime_ns != stamp
    assert changed["scenes"]["ring6"]["status"] == "ok"
    gt, est = read_cameras(scenes / "ring6" / "cameras.parquet"), read_cameras(out / "ring6" / "cameras.parquet")
    assert np.allclose([(e.fx, e.fy, e.cx, e.cy) for e in est], [(g.fx, g.fy, g.cx, g.cy) for g in gt])
    assert "intrinsics prior (fixed)" in (out / "ring6" / "log.txt").read_text()


def test_unregistrable_scenes_fail_with_reason_and_do_not_stop_others(tmp_path):
    rng = np.random.default_rng(0)
    image_scene(tmp_path / "scenes" / "a_blank", [np.full((120, 160, 3), 128, np.uint8)] * 3)
    image_scene(tmp_path / "scenes" / "b_noise", [rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(3)])
    image_scene(tmp_path / "scenes" / "c_two", [np.zeros((40, 40, 3), np.uint8)] * 2)
    image_scene(tmp_path / "scenes" / "d_off", [np.zeros((40, 40, 3), np.uint8)] * 4, run_sfm=False)
    render_ring(tmp_path / "scenes" / "e_ring", views=range(4))
    # sequential matching (each image with its successors) also covers the large-scene matcher
    cfg = PosesConfig(matcher="sequential", sequential_overlap=3)
    t0 = time.perf_counter()
    m = run_poses(cfg, tmp_path / "scenes", tmp_path / "out")["scenes"]
    wall = time.perf_counter() - t0
    assert m["a_blank"]["status"] == "failed" and "no SIFT features" in m["a_blank"]["reason"]
    assert m["b_noise"]["status"] == "failed" and "verified matches" in m["b_noise"]["reason"]
    assert m["a_blank"]["registered_ratio"] == 0.0
    assert set(m["c_two"]) == {"status", "reason", "num_images", "overhead_s"}
    assert m["c_two"]["status"] == "skipped" and m["c_two"]["num_images"] == 2
    # a measured figure: part of the stage's wall time, so between 0 and what the test timed around it
    assert isinstance(m["c_two"]["overhead_s"], float) and 0 <= m["c_two"]["overhead_s"] <= wall
    assert "at least 3" in m["c_two"]["reason"]
    assert "d_off" not in m  # run_sfm: false scenes are left out of the metrics
    assert m["e_ring"]["status"] == "ok"
    assert "sequential matching" in (tmp_path / "out" / "e_ring" / "log.txt").read_text()
    log = (tmp_path / "out" / "b_noise" / "log.txt").read_text()
    assert "status failed" in log and "view 0 (0000.png): not registered" in log
    assert not (tmp_path / "out" / "b_noise" / "cameras.parquet").exists()
    assert json.loads(json.dumps(m)) == m  # the metrics are plain JSON: a round trip changes nothing


def test_check_registration_judges_each_scene_with_ground_truth():
    cfg = PosesConfig(min_registered_ratio=0.5)
    ok = {"num_registered": 8, "num_images": 8, "auc@5": 0.9, "status": "ok"}
    bad = {"num_registered": 6, "num_images": 16, "auc@5": 0.0, "status": "failed", "reason": "only 6/16 registered"}
    nogt = {"num_registered": 0, "num_images": 50, "status": "failed", "reason": "x"}
    assert check_registration({"scenes": {"a": ok, "c": nogt}}, cfg) == 1.0
    half = dict(ok, num_registered=8, num_images=16)
    assert check_registration({"scenes": {"a": ok, "b": half}}, cfg) == pytest.approx(16 / 24)
    # pooled, 8 + 6 of 8 + 16 views would pass (58%); judged per scene, b fails and is named with its count
    strict = PosesConfig(min_registered_ratio=0.5, failed_scene_policy="fail")
    with pytest.raises(PosesStageError, match=r"FAILED 1 of 2 .*b: registered 6/16 \(only 6/16 registered\)"):
        check_registration({"scenes": {"a": ok, "b": bad}}, strict)
    # the default ("continue", issue 29): b is failed and named in the log, the run goes on judged on a
    assert check_registration({"scenes": {"a": ok, "b": bad}}, cfg) == 1.0
    with pytest.raises(PosesStageError, match=r"FAILED 1 of 1 .*b: registered 6/16"):  # nothing passed: stop
        check_registration({"scenes": {"b": bad}}, cfg)
    assert check_registration({"scenes": {"c": nogt}}, cfg) is None


def test_config_from_params_dict():
    cfg = from_dict(PosesConfig, {"matcher": "sequential", "sift": {"max_num_features": 2048}}, "poses")
    assert cfg.matcher == "sequential" and cfg.sift.max_num_features == 2048
    with pytest.raises(ConfigError, match="valid keys"):
        from_dict(PosesConfig, {"matchr": "exhaustive"}, "poses")
    with pytest.raises(ConfigError, match="matcher='vocab'"):
        from_dict(PosesConfig, {"matcher": "vocab"}, "poses")
    with pytest.raises(ConfigError, match="min_registered_ratio"):
        from_dict(PosesConfig, {"min_registered_ratio": 1.5}, "poses")


def test_repo_params_profiles_are_valid():
    from reconbench.config import REPO_ROOT, load_raw, resolve

    raw = load_raw(REPO_ROOT / "params.yaml")
    cfgs = {p: from_dict(PosesConfig, resolve(raw, p)["poses"], f"poses[{p}]") for p in ("default", "tiny", "large")}
    base = dataclasses.asdict(cfgs["default"])
    for profile, cfg in cfgs.items():
        # every value a profile sets reaches its typed config; everything else keeps the base value
        override = raw["profiles"][profile].get("poses") or {}
        for key, value in dataclasses.asdict(cfg).items():
            want = override.get(key, base[key])
            if isinstance(value, dict):
                want = {**base[key], **(override.get(key) or {})}
            assert value == want, (profile, key, value, want)
    assert cfgs["tiny"].sift.max_num_features < cfgs["default"].sift.max_num_features   # tiny is smaller


def test_report_section_writes_figures(ring_run, tmp_path):
    root, metrics = ring_run
    md = section(metrics, root / "out", tmp_path / "figs")
    assert "| ring6 | ok | 6/6 |" in md
    u = metrics["scenes"]["ring6"]["uncalibrated"]
    assert f"| {u['auc@5']:.3f} / {u['center_err_median_m'] * 1000:.1f} |" in md
    assert "(published)" in md and "published, RealEstate10K/ACID, other data" in md
    assert "figures/poses/cameras_ring6.png" in md and "figures/poses/pair_errors.png" in md
    for f in ("cameras_ring6.png", "pair_errors.png"):
        assert (tmp_path / "figs" / f).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_middlebury_temple_real_run(tmp_path):
    """Real data: 6 neighbouring templeSparseRing views (640x480, 22.5 degrees apart) register and score."""
    src = SHARED / "middlebury_mvs" / "templeSparseRing"
    assert src.is_dir(), f"{src} missing: real-data tests need ../shared/data"
    middlebury_scene(src, tmp_path / "scenes" / "temple6", views=list(range(5, 11)))
    m = run_poses(PosesConfig(intrinsics_prior="fixed"), tmp_path / "scenes", tmp_path / "out")["scenes"]["temple6"]
    assert m["registered_ratio"] >= 0.5, m
    assert m["auc@20"] > 0.3, m


def test_known_intrinsics_from_exif_records(tmp_path):
    from reconbench.poses.stage import known_intrinsics
    from reconbench.scene import Scene

    views = [{"focal_px_prior": 500.0}, {}, {"focal_px_prior": 520.0}]
    image_scene(tmp_path / "s", [np.zeros((30, 40, 3), np.uint8)] * 3, views=views)
    priors, exact = known_intrinsics(Scene.open(tmp_path / "s"), [])
    assert not exact and sorted(priors) == [0, 2]
    assert (priors[2].fx, priors[2].cx, priors[2].cy, priors[2].width) == (520.0, 19.5, 14.5, 40)


def test_mixed_image_sizes_get_one_camera_each(tmp_path):
    """COLMAP's single-camera mode silently drops images of another size; the stage switches to per-image."""
    d = render_ring(tmp_path / "scenes" / "mixed", views=range(5))
    cams = read_cameras(d / "cameras.parquet")
    img = Image.open(d / "images" / "0004.png")
    img.resize((240, 180), Image.LANCZOS).save(d / "images" / "0004.png")
    cams[4] = cams[4].scaled(0.75)
    write_cameras(d / "cameras.parquet", cams)
    m = run_poses(PosesConfig(intrinsics_prior="none"), tmp_path / "scenes", tmp_path / "out")["scenes"]["mixed"]
    log = (tmp_path / "out" / "mixed" / "log.txt").read_text()
    assert "camera_mode single -> per_image: 2 image sizes" in log
    assert "did not import" not in log and m["num_registered"] >= 4, m

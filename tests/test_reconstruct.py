"""reconstruct@<source>: products of a capture (depth, fused cloud, mesh, TSDF), the manifest for bad input, and the
COLMAP / nerfstudio / PLY exports, on small scenes built here (a textured plane seen by SfM-like cameras)."""

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from reconbench.families.mvs.config import MVSConfig
from reconbench.reconstruct import ReconstructConfig
from reconbench.reconstruct.export import ExportError, export_scene
from reconbench.reconstruct.run import MANIFEST, best_learned_run, reconstruct_source, summary_line
from reconbench import scene_views
from reconbench.scene import Camera, SceneInfo, look_at, write_cameras, write_ply, write_scene_info

os.environ.setdefault("OMP_NUM_THREADS", "1")
W, H, F = 128, 96, 110.0
CFG = ReconstructConfig(long_side=128, num_depth=32, window=5, poisson_depth=6, min_consistent=1, rel_depth=0.02,
                       novel_frames=4, novel_long_side=64)


def _texture(rng):
    from scipy.ndimage import zoom

    return np.clip(zoom(rng.random((24, 24, 3)), (8, 8, 1), order=1), 0, 1)   # smooth random colours, 192 px


def _render(tex, cam):
    """The plane z = 0, |x|, |y| <= 1 textured with `tex`, seen by `cam`; outside: grey."""
    v, u = np.mgrid[0:H, 0:W].astype(float)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(cam.K).T @ cam.R     # world directions
    C = cam.center
    s = -C[2] / rays[..., 2]
    X = C + s[..., None] * rays
    n = tex.shape[0]
    ij = np.clip(((X[..., :2] + 1) / 2 * (n - 1)).round().astype(int), 0, n - 1)
    img = tex[ij[..., 1], ij[..., 0]]
    out = (np.abs(X[..., 0]) > 1) | (np.abs(X[..., 1]) > 1) | (s <= 0)
    img[out] = 0.5
    return (img * 255).astype(np.uint8)


def _cams(n):
    cams = []
    for k in range(n):
        a = np.radians(360 * k / n)
        eye = np.array([0.6 * np.cos(a), 0.6 * np.sin(a), 2.0])
        R, t = look_at(eye, np.array([0.1 * np.cos(a), 0.1 * np.sin(a), 0.0]), np.array([0.0, 1.0, 0.0]))
        cams.append(Camera(k, W, H, F, F, (W - 1) / 2, (H - 1) / 2, R, t, image=f"images/{k:04d}.png", source="sfm"))
    return cams


def make_capture(root, name="cap", n_views=6, registered=None, seed=0):
    """data/scenes/<name> (unposed photos of a textured plane) and data/poses/<name> (its 'SfM' cameras and
    sparse points), as ingest and poses write them; `registered` views of them have SfM cameras."""
    rng = np.random.default_rng(seed)
    tex = _texture(rng)
    scenes, poses = root / "data" / "scenes", root / "data" / "poses"
    d = scenes / name
    (d / "images").mkdir(parents=True)
    cams = _cams(n_views)
    for c in cams:
        Image.fromarray(_render(tex, c)).save(d / "images" / f"{c.view:04d}.png")
    write_scene_info(d, SceneInfo(name=name, kind="images", extra={"source": name}))
    index_sources(scenes, {name: [name]})
    (poses / name).mkdir(parents=True)
    write_cameras(poses / name / "cameras.parquet", cams[: registered or n_views])
    pts = np.c_[rng.uniform(-0.8, 0.8, (400, 2)), np.zeros(400)]
    write_ply(poses / name / "sparse.ply", pts, np.full((400, 3), 128, np.uint8))
    return cams


def index_sources(scenes_root, sources: dict[str, list[str]]) -> None:
    """The digest views ingest writes for `sources` ({source: its scene names}) over `scenes_root`."""
    index = {s: {"scenes": names, "benchmark": False} for s, names in sources.items()}
    (scenes_root / scene_views.SOURCES_INDEX).write_text(json.dumps(index))
    scene_views.write_views(scenes_root, scene_views.folder_contents(scenes_root), index)


def run(root, name="cap", cfg=CFG):
    d = root / "data"
    return reconstruct_source(name, cfg, MVSConfig(), d / "scenes", d / "poses", d / "models" / "mvs",
                              d / "reconstructions" / name)


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    root = tmp_path_factory.mktemp("plane")
    cams = make_capture(root)
    return root, cams, run(root)


def test_posed_images_give_depth_a_fused_cloud_and_a_mesh_on_the_plane(plane):
    root, cams, m = plane
    s = m["scenes"]["cap"]
    out = root / "data" / "reconstructions" / "cap"
    assert json.loads((out / MANIFEST).read_text())["scenes"]["cap"]["fused_points"] == s["fused_points"]
    assert s["scale"] == "arbitrary" and s["cameras"] == "sfm" and s["registered_views"] == 6
    paths = {f["path"] for f in s["files"]}
    assert {"sparse.ply", "depth/plane_sweep/", "fused_plane_sweep.ply", "mesh.ply"} <= paths
    assert all(f["units"] == "arbitrary (SfM)" for f in s["files"]
               if f["path"] != "depth/cameras.json" and not f["path"].startswith("novel_views"))
    assert len(list((out / "depth" / "plane_sweep").glob("*.npz"))) == 6
    # the learned model is missing (nothing trained here) and the manifest says so
    # no MVS or splat run is trained here
    assert [x["product"] for x in s["missing"]] == ["learned MVS depth", "splat-family novel views"]
    import open3d as o3d

    pc = np.asarray(o3d.io.read_point_cloud(str(out / "fused_plane_sweep.ply")).points)
    assert len(pc) == s["fused_points"]["plane_sweep"] > 0.3 * 6 * W * H
    assert np.median(np.abs(pc[:, 2])) < 0.01           # the fused points lie on the plane z = 0
    mesh = o3d.io.read_triangle_mesh(str(out / "mesh.ply"))
    assert len(mesh.triangles) > 100
    q = s["mesh_quality"]
    assert q["median_over_extent"] < 0.01 and q["points"] == 400
    assert "cap (arbitrary scale)" in summary_line(m) and "mesh" in summary_line(m)


def test_fewer_than_three_registered_views_writes_a_manifest_saying_what_is_missing(tmp_path):
    make_capture(tmp_path, registered=2, n_views=4)
    s = run(tmp_path)["scenes"]["cap"]
    missing = {x["product"]: x["reason"] for x in s["missing"]}
    assert {"depth", "fused cloud", "mesh", "monocular depth"} <= set(missing)
    assert "2 registered view(s)" in missing["mesh"]
    assert not (tmp_path / "data" / "reconstructions" / "cap" / "mesh.ply").exists()


def test_too_few_views_get_monocular_depth_from_the_best_trained_mono_run(tmp_path):
    """The monocular fallback: with 2 registered views the capture gets per-image depth from the mono_depth
    run with the best validation score (a tiny Eigen run trained here), its domain stated; a worse run
    beside it is not picked."""
    from family_fixtures import FIXTURES
    from reconbench.families import base
    from reconbench.families.mono_depth.config import DataConfig, MonoDepthConfig
    from reconbench.families.mono_depth.registry import MODELS
    from reconbench.families.mono_depth.train import TRAINING
    from reconbench.reconstruct.run import MonoModels

    fx = FIXTURES["mono_depth"]
    eigen = fx.run(MODELS["eigen"])
    models = tmp_path / "mono_models"
    for name, score in (("eigen", 0.3), ("worse", 0.9)):   # the validation score train@mono_depth records
        base.train_run(TRAINING, name, eigen, fx.data(), models / name, progress=False)
        tj = models / name / "train.json"
        tj.write_text(json.dumps({**json.loads(tj.read_text()),
                                  "val_history": [{"step": 1, "abs_rel_median_scaled": score}]}))
    mono = MonoModels(MonoDepthConfig(data=DataConfig(height=16, width=16), models={"eigen": eigen, "worse": eigen}),
                      models)
    make_capture(tmp_path, registered=2, n_views=4)
    d = tmp_path / "data"
    m = reconstruct_source("cap", CFG, MVSConfig(), d / "scenes", d / "poses", d / "models" / "mvs",
                           d / "reconstructions" / "cap", mono=mono)
    s = m["scenes"]["cap"]
    assert "monocular depth" not in {x["product"] for x in s["missing"]}
    assert s["monocular_depth"]["run"] == "eigen" and "synthetic rooms" in s["monocular_depth"]["trained_on"]
    out = d / "reconstructions" / "cap" / "mono_depth"
    depths = [np.load(out / f"{v:04d}.npz")["depth"] for v in range(4)]
    assert all(x.shape == (16, 16) and np.isfinite(x).all() and (x > 0).all() for x in depths)
    assert len(list(out.glob("*.png"))) == 4
    entry = next(f for f in s["files"] if f["path"] == "mono_depth/")
    assert "not metric on other domains" in entry["units"] and entry["images"] == 4


def test_a_source_the_profile_does_not_ingest_gets_a_manifest_not_an_error(tmp_path):
    (tmp_path / "data" / "scenes").mkdir(parents=True)
    index_sources(tmp_path / "data" / "scenes", {"fountain_p11": []})   # named in dvc.yaml, not ingested
    m = run(tmp_path, "fountain_p11")
    assert m["scenes"] == {} and "not ingested" in m["missing"][0]["reason"]
    assert (tmp_path / "data" / "reconstructions" / "fountain_p11" / MANIFEST).is_file()


def test_rgbd_frame_gives_a_tsdf_cloud_and_mesh_in_metres(tmp_path):
    d = tmp_path / "data" / "scenes" / "room"
    (d / "images").mkdir(parents=True)
    (d / "depth").mkdir()
    rng = np.random.default_rng(1)
    Image.fromarray((rng.random((60, 80, 3)) * 255).astype(np.uint8)).save(d / "images" / "0000.png")
    depth = np.full((60, 80), 1.5, np.float32)
    depth[:5] = np.nan
    np.save(d / "depth" / "0000.npy", depth)
    write_cameras(d / "cameras.parquet", [Camera(0, 80, 60, 70.0, 70.0, 39.5, 29.5, np.eye(3), np.zeros(3))])
    write_scene_info(d, SceneInfo(name="room", kind="rgbd", has_gt_cameras=True, extra={"source": "room"}))
    index_sources(d.parent, {"room": ["room"]})
    s = run(tmp_path, "room")["scenes"]["room"]
    assert s["scale"].startswith("metric")    # 1 camera: no path of novel views
    assert [m["product"] for m in s["missing"]] == ["novel views", "splat-family novel views"]
    assert "gaussians.ply" in {f["path"] for f in s["files"]}
    import open3d as o3d

    pc = np.asarray(o3d.io.read_point_cloud(str(tmp_path / "data/reconstructions/room/fused_tsdf.ply")).points)
    assert len(pc) > 100 and abs(np.median(pc[:, 2]) - 1.5) < 0.03


def test_best_learned_run_is_the_lowest_final_validation_abs_rel(tmp_path):
    from reconbench.config import from_dict

    cfg = from_dict(MVSConfig, {"models": {"plane_sweep": {"model": "plane_sweep"}, "a": {"model": "mvsnet"},
                                           "b": {"model": "mvsnet"}, "c": {"model": "mvsnet"}}}, "mvs")
    for run_name, vals in (("a", [0.5, 0.2]), ("b", [0.1, 0.3])):
        (tmp_path / run_name).mkdir()
        (tmp_path / run_name / "train.json").write_text(json.dumps(
            {"val_history": [{"step": i, "abs_rel": v} for i, v in enumerate(vals)]}))
    name, info = best_learned_run(cfg, tmp_path)
    assert name == "a" and info["val_abs_rel"] == 0.2 and set(info["candidates"]) == {"a", "b"}
    assert best_learned_run(cfg, tmp_path / "none")[0] is None


def test_colmap_and_nerfstudio_exports_hold_every_image_with_its_camera(plane, tmp_path):
    import pycolmap

    root, cams, _ = plane
    s = export_scene(root, "cap", "colmap", tmp_path / "colmap")
    rec = pycolmap.Reconstruction(str(tmp_path / "colmap"))
    assert s["images"] == len(rec.images) == 6 and len(rec.points3D) == 400
    for img in rec.images.values():
        c = cams[int(img.name[:4])]
        w2c = img.cam_from_world() if callable(img.cam_from_world) else img.cam_from_world
        assert np.allclose(w2c.matrix()[:3, :3], c.R, atol=1e-6) and np.allclose(w2c.matrix()[:3, 3], c.t, atol=1e-6)
        cam = rec.cameras[img.camera_id]
        assert (cam.width, cam.height) == (W, H) and np.isclose(cam.focal_length_x, F)
        assert (tmp_path / "colmap" / "images" / img.name).is_file()
    export_scene(root, "cap", "nerfstudio", tmp_path / "ns")
    doc = json.loads((tmp_path / "ns" / "transforms.json").read_text())
    assert len(doc["frames"]) == 6 and doc["reconbench"]["scale"].startswith("arbitrary")
    for fr in doc["frames"]:
        c = cams[int(fr["file_path"][7:11])]
        T = np.array(fr["transform_matrix"])
        assert np.allclose(T[:3, 3], c.center) and (fr["w"], fr["h"]) == (W, H)
        assert np.allclose(-T[:3, 2], c.R[2]) and np.allclose(-T[:3, 1], c.R[1])   # OpenGL: looks down -z, y up
        assert (tmp_path / "ns" / fr["file_path"]).is_file()
    assert set(export_scene(root, "cap", "ply", tmp_path / "ply")["files"]) >= {"fused_plane_sweep.ply", "mesh.ply"}
    assert export_scene(root, "cap", "splat", tmp_path / "sp")["files"] == ["gaussians.ply"]
    with pytest.raises(ExportError, match="not found"):
        export_scene(root, "nope", "colmap", tmp_path / "x")


def test_the_best_learned_model_gives_its_own_depth_and_fused_cloud(tmp_path):
    """A trained run folder (run.json + model.pt + train.json, as train@mvs writes them; weights untrained
    here) is picked, loaded and run on the capture: its depth maps and manifest entry exist."""
    import torch

    from reconbench.config import from_dict
    from reconbench.families.base import build_model, jsonable

    make_capture(tmp_path, n_views=4)
    mvs = from_dict(MVSConfig, {"models": {"plane_sweep": {"model": "plane_sweep"}, "small": {
        "model": "mvsnet", "options": {"num_depth": 8, "feat_base": 4, "feat_out": 4, "reg_base": 4,
                                       "refine": False}}}}, "mvs")
    run_dir = tmp_path / "data" / "models" / "mvs" / "small"
    run_dir.mkdir(parents=True)
    run = mvs.models["small"]
    torch.save(build_model(run, None).state_dict(), run_dir / "model.pt")
    (run_dir / "run.json").write_text(json.dumps({"run": "small", "run_config": jsonable(run), "dims_class": None,
                                                  "run_class": f"{type(run).__module__}:{type(run).__qualname__}"}))
    (run_dir / "train.json").write_text(json.dumps({"val_history": [{"step": 1, "abs_rel": 0.4}]}))
    d = tmp_path / "data"
    m = reconstruct_source("cap", dataclasses.replace(CFG, min_confidence=0.0), mvs, d / "scenes", d / "poses",
                           d / "models" / "mvs", d / "reconstructions" / "cap")
    s = m["scenes"]["cap"]
    entry = next(f for f in s["files"] if f["path"] == "depth/small/")
    assert entry["val_abs_rel"] == 0.4 and "tabletop" in entry["trained_on"]
    assert len(list((d / "reconstructions" / "cap" / "depth" / "small").glob("*.npz"))) == 4
    assert "learned MVS depth" not in {x["product"] for x in s["missing"]}


def test_report_says_one_line_per_capture_and_tracks_every_manifest(plane, tmp_path):
    import yaml

    from reconbench.reconstruct.report import section

    root, _, _ = plane
    make_capture(tmp_path, name="bad", registered=1, n_views=3)
    run(tmp_path, "bad")
    text = section(root / "data" / "reconstructions")
    assert text.count("\n- ") == 1 and "cap (arbitrary scale)" in text and "mesh" in text
    bad = section(tmp_path / "data" / "reconstructions")
    assert "no mesh: 1 registered view(s)" in bad
    assert section(tmp_path / "none") is None
    dvc = yaml.safe_load((Path(__file__).resolve().parents[1] / "dvc.yaml").read_text())
    sources = next(v["reconstruct_sources"] for v in dvc["vars"] if "reconstruct_sources" in v)
    assert {f"data/reconstructions/{s}/manifest.json" for s in sources} <= set(dvc["stages"]["report"]["deps"])


def test_scene_page_is_self_contained_with_cameras_points_and_mesh(plane, tmp_path):
    """The report's 3D page: plotly.js inlined (no <script src>), the four traces present (the browser test
    below checks that it draws)."""
    import re

    from reconbench.reconstruct.report import section

    root, _, _ = plane
    text = section(root / "data" / "reconstructions", tmp_path / "scenes")
    assert "[3D view of cap](figures/scenes/cap.html)" in text
    html = (tmp_path / "scenes" / "cap.html").read_text()
    assert not re.search(r"<script[^>]+src=", html) and "Plotly.newPlot" in html
    for name in ("sparse points", "fused points", "mesh", "cameras"):
        assert f'"name":"{name}"' in html


def _alive_in_session(session: int) -> list[int]:
    """PIDs of the live (not zombie) processes of session `session`."""
    import os

    import psutil

    pids = []
    for p in psutil.process_iter():
        try:
            if os.getsid(p.pid) == session and p.status() != psutil.STATUS_ZOMBIE:
                pids.append(p.pid)
        except (OSError, psutil.Error):
            pass
    return pids


def test_scene_page_draws_its_3d_view_in_headless_chromium(plane, tmp_path):
    """The 3D page opened in a real browser (headless Chromium, WebGL on SwiftShader): plotly drew the scene
    into a WebGL canvas, the screenshot is not blank, no console error, and no request left the machine."""
    import numpy as np
    from PIL import Image

    from headless import Browser
    from reconbench.reconstruct.report import section

    root, _, _ = plane
    section(root / "data" / "reconstructions", tmp_path / "scenes")
    with Browser(tmp_path) as browser:
        session = browser.proc.pid
        page = browser.open(tmp_path / "scenes" / "cap.html", checks={
            "traces": "document.querySelector('.js-plotly-plot').data.length",
            "gl_canvases": "Array.from(document.querySelectorAll('canvas')).filter(c => "
                           "c.getContext('webgl') || c.getContext('webgl2')).length",
            "no_webgl": "document.body.innerText.includes('WebGL is not supported')"})
    assert _alive_in_session(session) == [], "Chromium processes left running"
    shot = tmp_path / "scene_page.png"
    shot.write_bytes(page.screenshot_png)
    print(f"screenshot of the scene page: {shot}")
    assert page.errors == [], page.errors
    assert page.remote_requests == [], page.remote_requests
    assert page.values["traces"] == 4 and page.values["gl_canvases"] >= 1 and page.values["no_webgl"] is False, \
        page.values
    img = np.asarray(Image.open(shot).convert("RGB")).astype(np.int16)
    # the scene drew: the coloured points and red frustums cover a good part of the view, where an empty
    # plot shows only its grey-blue axes and white margins (saturation under 0.1)
    saturated = (img.max(-1) - img.min(-1)) > 60
    assert saturated.mean() > 0.02, (saturated.mean(), shot)


def test_unchanged_inputs_keep_the_previous_output_and_a_changed_scene_recomputes(tmp_path):
    make_capture(tmp_path, n_views=3)
    cfg = dataclasses.replace(CFG, long_side=64, num_depth=8)
    first = run(tmp_path, cfg=cfg)
    manifest = tmp_path / "data" / "reconstructions" / "cap" / MANIFEST
    mtime = manifest.stat().st_mtime_ns
    # another capture appears in .contents.json: this source's view and so its inputs are unchanged
    scenes = tmp_path / "data" / "scenes"
    view = scenes / scene_views.source_view("cap")
    contents = scenes / scene_views.CONTENTS
    contents.write_text(json.dumps({**json.loads(contents.read_text()), "other": "b"}))
    assert run(tmp_path, cfg=cfg) == first and manifest.stat().st_mtime_ns == mtime
    view.write_text(json.dumps({"cap": "changed"}))
    assert run(tmp_path, cfg=cfg)["input_key"] != first["input_key"]


def test_view_frame_recovers_a_known_similarity():
    """The completion's `to_scan` comes from `view_frame`: the scale, z-rotation and translation that took the
    scan into the volumetric family's frame, recovered exactly from the points before and after."""
    from reconbench.reconstruct.trees import view_frame
    from reconbench.synthetic.trees import rot_z

    pts = np.random.default_rng(0).normal(size=(500, 3)) * [2.0, 1.0, 5.0]
    R_true, s_true, t_true = rot_z(np.deg2rad(-75.0)), 0.037, np.array([0.5, 0.5, 0.42])
    s, R, t = view_frame(pts, s_true * pts @ R_true.T + t_true)
    assert s == pytest.approx(s_true, rel=1e-12)
    np.testing.assert_allclose(R, R_true, atol=1e-12)
    np.testing.assert_allclose(t, t_true, atol=1e-12)


def test_tree_completion_says_why_it_is_missing(tmp_path):
    """No volumetric family, no metrics file, no real_trees rows: each a `missing` entry with the reason;
    with rows, the best real run and its validation-calibrated threshold."""
    from reconbench.reconstruct.run import Products
    from reconbench.reconstruct.trees import NO_VOLUMETRIC, VolumetricModels, best_real_run, complete_tree

    reasons = []
    for vol in (NO_VOLUMETRIC, VolumetricModels(cfg=object(), metrics_file=tmp_path / "volumetric.json")):
        out = Products(tmp_path, "")
        complete_tree(None, out, vol)
        reasons.append(out.missing[0]["reason"])
    assert "not in params `families`" in reasons[0] and "run evaluate@volumetric first" in reasons[1]
    assert best_real_run({"runs": {}})[0] is None and "real_trees" in best_real_run({"runs": {}})[2]
    m = {"real_trees": {"best_run": "b"}, "runs": {"b": {"threshold_calibrated": 0.35}}}
    assert best_real_run(m) == ("b", 0.35, "")

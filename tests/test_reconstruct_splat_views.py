"""reconstruct.splat_views: novel views of a posed capture from the splat family's own trained model (the run with
the best validation PSNR), its held-out check, and the reasons when it cannot run."""

import dataclasses
import json

import numpy as np
import pytest

from test_reconstruct import CFG, make_capture
from reconbench.families.mvs.config import MVSConfig
from reconbench.reconstruct.run import reconstruct_source
from reconbench.reconstruct.splat_views import (SplatModels, best_splat_run, camera_spacing, nearest_views,
                                                training_spacing)


def test_camera_spacing_and_nearest_views_known_answers(tmp_path):
    # centres on a line at 0, 1, 3: nearest-neighbour distances 1, 1, 2 -> median 1
    assert camera_spacing(np.array([[0, 0, 0], [1, 0, 0], [3, 0, 0.0]])) == 1.0
    # two training scenes with spacings 0.1 and 0.3 (camera centres C = -R^T t with R = I) -> median 0.2
    vm = np.tile(np.eye(4), (6, 1, 1))
    vm[:, 0, 3] = -np.array([0, 0.1, 0.2, 0, 0.3, 0.6])
    np.savez(tmp_path / "train.npz", viewmats=vm.astype(np.float32), scene=np.array([0, 0, 0, 1, 1, 1], np.int32))
    assert training_spacing(tmp_path / "train.npz") == pytest.approx(0.2, rel=1e-6)
    # axes first (view 2 looks the same way as the query), ties by distance (views 0 and 1 share an axis)
    axes = np.array([[0, 0, 1], [0, 0, 1], [0, 0.6, 0.8], [1, 0, 0.0]])
    axes[2] /= np.linalg.norm(axes[2])
    centres = np.array([[5, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0.0]])
    q = np.array([0, 0.6, 0.8])
    assert nearest_views(q, np.zeros(3), axes, centres, 3).tolist() == [2, 1, 0]
    assert nearest_views(q, np.zeros(3), axes, centres, 2, exclude=2).tolist() == [1, 0]


@pytest.fixture(scope="module")
def splat_runs(tmp_path_factory):
    """Two tiny splatnet runs trained here, with the validation PSNRs train@splat would record (b is the better),
    and a training-views file whose camera spacing is 0.25."""
    from family_fixtures import FIXTURES
    from reconbench.families import base
    from reconbench.families.splat.config import SplatConfig
    from reconbench.families.splat.registry import MODELS
    from reconbench.families.splat.train import TRAINING

    root = tmp_path_factory.mktemp("splat_runs")
    fx = FIXTURES["splat"]
    run = fx.run(MODELS["splatnet"])
    run = dataclasses.replace(run, train=dataclasses.replace(run.train, steps=2, checkpoint_every=1))
    data = fx.data()
    models = data.train.models_dir          # holds the fixture's teacher run, which the splatnet runs load
    for name, score in (("a", 11.0), ("b", 12.5)):
        base.train_run(TRAINING, name, run, data, models / name, progress=False)
        tj = models / name / "train.json"
        tj.write_text(json.dumps({**json.loads(tj.read_text()), "val_history": [{"step": 2, "psnr": score}]}))
    vm = np.tile(np.eye(4), (3, 1, 1))
    vm[:, 0, 3] = -np.array([0, 0.25, 0.5])
    np.savez(root / "train.npz", viewmats=vm.astype(np.float32), scene=np.zeros(3, np.int32))
    cfg = SplatConfig(models={"a": run, "b": run})
    return SplatModels(cfg, models, root / "train.npz")


def _run(root, splat, cfg):
    d = root / "data"
    return reconstruct_source("cap", cfg, MVSConfig(), d / "scenes", d / "poses", d / "models" / "mvs",
                              d / "reconstructions" / "cap", reuse=False, splat=splat)


def test_posed_capture_gets_novel_views_from_the_best_splat_run_with_a_held_out_check(tmp_path, splat_runs):
    import imageio_ffmpeg
    from PIL import Image

    from reconbench.reconstruct.report import section

    cams = make_capture(tmp_path, n_views=5)
    cfg = dataclasses.replace(CFG, long_side=64, num_depth=12, novel_frames=5, novel_long_side=64, splat_held_out=3)
    s = _run(tmp_path, splat_runs, cfg)["scenes"]["cap"]
    assert not [m for m in s["missing"] if m["product"] == "splat-family novel views"], s["missing"]
    f = s["splat_family"]
    assert f["run"] == "b" and f["candidates"] == {"a": 11.0, "b": 12.5} and f["model_input_size"] == 32
    # the world is scaled to the training spacing (0.25) over the capture's (a ring of 5 at radius 0.6)
    ring = camera_spacing(np.stack([c.center for c in cams]))
    assert f["scale_factor"] == pytest.approx(0.25 / ring, rel=1e-9)
    h = f["held_out"]
    assert h["views"] == [0, 2, 4] and all(np.isfinite(h[k]) for k in ("psnr", "ssim", "mean_colour_psnr",
                                                                          "fused_gaussians_psnr"))
    out = tmp_path / "data" / "reconstructions" / "cap"
    pngs = sorted((out / "splat_views").glob("*.png"))
    vc = json.loads((out / "novel_views" / "cameras.json").read_text())
    assert len(pngs) == 5 and np.asarray(Image.open(pngs[0])).shape == (vc["height"], vc["width"], 3)
    frames = json.loads((out / "splat_views" / "frames.json").read_text())
    # frame 0 is camera 0's pose: its context holds camera 0 itself and one neighbour on the ring
    assert frames["run"] == "b" and 0 in frames["context_views_per_frame"][0]
    assert all(len(c) == cfg.splat_context for c in frames["context_views_per_frame"])
    gen = imageio_ffmpeg.read_frames(str(out / "splat_views.mp4"))
    assert tuple(next(gen)["size"]) == (vc["width"], vc["height"]) and sum(1 for _ in gen) == 5
    files = {x["path"] for x in s["files"]}
    assert {"splat_views/", "splat_views.mp4"} <= files
    text = section(tmp_path / "data" / "reconstructions", tmp_path / "figures" / "scenes")
    assert "[splat-family novel views of cap (MP4)](figures/scenes/cap_splat_views.mp4)" in text
    assert "splat family (b)" in text and (tmp_path / "figures" / "scenes" / "cap_splat_views.png").is_file()


def test_splat_family_views_say_why_they_are_missing(tmp_path, splat_runs):
    from reconbench.families.splat.config import SplatConfig

    make_capture(tmp_path, n_views=3)
    cfg = dataclasses.replace(CFG, long_side=64, num_depth=12, novel_frames=3, novel_long_side=32)

    def reason(splat, c=cfg):
        s = _run(tmp_path, splat, c)["scenes"]["cap"]
        return {m["product"]: m["reason"] for m in s["missing"]}.get("splat-family novel views")

    assert "not in params `families`" in reason(SplatModels())
    assert "no trained splatnet run" in reason(SplatModels(SplatConfig(models=splat_runs.cfg.models),
                                                           tmp_path / "no_models", splat_runs.train_views))
    assert "dataset@splat" in reason(splat_runs._replace(train_views=tmp_path / "absent.npz"))
    assert "3 camera(s)" in reason(splat_runs, dataclasses.replace(cfg, splat_context=3))
    assert "is off" in reason(splat_runs, dataclasses.replace(cfg, splat_family=False))
    assert best_splat_run(splat_runs.cfg, splat_runs.models_root)[0] == "b"
    # a rotation-only capture: every camera at the origin
    from test_reconstruct import _cams
    from reconbench.reconstruct.run import Products
    from reconbench.reconstruct.splat_views import family_views
    from reconbench.scene import Camera

    spun = [Camera(c.view, c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.R, np.zeros(3)) for c in _cams(3)]
    out = Products(tmp_path / "spun", "")
    family_views(out, "spun", spun, [np.zeros((96, 128, 3), np.uint8)] * 3, cfg, splat_runs)
    assert "share one centre" in out.missing[0]["reason"] and not out.files

"""The mono_depth family end to end on the tiny profile: dataset, train_all, evaluate, report section.

Scenes are made by the real ingest readers (tiny tabletops, the two real RGB-D frames of ../shared/data);
the stages' code runs in-process (the one DVC end-to-end test is tests/test_pipeline_e2e.py).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from reconbench import config
from reconbench.families import StageContext
from reconbench.families.base import train_all
from reconbench.families.mono_depth import dataset, evaluate, report
from reconbench.families.mono_depth.config import MonoDepthConfig
from reconbench.families.mono_depth.data import load_digits_split, load_split
from reconbench.families.mono_depth.train import TRAINING
from reconbench.ingest.config import SourceConfig



@pytest.fixture(scope="module")
def tiny(tmp_path_factory, shared_data):
    from reconbench.ingest.readers.rgbd import read_rgbd
    from reconbench.synthetic.tabletop import ingest as tabletop_ingest

    root = tmp_path_factory.mktemp("mono")
    eff = config.resolve(config.load_raw(config.REPO_ROOT / "params.yaml"), "tiny")
    cfg = config.from_dict(MonoDepthConfig, eff["mono_depth"], "mono_depth")
    tab = next(s for s in eff["ingest"]["sources"] if s["kind"] == "synthetic_tabletop")
    scenes = root / "data" / "scenes"
    scenes.mkdir(parents=True)
    ctx_ingest = SimpleNamespace(seed=0, png_compress_level=1, max_image_size=640, resolve=lambda p: Path(p))
    tabletop_ingest(SourceConfig(**tab), scenes, ctx_ingest)
    read_rgbd(SourceConfig(name="rgbd_real", kind="rgbd", path=str(shared_data / "rgbd_real")), scenes,
              ctx_ingest)
    ctx = StageContext(root=root, family="mono_depth", seed=0)
    counts = dataset.build(cfg, ctx)
    summary = train_all(TRAINING, cfg, ctx, tracker=None, progress=False)
    metrics = json.loads(json.dumps(evaluate.evaluate_all(cfg, ctx)))
    return SimpleNamespace(cfg=cfg, ctx=ctx, counts=counts, summary=summary, metrics=metrics)


def test_dataset_splits_by_scene(tiny):
    c = tiny.counts
    assert c["train"] > 0 and c["test"] == 2 and c["val"] > 0 and c["tabletop"] == 8 and c["real"] == 2
    splits = {sp: load_split(tiny.ctx.dataset, sp) for sp in ("train", "val", "test", "tabletop", "real")}
    scenes = {sp: set(a.scene.tolist()) for sp, a in splits.items()}
    for a in scenes:
        for b in scenes:
            assert a == b or not (scenes[a] & scenes[b]), (a, b)
    assert scenes["real"] == {"rgbd_real_nyu", "rgbd_real_sun"}
    assert scenes["tabletop"] == {"tabletop_02"}  # the MVS family's test scene (the last one)
    assert splits["train"].rgb.shape[1:] == (24, 32, 3) and splits["train"].depth.dtype == np.float32


def test_every_run_trained_and_the_metrics_have_the_issue_shape(tiny):
    assert set(tiny.summary) == set(tiny.cfg.models)
    m = tiny.metrics
    for run in ("grid_lstm_depth", "eigen", "pretrained_conv", "pretrained_grid_lstm"):
        r = m[run]
        for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "delta1", "delta2", "delta3"):
            assert math.isfinite(r[k]) and math.isfinite(r["median_scaled"][k]), (run, k)
            assert math.isfinite(r["tabletop"][k])
        assert set(r["real"]) == {"rgbd_real_nyu", "rgbd_real_sun"}
        assert math.isfinite(r["real"]["rgbd_real_nyu"]["median_scaled"]["abs_rel"])
        assert r["ms_per_sample"] > 0 and r["peak_mem_mb"] > 0 and r["steps"] == 3
    assert set(m["digits"]) >= {"grid_lstm_digits", "lenet"}
    # LeNet's accuracy counted here from its saved weights on the digits test images (the tiny run is too
    # short for a bar on the value itself)
    import torch

    from reconbench.families.base import load_model

    d = load_digits_split(tiny.cfg.digits.test_fraction, tiny.cfg.digits.seed)
    net = load_model(Path(tiny.ctx.models) / "lenet", tiny.cfg.models["lenet"]).eval()
    with torch.no_grad():
        right = int((net(torch.from_numpy(d.x_test)).argmax(1).numpy() == d.y_test).sum())
    assert m["digits"]["lenet"]["acc"] == pytest.approx(right / len(d.y_test))
    assert set(m["addition"]) == {f"{r}{s}" for r in ("grid_lstm_addition", "stacked_lstm") for s in ("", "_seed1", "_seed2")}
    assert {a["seed"] for a in m["addition"].values()} == {0, 1, 2} and {a["digits"] for a in m["addition"].values()} == {2}
    assert "constant_median" in m["baselines"] and "layout_prior" in m["baselines"]
    assert math.isfinite(m["baselines"]["layout_prior"]["real"]["rgbd_real_sun"]["median_scaled"]["abs_rel"])


def test_constant_baseline_known_answers(tiny):
    """The constant is the median of every finite training depth, computed here from the train split (not
    read from the metrics it checks). Raw AbsRel: mean over test frames of mean |c - g| / g over the valid
    pixels (min_depth < g <= max_depth). Median-scaled, the constant becomes each frame's median of its
    finite positive depths m, so that AbsRel is the mean of |m - g| / g: independent of c."""
    b = tiny.metrics["baselines"]["constant_median"]
    train, test = load_split(tiny.ctx.dataset, "train"), load_split(tiny.ctx.dataset, "test")
    c = float(np.median(train.depth[np.isfinite(train.depth)]))
    assert b["depth_m"] == pytest.approx(c, rel=1e-6)
    lo, hi = tiny.cfg.eval.min_depth, tiny.cfg.eval.max_depth
    raw, scaled = [], []
    for g in test.depth:
        v = g[np.isfinite(g) & (g > lo) & (g <= hi)]
        m = np.median(g[np.isfinite(g) & (g > 0)])
        raw.append(np.mean(np.abs(c - v) / v))
        scaled.append(np.mean(np.abs(m - v) / v))
    assert len(raw) == 2
    assert b["abs_rel"] == pytest.approx(float(np.mean(raw)), rel=1e-5)
    assert b["median_scaled"]["abs_rel"] == pytest.approx(float(np.mean(scaled)), rel=1e-5)


def test_layout_prior_known_answers():
    """Frames that are one layout times a per-frame scale give that layout back (its median rescaled to the
    median of all depths), mirrored; a pixel no frame sees gets that median; NaN / <= 0 count as unseen."""
    layout = np.array([[1.0, 2.0, 4.0], [2.0, 2.0, 2.0]])           # its median is 2
    frames = np.stack([layout * s for s in (0.5, 1.0, 3.0)])
    frames[0, 0, 0], frames[1, 0, 0], frames[2, 0, 0] = np.nan, -1.0, 0.0   # pixel (0, 0) seen by no frame
    frames[1, 1, 1] = np.nan                                         # another pixel seen by two frames
    prior = evaluate.layout_prior(frames)
    med = float(np.median(frames[np.isfinite(frames) & (frames > 0)]))
    rel = np.log(layout / 2.0)
    rel[0, 0] = 0.0
    want = np.exp(0.5 * (rel + rel[:, ::-1])) * med
    assert prior.shape == (2, 3) and np.allclose(prior, want, rtol=1e-6)
    assert np.isclose(prior[0, 0], prior[0, 2]) and np.isclose(prior[0, 0], np.sqrt(2.0) * med)
    with pytest.raises(ValueError, match="no valid depth"):
        evaluate.layout_prior(np.full((2, 2, 2), np.nan))


def test_report_section_renders(tiny):
    md = report.section(tiny.metrics, tiny.ctx, tiny.ctx.root / "figs")
    # run and frame names are user text: escaped for Markdown (underscores backslashed)
    assert "## Monocular depth" in md and r"grid\_lstm\_depth" in md and r"rgbd\_real\_nyu" in md
    assert "not MNIST" in md and "nan" not in md.lower().replace("n/a", "")
    assert "equal frozen ImageNet VGG16 features, Grid LSTM vs convolutional context" in md
    assert "mean over 3 and 3 training seeds" in md


def test_pretrained_runs_train_on_the_feature_cache(tiny):
    """The pretrained runs trained on the dataset's cached encoder maps; their checkpoints hold only the
    trained head (the frozen VGG16 is not saved 6 times), and `parameters` counts the head alone."""
    import torch

    from reconbench.families.mono_depth.data import FEATURES

    assert (Path(tiny.ctx.dataset) / FEATURES).is_file()
    for run in ("pretrained_conv", "pretrained_grid_lstm"):
        r = tiny.metrics[run]
        assert r["feature_cache"] is True and r["encoder"].startswith("vgg16") and r["encoder_params"] > 1e7
        assert r["replicate_of"] == run and tiny.metrics[f"{run}_seed1"]["replicate_of"] == run
        sd = torch.load(Path(tiny.ctx.models) / run / "model.pt", map_location="cpu", weights_only=False)
        sd = sd.get("model", sd) if isinstance(sd, dict) else sd
        keys = list(sd.keys()) if isinstance(sd, dict) else []
        assert keys and not any("encoder" in k and "body" in k for k in keys), keys[:5]
        assert r["parameters"] < 1e6


def test_frame_without_valid_depth_is_skipped_not_nan(tmp_path, caplog):
    from reconbench.families.mono_depth.dataset import scene_frames
    from reconbench.scene import Scene, SceneInfo, write_scene_info
    from PIL import Image

    d = tmp_path / "bad"
    (d / "images").mkdir(parents=True)
    (d / "depth").mkdir()
    for i, depth in enumerate([np.full((8, 8), np.nan), np.full((8, 8), np.inf), np.ones((8, 8))]):
        Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(d / "images" / f"{i:04d}.png")
        np.save(d / "depth" / f"{i:04d}.npy", depth.astype(np.float32))
    write_scene_info(d, SceneInfo(name="bad", kind="rgbd"))
    with caplog.at_level("WARNING"):
        frames = scene_frames(Scene.open(d), 8, 8, 10.0, 0.05)
    assert [f[0] for f in frames] == [2]
    assert "bad view 0" in caplog.text and "bad view 1" in caplog.text

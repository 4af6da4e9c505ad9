"""Real RGB-D sources for mono_depth: the new folder layouts ingest with their intrinsics, each source is
scored as the field reports (per image, pooled, SI-log, NYU's protocol) and the report's verdict per source
follows its numbers."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from reconbench.families.mono_depth.config import EvalConfig
from reconbench.families.mono_depth.data import DepthArrays
from reconbench.families.mono_depth.evaluate import source_metrics
from reconbench.families.mono_depth.report import source_claims, source_rows
from reconbench.ingest.config import SourceConfig
from reconbench.ingest.detect import detect_format
from reconbench.ingest.readers.rgbd import read_rgbd
from reconbench.metrics import depth as dm

CTX = SimpleNamespace(seed=0, png_compress_level=1, max_image_size=640, resolve=lambda p: Path(p))


def _frame(h=24, w=32, seed=0):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth_mm = rng.integers(600, 2500, (h, w)).astype(np.uint16)
    depth_mm[:3] = 0
    return rgb, depth_mm


def test_subfolder_and_nyu_layouts_ingest_with_their_intrinsics(tmp_path):
    osd = tmp_path / "osd"
    (osd / "rgb").mkdir(parents=True)
    (osd / "depth").mkdir()
    for i in (0, 1, 10):
        rgb, d = _frame(seed=i)
        Image.fromarray(rgb).save(osd / "rgb" / f"learn{i}.png")
        Image.fromarray(d).save(osd / "depth" / f"learn{i}.png")
    nyu = tmp_path / "nyu"
    nyu.mkdir()
    rgb, d = _frame(seed=5)
    Image.fromarray(rgb).save(nyu / "rgb_00050.jpg")
    Image.fromarray(d).save(nyu / "sync_depth_00050.png")
    (nyu / "SOURCE_test_annotations.json").write_text(json.dumps(
        {"files": [{"cam_in": [518.8579, 519.46961, 325.58245, 253.73617], "rgb": "x", "depth": "y"}]}))
    assert detect_format(osd) == "rgbd" and detect_format(nyu) == "rgbd"
    scenes = tmp_path / "scenes"
    names = read_rgbd(SourceConfig(name="osd", kind="rgbd", path=str(osd)), scenes, CTX)
    assert names == ["osd_learn0", "osd_learn1", "osd_learn10"]          # natural order
    info = json.loads((scenes / "osd_learn1" / "scene.json").read_text())
    assert info["extra"]["source"] == "osd" and info["extra"]["depth_format"] == "mm"
    assert info["extra"]["depth_median_m"] == pytest.approx(np.median(_frame(seed=1)[1][3:]) / 1000, rel=1e-3)
    read_rgbd(SourceConfig(name="nyu", kind="rgbd", path=str(nyu)), scenes, CTX)
    import pandas as pd

    cam = pd.read_parquet(scenes / "nyu_00050" / "cameras.parquet").iloc[0]
    assert cam["fx"] == pytest.approx(518.8579) and cam["cy"] == pytest.approx(253.73617)
    info = json.loads((scenes / "nyu_00050" / "scene.json").read_text())
    assert "annotations" in info["extra"]["intrinsics"]


def test_missing_colour_image_names_both_files(tmp_path):
    osd = tmp_path / "osd"
    (osd / "rgb").mkdir(parents=True)
    (osd / "depth").mkdir()
    Image.fromarray(_frame()[1]).save(osd / "depth" / "a.png")
    from reconbench.ingest.common import IngestError

    with pytest.raises(IngestError, match=r"depth/a.png: no matching .*rgb/a"):
        read_rgbd(SourceConfig(name="osd", kind="rgbd", path=str(osd)), tmp_path / "scenes", CTX)


def test_si_log_and_pooled_known_answers():
    g = np.array([[1.0, 2.0], [4.0, 8.0]])
    assert dm.si_log(3 * g, g) == pytest.approx(0.0, abs=1e-9)
    e = np.array([0.0, 0.0, 1.0, 1.0])       # half the pixels e-times too far: std of e is 0.5
    assert dm.si_log(g * np.exp(e.reshape(2, 2)), g) == pytest.approx(50.0)
    pooled = dm.pooled_metrics([np.array([2.0]), np.ones(3)], [np.array([1.0]), np.ones(3)])
    assert pooled["abs_rel"] == pytest.approx(0.25) and pooled["delta1"] == pytest.approx(0.75)


def test_nyu_protocol_crop_range_and_clamp():
    gt = np.full((480, 640), 2.0)
    gt[0, 0], gt[100, 100], gt[200, 200] = 1.0, 12.0, 0.0005      # outside the crop, too far, too near
    pred = np.full((480, 640), 2.0)
    pred[300, 300] = 50.0                                          # clamped to 10
    p, g = dm.nyu_protocol(pred, gt)
    assert np.isnan(g[0, 0]) and np.isnan(g[100, 100]) and np.isnan(g[200, 200]) and g[300, 300] == 2.0
    assert p[300, 300] == 10.0 and int(np.isfinite(g).sum()) == (471 - 45) * (601 - 41) - 2


def test_source_metrics_known_answers():
    """Two sources; predictions twice the truth: raw AbsRel 1, median-scaled 0; NYU frames ignore the
    pixels outside the Eigen crop (a large error placed there changes nothing)."""
    h, w = 48, 64
    gt = np.stack([np.full((h, w), 1.0 + k) for k in range(4)]).astype(np.float32)
    pred = 2 * gt
    pred[2, 0, 0] = 1000.0                      # outside NYU's crop of frame 2 (an nyu_* scene)
    arrays = DepthArrays(np.zeros((4, h, w, 3), np.uint8), gt, np.array(["a_0", "a_1", "nyu_0", "nyu_1"]),
                         np.zeros(4, np.int64))
    ec = EvalConfig(nyu_protocol=["nyu_*"], bootstrap=200)
    out = source_metrics(pred, arrays, {"a_0": "a", "a_1": "a", "nyu_0": "nyu", "nyu_1": "nyu"}, ec)
    assert set(out) == {"a", "nyu"} and out["a"]["frames"] == 2 and out["nyu"]["nyu_protocol_frames"] == 2
    for src in ("a", "nyu"):
        assert out[src]["per_image"]["abs_rel"] == pytest.approx(1.0)
        assert out[src]["per_image_median_scaled"]["abs_rel"] == pytest.approx(0.0, abs=1e-9)
        assert out[src]["pooled"]["abs_rel"] == pytest.approx(1.0)
        assert out[src]["per_image"]["si_log"] == pytest.approx(0.0, abs=1e-6)
        assert out[src]["ci95"]["abs_rel"] == pytest.approx([1.0, 1.0])


def _src(values, frames=None):
    v = list(values)
    return {"frames": len(v), "nyu_protocol_frames": 0, "scenes": [f"s{i}" for i in range(len(v))],
            "frame_median_scaled_abs_rel": v, "per_image": {"abs_rel": 0.5, "si_log": 20.0},
            "per_image_median_scaled": {"abs_rel": float(np.mean(v)), "delta1": 0.5},
            "pooled_median_scaled": {"abs_rel": float(np.mean(v))}}


def _metrics(model_vals):
    m = {"baselines": {"constant_median": {"sources": {"tab": _src([0.30] * 12)}},
                       "layout_prior": {"sources": {"tab": _src([0.28] * 12)}}}}
    for r, vals in model_vals.items():
        m[r] = {"abs_rel": 0.1, "model": "eigen", "steps": 10, "replicate_of": r, "sources": {"tab": _src(vals)}}
    return m


def test_source_claim_follows_the_numbers():
    good = _metrics({"eigen": list(np.linspace(0.18, 0.22, 12))})        # 33% below, interval below both
    assert "**holds**" in source_claims(good)[0] and "12 frames" in source_claims(good)[0]
    close = _metrics({"eigen": list(np.linspace(0.20, 0.32, 12))})       # mean 0.26: only 13% below
    assert "**does not hold**" in source_claims(close)[0]
    few = _metrics({"eigen": [0.1] * 5})
    few["baselines"]["constant_median"]["sources"]["tab"] = _src([0.3] * 5)
    assert source_claims(few) == []                                      # too few frames for a verdict
    rows = source_rows(good)
    assert [r[1] for r in rows] == ["eigen", "constant_median", "layout_prior"] and rows[0][2] == 12


def test_real_holdout_split_is_by_frame_order_within_the_source():
    from reconbench.families.mono_depth.dataset import real_splits

    def scene(name, source):
        return SimpleNamespace(name=name, info=SimpleNamespace(extra={"source": source}))

    scenes = [scene(f"osd_learn{i}", "osd") for i in (0, 1, 2, 3, 10, 11)] + [scene("nyu_1", "nyu")]
    out = real_splits(scenes, ["osd"], 3)
    # natural order learn0, 1, 2, 3, 10, 11: k = 0 and 3 held out (learn0, learn3)
    assert {n: sp for n, (sp, _) in out.items()} == {
        "osd_learn0": "real", "osd_learn1": "train", "osd_learn2": "train", "osd_learn3": "real",
        "osd_learn10": "train", "osd_learn11": "train", "nyu_1": "real"}
    assert all(sp == "real" for sp, _ in real_splits(scenes, [], 3).values())


def test_addition_claim_over_seeds():
    from reconbench.families.mono_depth.report import addition_claim

    add = {f"{m}{s}": {"model": m, "digit_acc": a, "digits": 2} for m, accs in
           (("grid_lstm_addition", (0.70, 0.66, 0.68)), ("stacked_lstm", (0.60, 0.62, 0.58))) for s, a in zip("abc", accs)}
    line = addition_claim(add)[0]
    assert "0.680 (0.660-0.700) vs 0.600 (0.580-0.620)" in line and "the Grid LSTM is better (every seed)" in line
    add["stacked_lstma"]["digit_acc"] = 0.69
    assert "no clear winner" in addition_claim(add)[0]


def test_pretrained_context_verdict_on_a_real_source_has_paired_intervals():
    from reconbench.families.mono_depth.report import depth_runs, pretrained_context_claim, replicates

    conv = list(np.linspace(0.10, 0.21, 12))

    def metrics(grid):
        m = _metrics({})
        for r, ctx, vals in (("pretrained_conv", "conv", conv), ("pretrained_grid_lstm", "grid_lstm", grid)):
            m[r] = {"abs_rel": 0.1, "model": "pretrained_depth", "context": ctx, "steps": 10, "replicate_of": r,
                    "median_scaled": {"abs_rel": float(np.mean(vals))}, "sources": {"tab": _src(vals)}}
        return m

    better = metrics([v - 0.05 for v in conv])               # every frame 0.05 better: the interval is a point
    lines = pretrained_context_claim(better, depth_runs(better), replicates(better))
    assert len(lines) == 2 and "real source tab (12 frames" in lines[1]
    assert "paired difference -0.050 (-0.050 to -0.050): the Grid LSTM context is better" in lines[1]
    tie = metrics([v + (0.01 if i % 2 else -0.01) for i, v in enumerate(conv)])   # +-0.01 in turn: mean 0
    assert "no difference measurable" in pretrained_context_claim(tie, depth_runs(tie), replicates(tie))[1]
    worse = metrics([v + 0.02 for v in conv])
    assert "the convolutional context is better" in pretrained_context_claim(worse, depth_runs(worse), replicates(worse))[1]

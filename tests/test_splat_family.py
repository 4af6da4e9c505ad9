"""The splat family end to end on the tiny profile (outside DVC): dataset, train_all, evaluate, report."""

from __future__ import annotations

import json
import logging
import math
import types
from pathlib import Path

import numpy as np
import pytest
import torch

from reconbench import config
from reconbench.families import StageContext
from reconbench.families.base import load_model, train_all
from reconbench.families.splat import data as DT
from reconbench.families.splat import dataset as DS
from reconbench.families.splat import evaluate as EV
from reconbench.families.splat import report as RP
from reconbench.families.splat.config import SplatConfig
from reconbench.families.splat.train import TRAINING
from reconbench.synthetic.tabletop import ingest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("splat")
    src = types.SimpleNamespace(name="tabletop", options={"n_scenes": 3, "views": 8, "width": 64, "height": 48,
                                                          "supersample": 1})
    ingest(src, root / "data" / "scenes", types.SimpleNamespace(seed=0))
    cfg = config.section(SplatConfig, "splat", REPO / "params.yaml", profile="tiny")
    cfg.data.real_scenes = ["tabletop_00", "missing_scene"]  # exercises the real-scene path (and a logged skip)
    cfg.eval.probe_frames = str((REPO / ".." / "shared" / "data" / "rgbd_osd_tabletop").resolve())  # real frames
    ctx = StageContext(root=root, family="splat")
    manifest = DS.build(cfg, ctx)
    summary = train_all(TRAINING, cfg, ctx, tracker=None, progress=False)
    return cfg, ctx, manifest, summary


def test_dataset_splits_by_scene(trained):
    cfg, ctx, manifest, _ = trained
    sp = manifest["splits"]
    assert [len(sp[k]["scenes"]) for k in ("train", "val", "test")] == [1, 1, 1]
    assert not set(sp["train"]["scenes"]) & set(sp["test"]["scenes"])
    v = DS.load_views(ctx.dataset, "test")
    S = cfg.data.image_size
    assert v.images.shape == (8, S, S, 3) and v.cls.max() >= 2 and np.isfinite(v.depth).mean() > 0.5


def test_training_order_and_modes(trained):
    cfg, ctx, _, summary = trained
    assert list(summary) == ["teacher", "teacher_branch", "frozen", "full", "lora"]
    share = {k: summary[k]["trainable_params"] for k in ("frozen", "full", "lora")}
    assert share["frozen"] < share["lora"] < share["full"]
    net = load_model(Path(ctx.models) / "lora", cfg.models["lora"])
    teacher = load_model(Path(ctx.models) / "teacher", cfg.models["teacher"])
    # the student's frozen teacher copy holds the trained teacher's weights
    assert all(torch.equal(a, b) for a, b in zip(net.teacher.state_dict().values(), teacher.vit.state_dict().values()))
    branch = load_model(Path(ctx.models) / "teacher_branch", cfg.models["teacher_branch"])
    assert all(torch.equal(a, b) for a, b in zip(net.heads.reg.state_dict().values(), branch.heads.reg.state_dict().values()))


def test_evaluate_and_report(trained, caplog):
    cfg, ctx, _, _ = trained
    with caplog.at_level(logging.WARNING):
        metrics = EV.evaluate_all(cfg, ctx)
    assert "8 views skipped" in caplog.text  # 8 context + 2 targets > 8 views: a logged skip, not a crash
    assert "16 views skipped" in caplog.text
    for run in ("frozen", "full", "lora", "per_scene_opt"):
        assert set(metrics[run]["views"]) == {"2", "4"}
        v = metrics[run]["views"]["2"]
        for k in ("psnr", "ssim", "lpips", "abs_rel", "delta1") + (("miou", "macc") if run != "per_scene_opt" else ()):
            assert v[k] is not None and math.isfinite(v[k]), (run, k)
    lora = metrics["lora"]
    assert set(lora["probe"]) == {"before", "after"} and lora["steps"] == 3 and lora["trainable_params"] > 0
    # known answers of the 2D probe: the frozen run's backbone is the teacher's weights, so its probe is the
    # teacher's to the bit (same seed, same thread count); every run is probed against the same "before"
    before = metrics["teacher"]["probe"]["before"]
    assert metrics["frozen"]["probe"] == {"before": before, "after": before}
    assert lora["probe"]["before"] == before == metrics["full"]["probe"]["before"]
    # AUC@t is the mean of a non-decreasing recall curve over [0, t]: it cannot fall as t grows
    pa = lora["views"]["2"]
    assert pa["pose_auc5"] <= pa["pose_auc10"] <= pa["pose_auc20"], pa
    assert math.isfinite(metrics["real"]["tabletop_00"]["psnr"]) and "missing_scene" not in metrics["real"]
    assert set(metrics["mean_context"]["views"]) == {"2", "4"} and metrics["mean_context"]["model"] == "constant"
    assert json.loads(json.dumps(metrics)) == metrics  # plain JSON: it survives a round trip unchanged
    fr = metrics["forgetting_real"]
    assert fr["frames"]["n"] == 45 and set(fr) >= {"teacher", "frozen", "full", "lora", "pairs"}
    # the frozen run's backbone is the teacher's weights: CKA 1 and the teacher's probe, to the bit
    assert fr["frozen"]["cka"] == pytest.approx(1.0) and fr["frozen"]["probe_applied"] == fr["teacher"]["probe_applied"]
    lo, hi = fr["lora"]["probe_applied_ci"]
    assert lo <= fr["lora"]["probe_applied"] <= hi
    # the per-scene baseline gets the feed-forward model's inputs (RGB + cameras): no semantics, a time curve
    ps = metrics["per_scene_opt"]
    assert ps["fair"] and ps["views"]["2"]["miou"] is None and ps["views"]["2"]["ms_per_scene"] > 0
    assert [c["step"] for c in ps["views"]["2"]["curve"]] == cfg.models["per_scene_opt"].options.curve
    assert all(metrics[r]["views"][n]["ms_per_scene"] > 0 for r in ("lora", "per_scene_opt") for n in ("2", "4"))
    md = RP.section(metrics, ctx, ctx.root / "figs")
    assert "Forgetting on real frames no model saw" in md and "at equal time" in md
    assert "| lora | 2 |" in md and "Forgetting" in md and "| mean\\_context | 2 |" in md
    # each verdict line says what its numbers say (computed here, not read from the report)
    triv = metrics["mean_context"]["views"]["2"]["psnr"]
    for run in ("frozen", "full", "lora"):
        a = metrics[run]["views"]["2"]["psnr"]
        word = "holds" if a > triv else "does not hold"
        assert (f"- {run} beats the trivial baseline (the context's mean colour everywhere) at 2 views: "
                f"**{word}** (PSNR {a:.2f} vs {triv:.2f} dB).") in md, (run, a, triv)
    mf, ml = metrics["full"]["probe"], metrics["lora"]["probe"]
    dl = ml["after"] - before
    assert (f"LoRA {ml['after']:.3f} ({dl:+.3f}: "
            f"{'within 1% or better' if dl >= -0.01 * before else 'more than 1% lower'})") in md
    assert "| PSNR | SSIM | LPIPS |" in md and "*pixelSplat*" in md   # LPIPS-VGG column, published LPIPS rows


def test_mean_context_baseline_known_answer(trained):
    """The trivial baseline's PSNR on one episode, from its definition (mean context colour everywhere)."""
    from reconbench.families.splat.data import load_views

    cfg, ctx, _, _ = trained
    test = load_views(ctx.dataset, "test")
    rows = test.scene_views(0)
    ctx_rows, tgt_rows = rows[:2], rows[2:3]
    sc = EV.eval_mean_context(test, [(0, ctx_rows, tgt_rows)])
    img = test.images.astype(np.float64) / 255.0      # stored as 8-bit, as splat.train.image_batch reads them
    colour = img[ctx_rows].reshape(-1, 3).mean(0)
    mse = ((img[tgt_rows[0]] - colour) ** 2).mean()
    assert sc.psnr[0] == pytest.approx(-10 * np.log10(mse), abs=1e-3)
    from reconbench.metrics.images import lpips

    flat = np.broadcast_to(colour, img[tgt_rows[0]].shape)
    assert sc.lpips[0] == pytest.approx(lpips(flat, img[tgt_rows[0]], "vgg"), rel=1e-5) and sc.lpips[0] > 0
    assert (ctx.eval / "targets.parquet").is_file() and (ctx.eval / "figures" / "renders_2views.png").is_file()


def test_episode_views_nearest_axes_and_too_few_views():
    from reconbench.scene import look_at

    def vm(az):
        R, t = look_at(np.array([np.cos(az), np.sin(az), 0.5]), np.zeros(3))
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, t
        return M

    vms = np.stack([vm(a) for a in np.radians([0, 30, 60, 90, 180, 270])])
    ctx, tgt = DT.episode_views(vms, 2, 2, anchor=1)
    assert ctx.tolist() == [1, 0] or ctx.tolist() == [1, 2]
    assert set(tgt.tolist()) <= {0, 2, 3} and 4 not in tgt and 5 not in tgt
    assert DT.episode_views(vms, 5, 2, anchor=0) is None  # 7 > 6 views: the caller logs a skip

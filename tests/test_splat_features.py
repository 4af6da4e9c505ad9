"""Forgetting measures of the splat family: linear CKA known answers, its per-frame bootstrap form, the instance
pair AUC, the real-frame labels, and the departures table read from the config."""

from __future__ import annotations

import doctest
from pathlib import Path

import numpy as np
import pytest

from reconbench import config
from reconbench.families.splat import evaluate as EV
from reconbench.families.splat import probe_real as PR
from reconbench.families.splat.config import SplatConfig
from reconbench.metrics import features
from reconbench.metrics.features import linear_cka

REPO = Path(__file__).resolve().parents[1]
FRAMES = REPO / ".." / "shared" / "data" / "rgbd_osd_tabletop"


def test_cka_doctests_pass():
    assert doctest.testmod(features).failed == 0


def test_cka_known_answers():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(400, 12))
    Q, _ = np.linalg.qr(rng.normal(size=(12, 12)))
    assert linear_cka(X, X) == pytest.approx(1.0)
    assert linear_cka(X, -0.01 * X @ Q + 5.0) == pytest.approx(1.0)        # orthogonal, isotropic scale, shift
    assert linear_cka(X, rng.normal(size=(400, 12))) < 0.06                  # independent: near 0
    assert linear_cka(X, X * np.r_[np.ones(6), 10 * np.ones(6)]) < 0.999    # not invariant to anisotropic scale
    # one shared direction out of 12 independent ones: CKA = 1 / sqrt(12) in expectation-free exact form
    Y = X.copy()
    Y[:, 1:] = rng.normal(size=(400, 11))
    assert 0 < linear_cka(X, Y) < 0.5
    with pytest.raises(ValueError, match="same n"):
        linear_cka(X, X[:10])
    with pytest.raises(ValueError, match="constant"):
        linear_cka(np.ones((5, 3)), X[:5])


def test_cka_resampled_matches_the_direct_form():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(6, 10, 4)), rng.normal(size=(6, 10, 5))
    counts = np.array([[1] * 6, [2, 0, 1, 0, 3, 0]])
    got = PR.cka_resampled(x, y, counts)
    assert got[0] == pytest.approx(linear_cka(x.reshape(-1, 4), y.reshape(-1, 5)))
    idx = np.repeat(np.arange(6), counts[1])
    assert got[1] == pytest.approx(linear_cka(x[idx].reshape(-1, 4), y[idx].reshape(-1, 5)))


def test_pair_auc_known_answers():
    f = np.array([[1.0, 0], [1, 0], [0, 1], [0, 1]])
    assert PR.pair_auc(f, np.array([1, 1, 2, 2])) == 1.0     # same object: parallel; different: orthogonal
    assert PR.pair_auc(f, np.array([1, 2, 1, 2])) == 0.25    # ties count one half (Mann-Whitney)
    assert np.isnan(PR.pair_auc(f, np.array([1, 1, 1, 1])))  # no different-object pair


def test_real_frames_labels():
    fr = PR.read_frames(FRAMES, 64, 8)
    assert fr is not None and len(fr.names) == 45 and fr.images.shape == (45, 64, 64, 3)
    assert set(np.unique(fr.fg)) <= {-1, 0, 1} and 0.05 < (fr.fg == 1).mean() < 0.5
    assert ((fr.inst >= 1) == (fr.fg == 1)).all()             # every object token has an object id (label // 10)
    assert PR.read_frames(REPO / "no_such_folder", 64, 8) is None


def test_departures_read_from_the_config():
    cfg = config.section(SplatConfig, "splat", REPO / "params.yaml", profile="default")
    rows = {r["what"]: r for r in EV.departures(cfg)}
    o = cfg.models["lora"].options
    assert rows["LoRA rank"]["ours"] == str(o.rank) and rows["LoRA rank"]["seed"] == "16"
    assert rows["Gaussian stride (px)"]["ours"] == str(o.gaussian_stride)
    assert rows["image size"]["ours"] == f"{cfg.data.image_size}x{cfg.data.image_size}"
    assert rows["f_sem / f_ins / f_reg sizes"]["ours"] == f"{o.sem_dim} / {o.ins_dim} / {o.reg_dim}"
    assert str(cfg.models["lora"].train.lr) in rows["learning rate"]["ours"]
    assert f"reg {o.w_reg:g}" in rows["loss weights"]["ours"] and "SH degree of the colour" in rows


def test_per_scene_focus_point_doctest_and_fair_default():
    from reconbench.families.splat.nets import per_scene
    from reconbench.families.splat.registry import PerSceneOptions

    assert doctest.testmod(per_scene).failed == 0
    cfg = config.section(SplatConfig, "splat", REPO / "params.yaml", profile="default")
    ps = cfg.models["per_scene_opt"].options
    assert ps.fair and ps.init == "pose" and not ps.labels          # the feed-forward model's inputs only
    assert not PerSceneOptions(init="depth").fair and not PerSceneOptions(labels=True).fair
    assert [PerSceneOptions(max_gaussians=4096).stride_for(v, 64) for v in (2, 4, 8, 16)] == [2, 2, 3, 4]

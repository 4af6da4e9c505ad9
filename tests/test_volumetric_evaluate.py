"""evaluate@volumetric's threshold calibration: the threshold is picked on the validation split and the test
split is only scored at it (the seed's adaptive-threshold future work; README "volumetric").

The model and its predictions are stand-ins with known answers: on validation the occupied voxels get
probability 0.35 and the free ones 0.25 (every threshold in (0.25, 0.35] separates them), on test 0.75 and
0.65 (every threshold in (0.65, 0.75]). A threshold calibrated on validation therefore scores the test
split as "every voxel occupied", whose F1 is the mean over samples of 2 s / (1 + s) for each sample's
target share s; one calibrated on the test predictions would score a perfect 1.0.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from test_volumetric_models import toy_split

from reconbench import config
from reconbench.families.volumetric import evaluate as E
from reconbench.families.volumetric.config import VolumetricConfig

PROB = {"val": (0.35, 0.25), "test": (0.75, 0.65)}     # (occupied, free) probability per split


def _split(name: str, seed: int):
    s = toy_split(n=4, g=8, seed=seed)
    s.sample[:] = [f"{name}_{i}" for i in range(len(s))]
    return s


@pytest.fixture
def scored(tmp_path, monkeypatch):
    import reconbench.families.base as base
    import reconbench.families.volumetric.figures as figures
    import reconbench.families.volumetric.predict as predict_mod

    splits = {"val": _split("val", 1), "test": _split("test", 2)}

    def predict(model, split, batch_size, run, progress=True):
        occ, free = PROB[str(split.sample[0]).split("_")[0]]
        return np.where(split.target > 0, occ, free).astype(np.float32)

    monkeypatch.setattr(E, "load_split", lambda root, name: splits[name])
    monkeypatch.setattr(E, "read_meta", lambda root: {"splits": {"train": 8}, "difficulty": {}})
    monkeypatch.setattr(base, "load_model", lambda folder, run: object())
    monkeypatch.setattr(predict_mod, "predict", predict)
    monkeypatch.setattr(figures, "make_figures", lambda *a, **k: None)
    eff = config.resolve(config.load_raw(config.REPO_ROOT / "params.yaml"), "tiny")["volumetric"]
    eff["models"] = {"m3d_s_wbce": eff["models"]["m3d_s_wbce"]}
    eff["eval"]["real_trees"] = {"enabled": False}
    cfg = config.from_dict(VolumetricConfig, eff, "volumetric")
    ctx = SimpleNamespace(dataset=tmp_path / "ds", models=tmp_path / "models", eval=tmp_path / "eval",
                          scenes=tmp_path / "scenes", seed=0)
    return cfg, splits, E.evaluate_all(cfg, ctx, progress=False)


def test_threshold_is_calibrated_on_validation_not_test(scored):
    cfg, splits, metrics = scored
    r = metrics["runs"]["m3d_s_wbce"]
    sweep = E.sweep_grid(cfg)
    on_val = sweep[(sweep > 0.25) & (sweep <= 0.35)]          # perfect on validation; ties go nearest 0.5
    assert r["threshold_calibrated"] == pytest.approx(on_val.max())
    assert r["f1_val@calibrated"] == pytest.approx(1.0)
    share = (splits["test"].target > 0).reshape(4, -1).mean(1)             # per test sample
    assert r["f1@calibrated"] == pytest.approx(float(np.mean(2 * share / (1 + share))))  # all occupied at ~0.35
    assert r["recall@calibrated"] == pytest.approx(1.0)
    assert r["precision@calibrated"] == pytest.approx(float(share.mean()))
    # the oracle (threshold picked on test) is reported apart, under its own name
    assert r["best_f1_test"] == pytest.approx(1.0) and 0.65 < r["best_threshold_test"] <= 0.75

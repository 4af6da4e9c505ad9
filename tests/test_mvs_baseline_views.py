"""The untrained baseline of the MVS learning curves is scored on the very val samples training validates on
(issue 26: it used the first 8 while training spread its 8 over the split)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))

from family_fixtures import _mvs_run  # noqa: E402
from test_mvs_models import toy_samples  # noqa: E402

import reconbench.families.mvs.evaluate as mvs_eval  # noqa: E402
import reconbench.families.mvs.predict as mvs_predict  # noqa: E402
import reconbench.families.mvs.train as mvs_train  # noqa: E402
from reconbench.families.mvs.data import MVSBatchArrays  # noqa: E402
from reconbench.families.mvs.registry import MODELS  # noqa: E402


def _arrays(n: int) -> MVSBatchArrays:
    d = toy_samples(n, V=3, H=24, W=32, seed=5)
    d["src_views"] = np.tile(np.array([[1, 2]]), (n, 1))
    d["neighbors"] = np.full((n, 2), -1)
    d["disp_scale"] = np.full(n, np.nan)
    d["ref_view"] = np.arange(n)                    # tells the samples apart
    return MVSBatchArrays(**d)


def test_baseline_and_training_validate_on_the_same_views(monkeypatch):
    val = _arrays(12)
    seen = {}

    def recorder(tag):
        def fake_predict(model, arrays, batch_size=2, **kw):
            gt = np.asarray(mvs_predict._arrays(arrays, "depth_gt"))
            seen[tag] = gt.copy()
            return np.ones_like(gt), np.ones_like(gt)
        return fake_predict

    monkeypatch.setattr(mvs_train, "predict", recorder("train"))
    monkeypatch.setattr(mvs_predict, "predict", recorder("baseline"))
    monkeypatch.setattr(mvs_eval, "load_samples", lambda d, split: val)
    data = mvs_train.training_data(_arrays(4), val)
    hooks = mvs_train.hooks("mvsnet", _mvs_run(MODELS["mvsnet"]), torch.nn.Linear(1, 1), data, torch.device("cpu"))
    hooks.validate(None)
    mvs_eval.baseline_val_errors(None, Path("unused"), batch_size=2)
    picks = mvs_eval.val_picks(12)
    assert len(picks) == mvs_train.VAL_SAMPLES and picks[-1] == 11         # spread, not the first 8
    np.testing.assert_array_equal(seen["train"], val.depth_gt[picks])
    np.testing.assert_array_equal(seen["baseline"], seen["train"])

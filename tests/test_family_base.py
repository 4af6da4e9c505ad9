"""families.base: fingerprints decide what retrains; load_model rebuilds a run from its folder alone."""

import dataclasses
import importlib
import json
import logging
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from reconbench.config import from_dict
from reconbench.families import base
from reconbench.families.volumetric import train as vt
from reconbench.families.volumetric.registry import ModelRunConfig
from test_volumetric_models import SMALL_M3D, toy_split



def _run(loss="bce", **options):
    return from_dict(ModelRunConfig, {"model": "m3d_s", "loss": loss, "options": {**SMALL_M3D, **options},
                                      "train": {"steps": 2, "batch_size": 2, "checkpoint_every": 1}}, "t")


@pytest.fixture(scope="module")
def split():
    return toy_split(6)


def _train_all(cfg, tmp_path, split):
    training = dataclasses.replace(vt.TRAINING, load_data=lambda c, x: vt.training_data(split, None))
    return base.train_all(training, cfg, SimpleNamespace(models=tmp_path), progress=False)


def test_only_the_changed_run_retrains(tmp_path, split, caplog):
    cfg = SimpleNamespace(models={"a": _run(), "b": _run("f1")})
    first = _train_all(cfg, tmp_path, split)
    assert {n: s["resumed_from"] for n, s in first.items()} == {"a": 0, "b": 0}
    # change nothing: nothing retrains
    again = _train_all(cfg, tmp_path, split)
    assert {n: s["resumed_from"] for n, s in again.items()} == {"a": 2, "b": 2}
    # change one run's option: only that run starts over, and the log names the option
    cfg.models["b"] = _run("f1", batch_norm=False)
    with caplog.at_level(logging.INFO, logger="reconbench.families"):
        third = _train_all(cfg, tmp_path, split)
    assert {n: s["resumed_from"] for n, s in third.items()} == {"a": 2, "b": 0}
    assert "config.options.batch_norm" in caplog.text and "b: training starts over" in caplog.text


def test_an_edit_of_the_loss_module_retrains_the_runs_using_it(tmp_path, split, monkeypatch, caplog):
    cfg = SimpleNamespace(models={"a": _run()})
    _train_all(cfg, tmp_path, split)
    real = base._source_hash

    def edited(names):
        return {m: ("edited" if m.endswith("volumetric.losses") else h) for m, h in real(names).items()}

    monkeypatch.setattr(base, "_source_hash", edited)
    with caplog.at_level(logging.INFO, logger="reconbench.families"):
        out = _train_all(cfg, tmp_path, split)
    assert out["a"]["resumed_from"] == 0
    assert "source of reconbench.families.volumetric.losses" in caplog.text


def test_a_rebuilt_dataset_retrains(tmp_path, split):
    cfg = SimpleNamespace(models={"a": _run()})
    _train_all(cfg, tmp_path, split)
    other = toy_split(6, seed=5)
    assert _train_all(cfg, tmp_path, other)["a"]["resumed_from"] == 0


def test_source_hash_follows_the_file_bytes(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "reconbench_probe.py").write_text("X = 1\n")
    mod = importlib.import_module("reconbench_probe")
    h1 = base._source_hash({"reconbench_probe"})
    (tmp_path / "reconbench_probe.py").write_text("X = 2\n")
    h2 = base._source_hash({"reconbench_probe"})
    assert h1["reconbench_probe"] != h2["reconbench_probe"]
    sys.modules.pop(mod.__name__, None)


def test_load_model_needs_only_the_folder_and_refuses_unfinished_runs(tmp_path, split):
    run = _run()
    vt.train_run("r", run, split, None, tmp_path / "r", progress=False)
    net = base.load_model(tmp_path / "r")        # no params: run.json says what to build
    saved = torch.load(tmp_path / "r" / "model.pt", weights_only=True)
    assert all(torch.equal(v, saved[k]) for k, v in net.state_dict().items())
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert meta["model"] == "m3d_s" and meta["options"]["widths"] == SMALL_M3D["widths"]
    (tmp_path / "r" / "model.pt").unlink()
    with pytest.raises(FileNotFoundError, match="did not finish"):
        base.load_model(tmp_path / "r")


def test_runs_a_study_compares_must_have_equal_budgets():
    from reconbench.config import ConfigError
    from reconbench.families.volumetric.config import VolumetricConfig

    params = {"models": {"a": {"model": "m3d_s", "train": {"steps": 5}},
                         "b": {"model": "m3d_ns", "train": {"steps": 6}},
                         "c": {"model": "m2d_points", "loss": "chamfer", "train": {"steps": 9}}},
              "eval": {"real_trees": {"enabled": False}}}
    with pytest.raises(ConfigError, match=r"unequal budgets \(a: 5 steps x batch 8, b: 6 steps"):
        from_dict(VolumetricConfig, params, "volumetric")
    params["models"]["b"]["train"]["steps"] = 5          # the point decoder is compared only with its kind
    assert from_dict(VolumetricConfig, params, "volumetric").models["c"].train.steps == 9


def test_families_is_the_one_family_list():
    """params `families` and dvc.yaml `vars.family_code` name exactly the families of FAMILIES."""
    import yaml

    from reconbench.families import FAMILIES

    repo = Path(__file__).resolve().parents[1]
    params = yaml.safe_load((repo / "params.yaml").read_text())
    family_code = {k: v for entry in yaml.safe_load((repo / "dvc.yaml").read_text())["vars"]
                   if isinstance(entry, dict) for k, v in entry.items()}["family_code"]
    assert set(params["families"]) == set(FAMILIES), "params.yaml `families` differs from families.FAMILIES"
    assert len(params["families"]) == len(FAMILIES), "params.yaml `families` names a family twice"
    assert set(family_code) == set(FAMILIES), "dvc.yaml vars.family_code differs from families.FAMILIES"


@pytest.mark.parametrize("family", sorted(__import__("reconbench.families", fromlist=["FAMILIES"]).FAMILIES))
def test_every_family_has_every_role_file(family):
    """`base.ROLES`: each role in the same file of every family, defining what the contract names."""
    from reconbench.families import FAMILIES, family_module

    for role, names in base.ROLES.items():
        module = family_module(family, role)
        missing = [n for n in names if not hasattr(module, n)]
        assert not missing, f"{family}/{role}.py does not define {missing}"
    assert isinstance(getattr(family_module(family, "config"), FAMILIES[family].config_class), type)
    assert isinstance(family_module(family, "train").TRAINING, base.FamilyTraining)


@pytest.mark.parametrize("family", sorted(__import__("reconbench.families", fromlist=["FAMILIES"]).FAMILIES))
def test_every_family_predict_has_the_shared_signature(family):
    """`base.Predict`: predict(model, inputs, ..., batch_size=, progress=) in every family."""
    import inspect

    params = inspect.signature(base.family_predict(family)).parameters
    names = list(params)
    assert names[:2] in (["model", "inputs"], ["model", "arrays"], ["model", "split"]), names
    assert all(params[n].kind in (params[n].POSITIONAL_ONLY, params[n].POSITIONAL_OR_KEYWORD) for n in names[:2])
    for kw in ("batch_size", "progress"):
        assert kw in params and params[kw].kind in (params[kw].KEYWORD_ONLY, params[kw].POSITIONAL_OR_KEYWORD)
        assert params[kw].default is not inspect.Parameter.empty, f"{family}: {kw} needs a default"
    extra = [n for n in names[2:] if n not in ("batch_size", "progress") and params[n].default is inspect.Parameter.empty]
    assert not extra, f"{family}: predict's extra arguments need defaults: {extra}"


def test_predict_batches_covers_every_index_once_in_eval_mode():
    net = torch.nn.Linear(2, 1).train()
    seen = base.predict_batches(net, 7, lambda idx: (idx.tolist(), net.training, torch.is_grad_enabled()),
                                batch_size=3)
    assert [s[0] for s in seen] == [[0, 1, 2], [3, 4, 5], [6]]
    assert not any(s[1] or s[2] for s in seen)
    assert base.predict_batches(net, 0, lambda idx: idx, batch_size=3) == []
    with pytest.raises(ValueError, match="batch_size"):
        base.predict_batches(net, 3, lambda idx: idx, batch_size=0)

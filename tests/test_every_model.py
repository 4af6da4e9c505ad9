"""One harness over every registered model of every family (issue 8, item 11).

Parametrised over `reconbench.families.FAMILIES` x each family's `registry.MODELS`, so a new family or
model is collected without editing this file. For each learned model: a tiny run (tests/family_fixtures.py)
is trained on one tiny batch through the family's real hooks (`train.TRAINING.hooks`) and the real loop
(`families.base.train_run`); its loss must fall below the fixture's stated ratio of its first value; then
`load_model(run_dir)` must rebuild weights and predictions equal to the trained in-memory model's and
different from a fresh (seeded) initialisation, in this process and in a fresh Python process that gets
only the run folder and the data. Non-learned models: built, and their predictions are finite.

Adding a family (mono_depth, splat): register it in `reconbench.families.FAMILIES` and add ONE
`FamilyFixture` to `FIXTURES` in tests/family_fixtures.py (tiny `data()`, `run(spec)`, `predict` and
`loss_ratio(spec)`; see that module's docstring). Until then its models fail here with a message saying so.
A fixture may also list option variants of a model (`variants(spec)`: name -> option overrides), each
trained, reloaded and compared like a model of its own (e.g. the paper-faithful R-MVSNet).
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import subprocess
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from family_fixtures import FIXTURES, FamilyFixture
from reconbench.families import FAMILIES, base, family_module


TESTS = Path(__file__).resolve().parent


def registered() -> list:
    """(family, model, variant) for every registered model, once as the fixture's tiny run (variant "")
    and once per option variant the family's fixture lists for it (`FamilyFixture.variants`)."""
    out = []
    for fam in FAMILIES:
        for name, spec in family_module(fam, "registry").MODELS.items():
            out.append(pytest.param(fam, name, "", id=f"{fam}-{name}"))
            variants = FIXTURES[fam].variants(spec) if fam in FIXTURES else {}
            out += [pytest.param(fam, name, v, id=f"{fam}-{name}@{v}") for v in variants]
    return out


def run_of(family: str, name: str, variant: str) -> base.RunConfig:
    """The fixture's tiny run of a model, with a variant's option overrides (re-parsed and validated)."""
    fx, spec = fixture_of(family), family_module(family, "registry").MODELS[name]
    run = fx.run(spec)
    if not variant:
        return run
    return dataclasses.replace(run, options={**dataclasses.asdict(run.options), **fx.variants(spec)[variant]})


def fixture_of(family: str) -> FamilyFixture:
    if family not in FIXTURES:
        pytest.fail(f"family {family!r} has no tiny fixture: add a FamilyFixture for it to FIXTURES in "
                    f"tests/family_fixtures.py")
    return FIXTURES[family]


@cache
def tiny_data(family: str) -> base.TrainData:
    return fixture_of(family).data()


@dataclass
class Trained:
    run: base.RunConfig
    run_dir: Path
    summary: dict
    model: Any                 # the in-memory model the loop trained (captured from the hooks call)
    prediction: np.ndarray     # its prediction on the tiny data, right after training


_TRAINED: dict[tuple[Path, str, str, str], Trained] = {}


@pytest.fixture(scope="module")
def runs_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("every_model")


def trained(family: str, name: str, root: Path, variant: str = "") -> Trained:
    """Train the tiny run of one model (variant) once per test session (the reload tests reuse it)."""
    key = (root, family, name, variant)
    if key not in _TRAINED:
        fx = fixture_of(family)
        run, data = run_of(family, name, variant), tiny_data(family)
        training = family_module(family, "train").TRAINING
        seen: dict[str, Any] = {}

        def hooks(run_name, run_cfg, model, train_data, device):
            seen["model"] = model
            return training.hooks(run_name, run_cfg, model, train_data, device)

        run_dir = root / family / (f"{name}@{variant}" if variant else name)
        summary = base.train_run(dataclasses.replace(training, hooks=hooks), name, run, data, run_dir,
                                 progress=False)
        _TRAINED[key] = Trained(run, run_dir, summary, seen["model"], fx.predict(seen["model"], run, data))
    return _TRAINED[key]


def assert_differs(a: np.ndarray, b: np.ndarray, what: str) -> None:
    assert a.shape == b.shape, (what, a.shape, b.shape)
    assert float(np.nanmax(np.abs(a - b))) > 1e-4, f"{what}: predictions equal those of a fresh initialisation"


@pytest.mark.parametrize("family,name,variant", registered())
def test_model_learns_saves_and_reloads(family, name, variant, runs_root):
    spec = family_module(family, "registry").MODELS[name]
    fx, data = fixture_of(family), tiny_data(family)
    if not spec.learned:
        run = run_of(family, name, variant)
        out = fx.predict(base.build_model(run, data.dims), run, data)
        assert out.size > 0 and np.isfinite(out).all(), f"{family}/{name}: non-finite predictions"
        return

    t = trained(family, name, runs_root, variant)
    losses = [h["loss"] for h in t.summary["history"]]
    assert len(losses) == t.run.train.steps and t.summary["steps"] == t.run.train.steps
    ratio = fx.loss_ratio(spec)
    final = float(np.mean(losses[-3:]))
    assert np.isfinite(losses).all() and final < ratio * losses[0], (
        f"{family}/{name}: loss {losses[0]:.4g} -> {final:.4g} (mean of the last 3 steps) in {len(losses)} steps, "
        f"needs < {ratio} x the first")

    loaded = base.load_model(t.run_dir)           # run.json + model.pt alone, no params
    trained_state = t.model.state_dict()
    assert loaded.state_dict().keys() == trained_state.keys()
    assert all(torch.equal(v, trained_state[k].cpu()) for k, v in loaded.state_dict().items())
    np.testing.assert_allclose(fx.predict(loaded, loaded.run_config, data), t.prediction, rtol=1e-5, atol=1e-6)
    fresh = base.build_model(t.run, data.dims)
    assert_differs(fx.predict(fresh, t.run, data), t.prediction, f"{family}/{name}")


RELOAD = """
import json, pickle, sys
import numpy as np, torch
torch.set_num_threads(1)
sys.path.insert(0, sys.argv[1])
from family_fixtures import FIXTURES
from reconbench.families.base import load_model
for job in json.load(open(sys.argv[2])):
    model = load_model(job["run_dir"])
    with open(job["data"], "rb") as f:
        data = pickle.load(f)
    np.save(job["out"], FIXTURES[job["family"]].predict(model, model.run_config, data))
"""


def test_every_run_reloads_in_a_fresh_process(runs_root):
    """A fresh interpreter given only each run's folder (and the tiny data) predicts what the trained
    in-memory model predicted: nothing load_model needs lives in the training process."""
    jobs, expected = [], {}
    for p in registered():
        family, name, variant = p.values
        if not family_module(family, "registry").MODELS[name].learned:
            continue
        t = trained(family, name, runs_root, variant)
        data_file = runs_root / f"{family}.data.pkl"
        if not data_file.exists():
            data_file.write_bytes(pickle.dumps(tiny_data(family)))
        label = f"{family}-{name}" + (f"@{variant}" if variant else "")
        out = runs_root / f"{label}.reloaded.npy"
        jobs.append({"family": family, "run_dir": str(t.run_dir), "data": str(data_file), "out": str(out)})
        expected[out] = (label, t.prediction)
    assert jobs, "no learned model is registered"
    (runs_root / "jobs.json").write_text(json.dumps(jobs))
    proc = subprocess.run([sys.executable, "-c", RELOAD, str(TESTS), str(runs_root / "jobs.json")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for out, (what, want) in expected.items():
        np.testing.assert_allclose(np.load(out), want, rtol=1e-5, atol=1e-6, err_msg=what)


def test_every_family_has_a_fixture():
    assert set(FIXTURES) == set(FAMILIES), (
        f"tests/family_fixtures.py FIXTURES has {sorted(FIXTURES)}, reconbench.families.FAMILIES has "
        f"{sorted(FAMILIES)}: register one tiny fixture per family")

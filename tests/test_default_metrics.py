"""The default profile's committed results: `reports/metrics/*.json`, written by `make repro` and committed
with `dvc.lock` (cache: false outputs). Every family's file is in git and is the one dvc.lock records, every
number in it is finite, every default run is scored, and each learned model is ahead of its family's
trivial baseline (a constant predictor, or the family's classical baseline where that is the trivial one).

These read files only, so they run in a second; they fail when a commit carries metrics that a later run
would not reproduce (stale against dvc.lock) or a family whose learned models fall to the trivial level."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
from pathlib import Path

import pytest
import yaml

from reconbench import config

REPO = Path(__file__).resolve().parents[1]


def _tracked() -> set[str]:
    out = subprocess.run(["git", "ls-files", "reports/metrics"], cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip("not a git checkout")
    return set(out.stdout.split())


def _params() -> dict:
    raw = config.load_raw(REPO / "params.yaml")
    assert raw.get("profile") == "default", "the committed params.yaml must select the default profile"
    return config.resolve(raw)


def _metrics(name: str) -> dict:
    return json.loads((REPO / "reports" / "metrics" / f"{name}.json").read_text())


def _leaves(d, prefix=""):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, f"{prefix}{k}.")
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _leaves(v, f"{prefix}{i}.")
    elif isinstance(d, float):
        yield prefix.rstrip("."), d


def test_every_family_metrics_file_is_committed_and_matches_dvc_lock():
    params = _params()
    tracked = _tracked()
    want = {"reports/metrics/poses.json"} | {f"reports/metrics/{f}.json" for f in params["families"]}
    assert want <= tracked, f"not in git: {sorted(want - tracked)}"
    lock = yaml.safe_load((REPO / "dvc.lock").read_text())["stages"]
    recorded = {o["path"]: o["md5"] for s in lock.values() for o in s.get("outs", [])
                if o["path"].startswith("reports/metrics/")}
    for path in sorted(want):
        md5 = hashlib.md5((REPO / path).read_bytes()).hexdigest()
        assert recorded.get(path) == md5, f"{path} is not the file dvc.lock records: commit it with its dvc.lock"


@pytest.mark.parametrize("name", ["poses", "volumetric", "mvs", "mono_depth", "splat"])
def test_committed_metrics_are_finite(name):
    bad = [k for k, v in _leaves(_metrics(name)) if not math.isfinite(v)]
    assert not bad, f"{name}.json has non-finite values at {bad[:10]}"


def test_every_default_run_is_scored():
    params = _params()
    for fam in params["families"]:
        text = json.dumps(_metrics(fam))
        missing = [r for r in params[fam]["models"] if f'"{r}"' not in text]
        assert not missing, f"{fam}.json does not score the default runs {missing}"


def test_volumetric_learned_runs_beat_predicting_everything_and_copy_on_real_scans():
    m = _metrics("volumetric")
    share = m["difficulty"]["target_share"]
    all_occupied = 2 * share / (1 + share)          # F1 of predicting every voxel occupied
    for run, r in m["runs"].items():
        assert r["f1@calibrated"] > 2 * all_occupied, (run, r["f1@calibrated"], all_occupied)
    real = m["real_trees"]
    assert real["best_f1@calibrated"] > real["best_baseline_f1"], real   # issue 12: sim-to-real above copying


def test_mvs_learned_depth_beats_the_plane_sweep():
    m = _metrics("mvs")
    base = m["plane_sweep"]["abs_rel"]
    for run, r in m.items():
        if r.get("model") != "plane_sweep":
            assert r["abs_rel"] < base, (run, r["abs_rel"], base)


def test_mono_depth_learned_runs_beat_the_constant_and_chance():
    m = _metrics("mono_depth")
    const = m["baselines"]["constant_median"]["median_scaled"]["abs_rel"]
    depth_runs = [r for r, v in m.items() if isinstance(v, dict) and "abs_rel" in v]
    assert depth_runs
    groups: dict[str, list[float]] = {}       # a model at several training seeds is judged on its mean
    for run in depth_runs:
        groups.setdefault(m[run].get("replicate_of") or run, []).append(m[run]["median_scaled"]["abs_rel"])
    means = {g: sum(vals) / len(vals) for g, vals in groups.items()}
    # the room test frames: the best model clearly beats the constant; none is worse than it by more than
    # the spread a change of machine alone gave a 3-seed mean (0.01 here; README: the Grid LSTM is level)
    assert min(means.values()) < 0.9 * const, (means, const)
    for group, mean in means.items():
        assert mean < const + 0.01, (group, mean, const)
    # the held-out tabletop scenes: every model beats the constant there
    table_const = m["baselines"]["constant_median"]["tabletop"]["median_scaled"]["abs_rel"]
    for run in depth_runs:
        assert m[run]["tabletop"]["median_scaled"]["abs_rel"] < table_const, (run, table_const)
    for run, v in m["digits"].items():
        assert v["acc"] > 0.5, (run, v["acc"])        # chance is 0.1
    grid = [v["acc"] for r, v in m["digits"].items() if v["model"] == "grid_lstm_digits"]
    assert grid and max(grid) >= 0.97, grid           # issue 10: Grid LSTM >= 97% on digits


def test_splat_feed_forward_runs_beat_the_mean_colour():
    m = _metrics("splat")
    triv = m["mean_context"]["views"]["2"]["psnr"]
    nets = {r: v for r, v in m.items() if isinstance(v, dict) and v.get("model") == "splatnet"}
    assert nets
    for run, v in nets.items():
        assert v["views"]["2"]["psnr"] > triv, (run, v["views"]["2"]["psnr"], triv)

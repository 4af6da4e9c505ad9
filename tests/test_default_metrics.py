"""The default profile's committed results: `reports/metrics/*.json`, written by `make repro` and committed
with `dvc.lock` (cache: false outputs). Every family's file is in git and is the one dvc.lock records, every
number in it is finite, every default run is scored, and each learned model is ahead of its family's
trivial baselines: volumetric completion against copying the input, MVS against the plane sweep, mono_depth
against the constant and the layout prior, splat against the mean colour. A run known not to beat its
baseline is listed by name with the reason (VOLUMETRIC_BELOW_COPY, MONO_DEPTH_NOT_AHEAD), not hidden by a
tolerance. The gates are the README's claims, not today's decimals.

These read files only, so they run in a second; they fail when a commit carries metrics that are not the
outputs dvc.lock records, or a family whose learned models fall to the trivial level. That the committed
metrics belong to the committed code (dvc.lock's dependencies equal the tree) is tests/test_lock_matches_code.py."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
from pathlib import Path

import numpy as np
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


# Runs known to stay below their family's trivial baseline, each by name with the reason. A run listed here
# that later beats the baseline fails its test too, so the list cannot go stale.
VOLUMETRIC_BELOW_COPY = {
    "m3d_s_bce": "the seed's BCE study row: plain BCE on ~1% occupied voxels learns to predict almost nothing "
                 "occupied (the seed's own finding that motivated WBCE); kept to reproduce Table 5.2",
}
MONO_DEPTH_NOT_AHEAD = {
    # (model, test set, baseline): reason
    ("grid_lstm_depth", "rooms", "constant_median"):
        "does not learn the rooms at this budget (README, mono_depth: level with the constant, 0.347 / 0.355 "
        "against 0.352 on two machines; validation AbsRel flat from step 500; 11 single changes tried)",
    ("grid_lstm_depth", "rooms", "layout_prior"):
        "as above; the layout prior (0.322) beats it everywhere (README)",
    ("grid_lstm_depth", "tabletop", "layout_prior"):
        "learns the tabletops (it beats the constant there) but not past the layout prior (README)",
}


def test_volumetric_partial_input_runs_beat_copying_their_input():
    """Every run that reads the partial grid (M3D) completes it: its F1 at the validation-calibrated
    threshold is above copying that input (`baselines.copy`, or `baselines_scan.copy` for the scan input),
    except the named BCE study run."""
    m = _metrics("volumetric")
    copy = {"render": m["baselines"]["copy"]["f1@calibrated"], "scan": m["baselines_scan"]["copy"]["f1@calibrated"]}
    from reconbench.families.volumetric.registry import MODELS

    partial = {run: r for run, r in m["runs"].items() if MODELS[r["model"]].input_kind == "partial"}
    assert len(partial) >= 5, sorted(m["runs"])
    assert set(VOLUMETRIC_BELOW_COPY) <= set(partial), "a named exception is not a partial-input run any more"
    for run, r in partial.items():
        base = copy[r["input"]]
        if run in VOLUMETRIC_BELOW_COPY:
            assert r["f1@calibrated"] <= base, (f"{run} now beats copying its input ({r['f1@calibrated']:.3f} > "
                                                f"{base:.3f}): remove it from VOLUMETRIC_BELOW_COPY")
        else:
            assert r["f1@calibrated"] > base, (run, r["f1@calibrated"], f"copy {base:.3f}")


def test_volumetric_every_run_beats_predicting_everything_and_the_best_beats_copy_on_real_scans():
    m = _metrics("volumetric")
    share = m["difficulty"]["target_share"]
    all_occupied = 2 * share / (1 + share)          # F1 of predicting every voxel occupied
    for run, r in m["runs"].items():
        assert r["f1@calibrated"] > all_occupied, (run, r["f1@calibrated"], all_occupied)
    real = m["real_trees"]
    assert real["best_f1@calibrated"] > real["best_baseline_f1"], real   # issue 12: sim-to-real above copying


MVS_NOT_AHEAD_OVERALL = {
    # run: reason its fused cloud's overall error is not below the plane sweep's in the default profile
    "rmvsnet": "450 steps in the family's share of the 45-minute profile; at 1000 steps it was 6.16 mm against "
               "the plane sweep's 6.47 (docs/results/mvs.md)",
    "rmvsnet_paper": "450 steps, as rmvsnet; 6.03 mm at 1000 steps",
    "casmvsnet": "250 steps (0.8 s each on one thread); 5.52 mm at 500 steps",
}


def test_mvs_learned_runs_beat_the_plane_sweep_in_point_error_and_depth():
    """README (mvs): learned MVS beats the classical plane sweep. Every learned run's depth maps (AbsRel) must
    beat it; the fused cloud's overall error (mean of accuracy and completeness, metres) too, except the runs
    named in MVS_NOT_AHEAD_OVERALL with the reason (the default profile's budget); MVSNet is never excepted."""
    m = _metrics("mvs")
    base = m["plane_sweep"]
    learned = {run: r for run, r in m.items() if isinstance(r, dict) and r.get("model") not in (None, "plane_sweep")}
    assert len(learned) >= 3, sorted(m)
    assert "mvsnet" in learned and "mvsnet" not in MVS_NOT_AHEAD_OVERALL
    assert set(MVS_NOT_AHEAD_OVERALL) <= set(learned)
    for run, r in learned.items():
        assert r["abs_rel"] < base["abs_rel"], (run, "abs_rel", r["abs_rel"], base["abs_rel"])
        if run in MVS_NOT_AHEAD_OVERALL:
            assert r["overall"] >= base["overall"], (f"{run} now beats the plane sweep ({r['overall']:.5f} < "
                                                     f"{base['overall']:.5f}): remove it from MVS_NOT_AHEAD_OVERALL")
            continue
        assert r["overall"] < base["overall"], (run, "overall", r["overall"], base["overall"])


def test_mono_depth_models_beat_the_constant_and_the_layout_prior():
    """Each depth model (the mean of its seeds: the report's verdicts use it) against both image-blind
    baselines on the room test frames and the held-out tabletop scenes, median-scaled AbsRel; every
    exception is named in MONO_DEPTH_NOT_AHEAD with its reason. The real frames (2) are anecdotes
    (README) and not gated."""
    m = _metrics("mono_depth")
    b = m["baselines"]
    baseline = {(test_set, name): (b[name] if test_set == "rooms" else b[name]["tabletop"])["median_scaled"]["abs_rel"]
                for test_set in ("rooms", "tabletop") for name in ("constant_median", "layout_prior")}
    groups: dict[str, list[dict]] = {}
    for run, v in m.items():
        if isinstance(v, dict) and "abs_rel" in v:
            groups.setdefault(v.get("replicate_of") or v["model"], []).append(v)
    assert {"eigen", "grid_lstm_depth"} <= set(groups), sorted(groups)
    assert {k[0] for k in MONO_DEPTH_NOT_AHEAD} <= set(groups)
    for model, runs in groups.items():
        score = {"rooms": np.mean([r["median_scaled"]["abs_rel"] for r in runs]),
                 "tabletop": np.mean([r["tabletop"]["median_scaled"]["abs_rel"] for r in runs])}
        for (test_set, name), base in baseline.items():
            key = (model, test_set, name)
            if key in MONO_DEPTH_NOT_AHEAD:
                # stale once the model beats the stronger baseline (the layout prior); against the
                # constant it is level, so either side of it is the known finding
                if name == "layout_prior":
                    assert score[test_set] >= base, (f"{model} now beats the layout prior on {test_set} "
                                                     f"({score[test_set]:.3f} < {base:.3f}): remove {key}")
                continue
            assert score[test_set] < base, (model, test_set, name, round(float(score[test_set]), 4), round(base, 4))


def test_digit_classifiers_are_far_above_chance():
    m = _metrics("mono_depth")
    for run, v in m["digits"].items():
        assert v["acc"] > 0.9, (run, v["acc"])        # chance is 0.1; every run is 0.97-0.99 (README)
    grid = [v["acc"] for r, v in m["digits"].items() if v["model"] == "grid_lstm_digits"]
    assert grid and max(grid) >= 0.97, grid           # issue 10: Grid LSTM >= 97% on digits


def test_splat_feed_forward_runs_beat_the_mean_colour():
    m = _metrics("splat")
    triv = m["mean_context"]["views"]["2"]["psnr"]
    nets = {r: v for r, v in m.items() if isinstance(v, dict) and v.get("model") == "splatnet"}
    assert nets
    for run, v in nets.items():
        assert v["views"]["2"]["psnr"] > triv, (run, v["views"]["2"]["psnr"], triv)

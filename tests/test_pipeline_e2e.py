"""End-to-end: `dvc repro` on the tiny profile in a temporary copy of the repo, then again as a no-op;
MLflow runs and tags; a failing stage leaves earlier outputs intact."""

import hashlib
import json
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import TINY_CAPTURES, copy_repo, repo_env, shrink_captures
from reconbench.config import load_raw, write_raw

pytestmark = pytest.mark.slow


def dvc(root: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = dict(repo_env(root), RECONBENCH_IMPORT_LOG=str(root / "imports.jsonl"))   # see reconbench.depcheck
    proc = subprocess.run(["dvc", *args], cwd=root, env=env, capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(f"dvc {' '.join(args)} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")
    return proc


@pytest.fixture(scope="module")
def repro(tmp_path_factory):
    root = copy_repo(tmp_path_factory.mktemp("e2e"))
    shrink_captures(root, (*TINY_CAPTURES, "fountain_p11"))   # fountain_p11: a capture that is not ingested
    subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qam", "captures"], cwd=root,
                   check=True)
    t0 = time.perf_counter()
    proc = dvc(root, "repro")
    print(f"tiny dvc repro: {time.perf_counter() - t0:.1f} s")
    return root, proc


def tree_digest(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(folder)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_repro_writes_report_and_metrics(repro):
    root, _ = repro
    html = (root / "reports" / "index.html").read_text()
    assert "<table>" in html and "data:image/png;base64," in html and "http" not in html.split("<body>")[0]
    poses = json.loads((root / "reports" / "metrics" / "poses.json").read_text())
    assert poses["scenes"], poses
    # the tiny ring (24 rendered views, 15 degrees apart) registers completely with the tiny SIFT settings
    ring = poses["scenes"]["ring"]
    assert ring["status"] == "ok" and ring["registered_ratio"] == 1.0 and ring["num_registered"] == 24, ring
    # a capture named in dvc.yaml that this profile does not ingest: its stage ran and says so
    m = json.loads((root / "data" / "reconstructions" / "fountain_p11" / "manifest.json").read_text())
    assert m["scenes"] == {} and "not ingested" in m["missing"][0]["reason"], m


def test_point_cloud_trees_get_the_volumetric_completion_in_their_own_frame(repro):
    """reconstruct@trees_real completes each real laser scan with the volumetric run evaluate@volumetric
    found best on real scans; `to_scan` maps the family's grid onto the scan: the scan, mapped back, lies in
    the grid's cube (the family's normalisation puts the whole tree inside it)."""
    from reconbench.families.volumetric.evaluate import read_scan

    root, _ = repro
    manifest = root / "data" / "reconstructions" / "trees_real" / "manifest.json"
    assert manifest.is_file(), manifest
    m = json.loads(manifest.read_text())
    if m.get("missing"):
        pytest.skip(f"trees_real is not ingested here: {m['missing']}")
    best = json.loads((root / "reports" / "metrics" / "volumetric.json").read_text())["real_trees"]["best_run"]
    assert m["scenes"], m
    for name, s in m["scenes"].items():
        assert s["volumetric_completion"]["run"] == best, s
        v = np.load(root / "data" / "reconstructions" / "trees_real" / s["folder"] / "completion" / "voxels.npz")
        G = v["occupied"].shape[0]
        to_family = np.linalg.inv(v["to_scan"])
        pts = read_scan(root / "data" / "scenes" / name)
        inside = (pts @ to_family[:3, :3].T + to_family[:3, 3] - v["origin"]) / (v["pitch"] * G)
        assert inside.min() > -1e-6 and inside.max() < 1 + 1e-6, (name, inside.min(0), inside.max(0))


def _numeric_leaves(d, prefix=""):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _numeric_leaves(v, f"{prefix}{k}.")
    elif isinstance(d, (int, float)) and not isinstance(d, bool):
        yield prefix.rstrip("."), d


def test_every_family_metrics_file_is_complete_and_finite(repro):
    """Each registered family in params writes its metrics; every number in them is finite, and every
    configured run is scored (NaN metrics or a silently skipped model fail here)."""
    import math

    from reconbench import config

    root, _ = repro
    params = config.resolve(config.load_raw(root / "params.yaml"))
    for fam in params["families"]:
        m = json.loads((root / "reports" / "metrics" / f"{fam}.json").read_text())
        bad = [k for k, v in _numeric_leaves(m) if not math.isfinite(v)]
        assert not bad, f"{fam}.json has non-finite values at {bad[:10]}"
        runs = params[fam]["models"].keys()
        text = json.dumps(m)
        missing = [r for r in runs if f'"{r}"' not in text]
        assert not missing, f"{fam}.json does not score the runs {missing}"


def test_every_stage_imports_only_declared_deps(repro):
    """What each stage of the real run imported (lazy imports included) lies under its dvc.yaml deps."""
    from reconbench.depcheck import expand_stages, undeclared

    root, _ = repro
    stages = expand_stages(yaml.safe_load((root / "dvc.yaml").read_text()))
    seen = [json.loads(line) for line in (root / "imports.jsonl").read_text().splitlines()]
    assert {r["stage"] for r in seen} >= set(stages), "some stage did not record its imports"
    for rec in seen:
        missing = undeclared(rec["files"], stages[rec["stage"]]["deps"], root)
        assert not missing, f"stage {rec['stage']} imports files not in its dvc.yaml deps: {missing}"


def test_second_repro_is_a_noop(repro):
    root, _ = repro
    t0 = time.perf_counter()
    proc = dvc(root, "repro")
    dt = time.perf_counter() - t0
    print(f"no-op dvc repro: {dt:.2f} s")
    assert "Running stage" not in proc.stdout + proc.stderr
    assert "up to date" in (proc.stdout + proc.stderr).lower() or "didn't change" in proc.stdout


def test_a_profile_edit_re_runs_only_the_stages_of_that_section_in_the_active_profile(repro):
    """DVC follows the active profile through `profiles/${profile}.yaml`: an edit of an inactive profile
    re-runs nothing; an edit of the active one's `mvs` section, the mvs stages (the report follows once
    their metrics change: it reads no family's params)."""
    root, _ = repro
    files = [root / "params.yaml", *(root / "profiles").glob("*.yaml")]
    saved = {p: p.read_text() for p in files}
    try:
        raw = load_raw(root / "params.yaml")
        raw["profiles"]["large"]["mvs"].setdefault("eval", {})["batch_size"] = 3
        write_raw(raw, root / "params.yaml")
        out = dvc(root, "status").stdout
        assert "up to date" in out.lower(), out
        raw["profiles"]["tiny"]["mvs"].setdefault("eval", {})["batch_size"] = 3
        write_raw(raw, root / "params.yaml")
        out = dvc(root, "status").stdout
        stale = {line.rstrip(":") for line in out.splitlines() if line and not line[0].isspace()}
        assert stale == {"dataset@mvs", "train@mvs", "evaluate@mvs"}, out
    finally:
        for p, text in saved.items():
            p.write_text(text)
    assert "up to date" in dvc(root, "status").stdout.lower()


def test_an_evaluate_edit_leaves_the_report_up_to_date_until_the_metrics_change(repro):
    """The report depends on the family's metrics and report module, not its evaluation code."""
    root, _ = repro
    path = root / "lib" / "reconbench" / "families" / "mvs" / "evaluate.py"
    saved = path.read_text()
    try:
        path.write_text(saved + "\n# an edit\n")
        out = dvc(root, "status").stdout
        stale = {line.rstrip(":") for line in out.splitlines() if line and not line[0].isspace()}
        assert "evaluate@mvs" in stale and "report" not in stale, out
    finally:
        path.write_text(saved)
    assert "up to date" in dvc(root, "status").stdout.lower()


def test_mlflow_runs_grouped_and_tagged(repro):
    import mlflow

    root, _ = repro
    mlflow.set_tracking_uri(f"sqlite:///{root / 'mlflow.db'}")
    runs = mlflow.search_runs(experiment_names=["reconbench"])
    stages = set(runs["tags.stage"])
    assert {"ingest", "poses", "report"} <= stages
    assert runs["tags.pipeline_id"].nunique() == 1  # one `dvc repro` = one pipeline id
    assert set(runs["status"]) == {"FINISHED"}
    assert (runs["tags.git_commit"].str.len() == 40).all()
    assert runs["tags.params_hash"].str.len().eq(12).all()


def test_every_model_run_is_a_finished_child_run_with_a_logged_model(repro):
    """train@<family> has one MLflow child run per learned model (the compare view's rows), FINISHED, with
    the model's options as params and its weights logged as an MLflow PyTorch model."""
    import mlflow

    from reconbench import config
    from reconbench.families.runner import family_config

    root, _ = repro
    mlflow.set_tracking_uri(f"sqlite:///{root / 'mlflow.db'}")
    exp = mlflow.get_experiment_by_name("reconbench")
    runs = mlflow.search_runs(experiment_ids=[exp.experiment_id])
    params = config.resolve(config.load_raw(root / "params.yaml"))
    logged = {m.source_run_id for m in mlflow.search_logged_models(experiment_ids=[exp.experiment_id],
                                                                   output_format="list")}
    for fam in params["families"]:
        stage_runs = runs[runs["tags.stage"] == f"train@{fam}"]
        parent = stage_runs[stage_runs["tags.mlflow.parentRunId"].isna()]
        assert len(parent) == 1, f"train@{fam}: {len(parent)} stage runs"
        kids = runs[runs["tags.mlflow.parentRunId"] == parent["run_id"].iloc[0]]
        learned = {n for n, r in family_config(fam, params).models.items() if r.learned}
        assert set(kids["tags.model_run"]) == learned, fam
        assert set(kids["status"]) == {"FINISHED"}
        assert (kids["tags.pipeline_id"] == parent["tags.pipeline_id"].iloc[0]).all()
        assert set(kids["run_id"]) <= logged, f"{fam}: a model run logged no MLflow model"
        assert kids["params.model"].notna().all()


def test_failing_stage_keeps_earlier_outputs(repro, tmp_path):
    root, _ = repro
    before = tree_digest(root / "data" / "scenes")
    bad = tmp_path / "broken_photos"
    bad.mkdir()
    for i in range(3):
        (bad / f"img{i}.jpg").write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    saved = {p: p.read_text() for p in [root / "params.yaml", *(root / "profiles").glob("*.yaml")]}
    raw = load_raw(root / "params.yaml")
    raw["profiles"]["tiny"]["ingest"]["sources"].append({"name": "broken", "kind": "images", "path": str(bad)})
    write_raw(raw, root / "params.yaml")
    try:
        proc = dvc(root, "repro", "ingest", check=False)
        assert proc.returncode != 0
        assert "img0.jpg" in proc.stdout + proc.stderr  # the error names the bad file
        assert tree_digest(root / "data" / "scenes") == before
    finally:
        for p, text in saved.items():
            p.write_text(text)


def test_budget_benchmark_and_report_section(repro, tmp_path):
    """benchmarks/bench_mvs_steps.py on the tiny dataset; the report shows the committed curves."""
    import sys

    import numpy as np

    root, _ = repro
    proc = subprocess.run([sys.executable, "benchmarks/bench_mvs_steps.py", "--run", "mvsnet", "--steps", "2",
                           "--every", "1", "--profile", "tiny", "--out", str(tmp_path / "out"),
                           "--work", str(tmp_path / "work")], cwd=root, env=repo_env(root), capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rec = json.loads((tmp_path / "out" / "mvsnet.json").read_text())
    assert [p["step"] for p in rec["points"]] == [1, 2]
    assert np.isfinite(rec["baseline"]["overall"]) and rec["profile"] == "tiny"
    report = (root / "reports" / "report.md").read_text()
    assert "Training budget: test overall error against steps" in report and "budget_curves.png" in report
    assert "Measured with other data/model settings" in report     # committed curves are of the default profile


def test_adding_a_capture_leaves_every_family_stage_up_to_date(repro, tmp_path):
    """Issue 22: `reconbench ingest` of a user's photos, then the ingest and poses stages: `dvc status` lists
    only the new capture's reconstruct stage and the report (the capture is `benchmark: false`, so the
    family stages' digest views and the other captures' views keep their bytes). Last in this file: it
    restores the params and dvc.yaml, not the outputs."""
    import sys

    import numpy as np
    from PIL import Image

    root, _ = repro
    photos = tmp_path / "my photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        Image.fromarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(photos / f"img{i}.png")
    files = [root / "params.yaml", root / "dvc.yaml", *(root / "profiles").glob("*.yaml")]
    saved = {p: p.read_text() for p in files}
    try:
        proc = subprocess.run([sys.executable, "-m", "reconbench.cli", "ingest", str(photos), "--name", "mine",
                               "--no-run"], cwd=root, env=repo_env(root), capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        dvc(root, "repro", "poses")
        out = dvc(root, "status").stdout
        stale = {line.rstrip(":") for line in out.splitlines() if line and not line[0].isspace()}
        assert stale == {"reconstruct@mine", "report"}, out
        views = json.loads((root / "data" / "scenes" / ".sources.json").read_text())
        assert views["mine"] == {"scenes": ["mine"], "benchmark": False}
        assert "mine" not in json.loads((root / "data" / "scenes" / ".benchmark.json").read_text())
    finally:
        for p, text in saved.items():
            p.write_text(text)

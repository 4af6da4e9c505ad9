"""The report's stage-time section: known runs in a real MLflow store give the known table."""

from __future__ import annotations

import time

import pytest

from reconbench.budget import SHARE_MINUTES, stage_group
from reconbench.report.stage_times import StageTime, fetch_stage_times, group_rows, pick_runs, pipeline_span, section

STAGES = ["ingest", "poses", "dataset@mvs", "train@mvs", "evaluate@mvs", "reconstruct@fountain_p11", "report"]


def test_stage_groups_cover_the_budget():
    assert {stage_group(s) for s in STAGES} - {"report"} <= set(SHARE_MINUTES)
    assert stage_group("evaluate@splat") == "splat"


def test_current_pipeline_wins_and_cached_stages_show_their_last_run():
    runs = [StageTime("train@mvs", "p2", 200.0, 600.0, 590.0),     # newest first
            StageTime("train@mvs", "p1", 100.0, 900.0, 880.0),
            StageTime("poses", "p1", 90.0, 60.0, 100.0)]
    picked = pick_runs(runs, STAGES, "p1")
    assert picked["train@mvs"] == (runs[1], True)
    assert picked["poses"] == (runs[2], True)
    picked = pick_runs(runs, STAGES, "p3")              # nothing ran in p3: the latest runs, not current
    assert picked["train@mvs"] == (runs[0], False)
    rows = {r[0]: r for r in group_rows(pick_runs(runs, STAGES, "p1"), STAGES)}
    assert rows["mvs"][1:] == ["1/3", 15.0, pytest.approx(880 / 60), 12]
    assert rows["ingest+poses"][1:] == ["1/2", 1.0, pytest.approx(100 / 60), 4]
    # p1 spans from the poses start (90 s) to the train@mvs end (100 + 900 s)
    assert pipeline_span(runs, "p1") == pytest.approx((1000 - 90) / 60)


def test_section_from_a_real_store(tmp_path):
    import mlflow

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = mlflow.tracking.MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("reconbench", artifact_location=(tmp_path / "art").as_uri())

    def stage_run(stage, pipeline, wall, cpu, status="FINISHED", parent=None):
        tags = {"stage": stage, "pipeline_id": pipeline}
        if parent:
            tags["mlflow.parentRunId"] = parent
        run = client.create_run(exp, tags=tags)
        client.log_metric(run.info.run_id, "stage_seconds", wall)
        if cpu is not None:
            client.log_metric(run.info.run_id, "stage_cpu_seconds", cpu)
        client.set_terminated(run.info.run_id, status=status)
        return run.info.run_id

    stage_run("ingest", "old", 30.0, 30.0)
    parent = stage_run("train@mvs", "now", 1200.0, 1170.0)
    stage_run("train@mvs", "now", 5.0, 5.0, parent=parent)          # a model's child run: not a stage
    stage_run("evaluate@mvs", "now", 99.0, 99.0, status="FAILED")    # failed: not shown
    stage_run("dataset@mvs", "now", 60.0, None)                      # an older run without CPU time
    runs = fetch_stage_times(uri, "reconbench")
    assert sorted(r.stage for r in runs) == ["dataset@mvs", "ingest", "train@mvs"]
    md = section(runs, STAGES, "now")
    assert "| mvs | 2/3 | 21.0 | n/a | 12 | 24 |" in md
    assert "| ingest+poses | 0/2 | 0.5 | 0.5 | 4 | 8 |" in md
    assert "| train@mvs | 20.0 | 19.5 | 0.97 | this pipeline |" in md
    assert "| ingest | 0.5 | 0.5 | 1.00 | cached: old |" in md
    assert "This pipeline (`now`)" in md
    other = section(runs, STAGES, "later")
    assert "No stage ran in this pipeline; most runs shown (2 of 3) are from `now`" in other
    assert section([], STAGES, "now") == ""
    assert fetch_stage_times(uri, "no-such-experiment") == []


def test_stage_run_logs_wall_and_cpu_time(tmp_path, monkeypatch):
    from reconbench.report.stage_times import stage_times_section
    from reconbench.tracking import stage_run

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv("RECONBENCH_PIPELINE_ID", "pipe-1")
    monkeypatch.delenv("RECONBENCH_TRACKING", raising=False)
    with stage_run("train@mvs", {"profile": "tiny"}, "tiny", tmp_path):
        t0 = time.process_time()
        while time.process_time() - t0 < 0.3:     # 0.3 s of CPU in this process
            sum(range(1000))
    (run,) = fetch_stage_times(uri, "reconbench")
    assert run.stage == "train@mvs" and run.pipeline == "pipe-1"
    assert run.cpu_s >= 0.29 and run.wall_s >= 0.29
    (tmp_path / "dvc.lock").write_text("stages:\n  report: {}\n  train@mvs: {}\n  ingest: {}\n")
    md = stage_times_section(tmp_path)
    assert "| train@mvs |" in md and "this pipeline" in md
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'none.db'}")
    assert stage_times_section(tmp_path) == "" and not (tmp_path / "none.db").exists()

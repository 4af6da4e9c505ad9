import pytest

from reconbench import tracking


@pytest.fixture
def store(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv("RECONBENCH_PIPELINE_ID", "pipe-test-1")
    (tmp_path / "dvc.lock").write_text("schema: '2.0'\n")
    return tmp_path, uri


def test_stage_runs_are_tagged_and_grouped(store):
    import mlflow

    root, uri = store
    with tracking.stage_run("ingest", {"a": 1}, "tiny", root) as tr:
        tr.log_metrics({"n_scenes": 3, "nested": {"x": 0.5}, "skip": "text"})
    with tracking.stage_run("poses", {"b": 2}, "tiny", root):
        pass
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["reconbench"], filter_string="tags.pipeline_id = 'pipe-test-1'")
    assert sorted(runs["tags.stage"]) == ["ingest", "poses"]
    row = runs[runs["tags.stage"] == "ingest"].iloc[0]
    assert row["status"] == "FINISHED" and row["metrics.n_scenes"] == 3 and row["metrics.nested.x"] == 0.5
    assert row["tags.dvc_lock_hash"] == tracking.file_hash(root / "dvc.lock") != "none"
    assert len(row["tags.params_hash"]) == 12 and row["tags.profile"] == "tiny"
    assert row["tags.git_commit"]
    assert row["params.a"] == "1"


def test_crashing_stage_marks_run_failed(store):
    import mlflow

    root, uri = store
    with pytest.raises(RuntimeError):
        with tracking.stage_run("train@x", {}, "tiny", root):
            raise RuntimeError("boom")
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["reconbench"], filter_string="tags.stage = 'train@x'")
    assert list(runs["status"]) == ["FAILED"]


def test_sigterm_marks_stage_failed(tmp_path):
    """A stage process killed with SIGTERM leaves a FAILED run, not a RUNNING one."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import mlflow

    (tmp_path / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\n")
    script = ("from reconbench.pipeline import stage\nimport time\n"
              "with stage('slow') as s:\n    print('started', flush=True)\n    time.sleep(60)\n")
    env = dict(os.environ, MLFLOW_TRACKING_URI=f"sqlite:///{tmp_path / 'mlflow.db'}", RECONBENCH_ROOT=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "started"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    mlflow.set_tracking_uri(env["MLFLOW_TRACKING_URI"])
    runs = mlflow.search_runs(experiment_names=["reconbench"], filter_string="tags.stage = 'slow'")
    assert list(runs["status"]) == ["FAILED"]


def test_params_hash_follows_the_stages_own_section(tmp_path, monkeypatch):
    """Two runs of stage `train@mvs` differ in params_hash exactly when section `mvs` differs."""
    import mlflow

    from reconbench.config import params_hash
    from reconbench.pipeline import stage

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    hashes = []
    for fam, other in [({"a": 1}, 1), ({"a": 1}, 2), ({"a": 2}, 2)]:
        (tmp_path / "params.yaml").write_text(
            f"profile: default\nmvs: {fam}\nposes: {other}\nprofiles: {{default: {{}}}}\n")
        with stage("train@mvs", root=tmp_path):
            pass
    mlflow.set_tracking_uri(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = mlflow.search_runs(experiment_names=["reconbench"], order_by=["start_time ASC"])
    hashes = list(runs["tags.params_hash"])
    assert hashes[0] == hashes[1] != hashes[2]  # `poses` is not this stage's section; `mvs` is
    assert hashes[2] == params_hash({"profile": "default", "seed": 0, "mvs": {"a": 2}})


def test_killed_stage_run_is_ended_as_killed_by_the_next_run(tmp_path):
    """kill -9 of a stage leaves its run RUNNING; the next run of that stage ends it (and its RUNNING child
    run) as KILLED with a `killed_reason` tag. A PID reused by another process counts as gone; runs of other
    stages and of other hosts are left alone."""
    import os
    import signal
    import socket
    import subprocess
    import sys

    import mlflow
    from mlflow.tracking import MlflowClient

    from reconbench.procs import start_time

    (tmp_path / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\n")
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    script = ("import mlflow, time\nfrom reconbench.pipeline import stage\n"
              "with stage('train@fam') as s:\n"
              "    with mlflow.start_run(run_name='child', nested=True):\n"
              "        print('started', flush=True); time.sleep(60)\n")
    env = dict(os.environ, MLFLOW_TRACKING_URI=uri, RECONBENCH_ROOT=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "started"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()

    mlflow.set_tracking_uri(uri)
    client = MlflowClient()
    exp = client.get_experiment_by_name("reconbench").experiment_id
    host = socket.gethostname()
    me, my_start = os.getpid(), start_time(os.getpid())
    fakes = {  # name: (stage, tags)
        "reused": ("train@fam", {"pid": str(me), "pid_start": str(my_start - 3600), "host": host}),
        "live": ("train@fam", {"pid": str(me), "pid_start": str(my_start), "host": host}),
        "elsewhere": ("train@fam", {"pid": "999999", "pid_start": "1", "host": host + "-other"}),
        "other_stage": ("ingest", {"pid": str(proc.pid), "pid_start": "1", "host": host}),
    }
    ids = {n: client.create_run(exp, tags={"stage": st, **tags}, run_name=n).info.run_id
           for n, (st, tags) in fakes.items()}

    def status():
        runs = mlflow.search_runs(experiment_names=["reconbench"])
        reason = runs.get("tags.killed_reason", [None] * len(runs))
        return {n: (s, r if isinstance(r, str) else None)
                for n, s, r in zip(runs["tags.mlflow.runName"], runs["status"], reason)}

    before = status()
    assert sorted(n for n, (s, _) in before.items() if s == "RUNNING") == sorted([*fakes, "child"]) + [
        next(n for n in before if n.startswith("train@fam-"))]

    from reconbench.tracking import stage_run
    with stage_run("train@fam", {}, "default", tmp_path):
        pass
    after = status()
    killed = [n for n, (s, _) in after.items() if s == "KILLED"]
    assert sorted(killed) == sorted(["child", "reused", next(n for n in before if n.startswith("train@fam-"))])
    assert all(f"process {proc.pid} on {host} is gone" in after[n][1] for n in killed if n != "reused")
    assert "now belongs to another process" in after["reused"][1]
    for n in ("live", "elsewhere", "other_stage"):
        assert after[n] == ("RUNNING", None), n
    new = mlflow.search_runs(experiment_names=["reconbench"], filter_string="attributes.status = 'FINISHED'")
    assert len(new) == 1
    assert new.iloc[0]["tags.pid"] == str(me) and new.iloc[0]["tags.host"] == host
    assert new.iloc[0]["tags.pid_start"] == str(my_start)

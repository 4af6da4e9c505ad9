"""Issue 13, the pure parts: the pipeline's split into chains, the deployment list from params, what a
worker pulls before a stage, results passed between clones, names, the tracking-server command line."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

from reconbench.cli import tracking_server_command
from reconbench.config import ConfigError, from_dict
from reconbench.flows import FlowConfig
from reconbench.multi import (CHAIN_FLOW, POOL_FLOW, MultiError, Plan, StageIO, apply_result, check_name,
                              checkout, deployment_specs, dirty_files, merge_results, prune_lock, pull_targets,
                              split_plan, stage_result)

# the shape of the real dvc.yaml: ingest -> poses -> {dataset -> train -> evaluate}@f -> report
ORDER = ["ingest", "poses", "dataset@mvs", "train@mvs", "evaluate@mvs", "dataset@volumetric",
         "train@volumetric", "evaluate@volumetric", "report"]


def ancestors_of(edges: dict[str, list[str]]) -> dict[str, set[str]]:
    out = {}

    def walk(s):
        if s not in out:
            out[s] = set()
            for d in edges.get(s, []):
                out[s] |= {d} | walk(d)
        return out[s]

    for s in edges:
        walk(s)
    return out


EDGES = {"ingest": [], "poses": ["ingest"], "report": ["poses", "evaluate@mvs", "evaluate@volumetric"]}
for fam in ("mvs", "volumetric"):
    EDGES |= {f"dataset@{fam}": ["poses", "ingest"], f"train@{fam}": [f"dataset@{fam}"],
              f"evaluate@{fam}": [f"train@{fam}", f"dataset@{fam}", "ingest"]}


def test_split_plan_of_the_pipeline_shape():
    plan = split_plan(ORDER, ancestors_of(EDGES))
    assert plan.pre == ["ingest", "poses"]
    assert plan.chains == {"mvs": ["dataset@mvs", "train@mvs", "evaluate@mvs"],
                           "volumetric": ["dataset@volumetric", "train@volumetric", "evaluate@volumetric"]}
    assert plan.post == ["report"]


def test_split_plan_refuses_a_pre_stage_after_a_chain():
    edges = dict(EDGES, poses=["ingest", "evaluate@mvs"])   # poses would need a chain first
    with pytest.raises(MultiError, match="poses"):
        split_plan(ORDER, ancestors_of(edges))


def test_split_plan_of_the_real_dvc_yaml():
    from reconbench.flows import pipeline_plan

    plan = pipeline_plan()
    # reconstruct@<scene> reads the trained MVS models: after the chains, before the report that shows it
    assert plan.pre == ["ingest", "poses"] and plan.post[-1] == "report"
    assert plan.post[:-1] and all(s.startswith("reconstruct@") for s in plan.post[:-1])
    assert set(plan.chains) == {"volumetric", "mvs", "mono_depth", "splat"}
    assert all(stages == [f"{s}@{f}" for s in ("dataset", "train", "evaluate")] for f, stages in plan.chains.items())


def test_deployment_specs_from_params():
    plan = split_plan(ORDER, ancestors_of(EDGES))
    cfg = from_dict(FlowConfig, {"queues": {"mvs": "gpu"}, "pipeline_queue": "cpu"}, "flow")
    specs = deployment_specs(plan, cfg.queues, cfg.pipeline_queue, cfg.pool_deployment, {"commit": "abc1234"})
    assert [(s.full_name, s.queue) for s in specs] == [
        (f"{POOL_FLOW}/reconbench-pool", "cpu"), (f"{CHAIN_FLOW}/chain-mvs", "gpu"),
        (f"{CHAIN_FLOW}/chain-volumetric", "cpu")]
    assert specs[0].parameters == {"commit": "abc1234"}
    assert specs[1].parameters == {"family": "mvs", "stages": ["dataset@mvs", "train@mvs", "evaluate@mvs"]}


def test_deployment_specs_refuse_unknown_family_and_bad_queue():
    plan = split_plan(ORDER, ancestors_of(EDGES))
    with pytest.raises(MultiError, match=r"flow.queues: no family chain \['mvz'\]"):
        deployment_specs(plan, {"mvz": "gpu"}, "default", "d", {})
    with pytest.raises(MultiError, match="flow.queues.mvs"):
        deployment_specs(plan, {"mvs": "gpu; rm -rf /"}, "default", "d", {})


def test_flow_config_keys_stay_strict():
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(FlowConfig, {"queue": {"mvs": "gpu"}}, "flow")
    with pytest.raises(ConfigError, match="flow.queues.mvs"):
        from_dict(FlowConfig, {"queues": {"mvs": 3}}, "flow")


def test_pull_targets_are_the_upstream_outputs_a_stage_reads():
    io = {"ingest": StageIO(["lib/x.py"], ["data/scenes"]),
          "poses": StageIO(["data/scenes", "lib/p.py"], ["data/poses"], ["reports/metrics/poses.json"]),
          "dataset@mvs": StageIO(["data/scenes", "data/poses"], ["data/datasets/mvs"]),
          "evaluate@mvs": StageIO(["data/datasets/mvs", "data/scenes/ring"], ["data/eval/mvs"],
                                  ["reports/metrics/mvs.json"]),
          "report": StageIO(["data/eval", "reports/metrics/mvs.json"], ["reports/index.html"])}
    assert pull_targets("ingest", io) == []
    assert pull_targets("poses", io) == ["data/scenes"]
    assert pull_targets("dataset@mvs", io) == ["data/poses", "data/scenes"]
    assert pull_targets("evaluate@mvs", io) == ["data/datasets/mvs", "data/scenes"]   # a dep inside an out
    assert pull_targets("report", io) == ["data/eval/mvs"]     # an out inside a dep; metrics come from git
    with pytest.raises(MultiError, match="unknown stage 'x'"):
        pull_targets("x", io)


def test_pull_targets_of_the_real_pipeline():
    from reconbench.config import REPO_ROOT
    from reconbench.multi import stage_io

    io = stage_io(REPO_ROOT)
    assert pull_targets("train@mvs", io) == ["data/datasets/mvs"]
    assert pull_targets("evaluate@splat", io) == ["data/datasets/splat", "data/models/splat", "data/scenes"]
    assert "reports/metrics/mvs.json" in io["evaluate@mvs"].uncached


def test_results_merge_and_apply(tmp_path):
    (tmp_path / "dvc.lock").write_text(yaml.safe_dump({"schema": "2.0", "stages": {"old": {"cmd": "a"},
                                                                                   "poses": {"cmd": "stale"}}}))
    a = {"lock": {"poses": {"cmd": "p1"}}, "files": {"reports/metrics/poses.json": "{}"}}
    b = {"lock": {"poses": {"cmd": "p2"}, "train@mvs": {"cmd": "t"}}, "files": {}}
    merged = merge_results(a, b)
    assert merged == {"lock": {"poses": {"cmd": "p2"}, "train@mvs": {"cmd": "t"}},
                      "files": {"reports/metrics/poses.json": "{}"}}
    apply_result(tmp_path, merged)
    lock = yaml.safe_load((tmp_path / "dvc.lock").read_text())
    assert lock["schema"] == "2.0" and lock["stages"] == {"old": {"cmd": "a"}, "poses": {"cmd": "p2"},
                                                          "train@mvs": {"cmd": "t"}}
    assert (tmp_path / "reports" / "metrics" / "poses.json").read_text() == "{}"
    assert prune_lock(tmp_path, {"poses", "train@mvs"}) == ["old"]
    assert set(yaml.safe_load((tmp_path / "dvc.lock").read_text())["stages"]) == {"poses", "train@mvs"}
    res = stage_result(tmp_path, "poses", StageIO([], [], ["reports/metrics/poses.json"]))
    assert res == {"lock": {"poses": {"cmd": "p2"}}, "files": {"reports/metrics/poses.json": "{}"}}
    with pytest.raises(MultiError, match="no entry for stage 'report'"):
        stage_result(tmp_path, "report", StageIO([], []))


def test_apply_result_refuses_paths_outside_the_clone(tmp_path):
    (tmp_path / "dvc.lock").write_text("schema: '2.0'\nstages: {}\n")
    for bad in ("../evil.txt", "/tmp/evil.txt"):
        with pytest.raises(MultiError, match="outside the clone"):
            apply_result(tmp_path, {"lock": {}, "files": {bad: "x"}})
    assert not (tmp_path.parent / "evil.txt").exists()


def test_names():
    assert check_name("gpu-1", "q") == "gpu-1"
    for bad in ("", "-x", "a b", "a/b", "x" * 64, "é"):
        with pytest.raises(MultiError, match="not a valid name"):
            check_name(bad, "--pool")


def test_dirty_files_and_checkout_refuses_local_edits(tmp_path):
    assert dirty_files(" M dvc.lock\nM  lib/a.py\nR  old.py -> new.py\n") == ["dvc.lock", "lib/a.py", "new.py"]
    env = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t",
           "PATH": "/usr/bin:/bin"}

    def g(*a):
        return subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True, text=True, env=env).stdout

    g("init", "-q")
    (tmp_path / "dvc.lock").write_text("one\n")
    (tmp_path / "code.py").write_text("x = 1\n")
    g("add", "-A")
    g("commit", "-qm", "one")
    first = g("rev-parse", "HEAD").strip()
    (tmp_path / "dvc.lock").write_text("two\n")
    g("commit", "-qam", "two")
    (tmp_path / "dvc.lock").write_text("edited by a stage\n")
    checkout(tmp_path, first, {"dvc.lock"})   # the pipeline's own file is reset
    assert (tmp_path / "dvc.lock").read_text() == "one\n"
    (tmp_path / "code.py").write_text("x = 2\n")
    with pytest.raises(MultiError, match=r"local edits to \['code.py'\]"):
        checkout(tmp_path, first, {"dvc.lock"})
    with pytest.raises(MultiError, match="not a git commit id"):
        checkout(tmp_path, "HEAD; rm -rf ~", {"dvc.lock"})


def test_tracking_server_command(tmp_path):
    cmd = tracking_server_command(f"sqlite:///{tmp_path}/m.db", str(tmp_path / "art"), "127.0.0.1", 5001)
    assert cmd[1:] == ["server", "--backend-store-uri", f"sqlite:///{tmp_path}/m.db", "--artifacts-destination",
                       (tmp_path / "art").as_uri(), "--serve-artifacts", "--host", "127.0.0.1", "--port", "5001",
                       "--workers", "1"]
    for db in ("mlflow.db", "file:///x/mlruns"):
        with pytest.raises(ConfigError, match="--db"):
            tracking_server_command(db, "art", "127.0.0.1", 5000)


def test_cli_pull_without_remote_is_one_line(tmp_path):
    import sys

    from conftest import REPO

    root = tmp_path / "r"
    root.mkdir()
    for f in ("params.yaml", "dvc.yaml"):
        (root / f).write_text((REPO / f).read_text())
    (root / ".dvc").mkdir()
    (root / ".dvc" / "config").write_text("[core]\n    analytics = false\n")
    proc = subprocess.run([sys.executable, "-m", "reconbench.cli", "--root", str(root), "pull"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "no default DVC remote" in proc.stderr and "reconbench remote add URL" in proc.stderr


def test_remote_add_sets_the_default_remote(tmp_path, monkeypatch):
    import importlib.util

    from reconbench.multi import add_remote, default_remote

    subprocess.run(["git", "init", "-q"], cwd=tmp_path, check=True)
    subprocess.run([str(Path(__import__("sys").executable).with_name("dvc")), "init", "-q"], cwd=tmp_path, check=True)
    assert default_remote(tmp_path) is None
    cwd = tmp_path / "cwd"
    (cwd / "store").mkdir(parents=True)         # a local remote must exist (remote add refuses a missing folder)
    monkeypatch.chdir(cwd)
    add_remote(tmp_path, "store", name="lab")   # a relative directory is made absolute (DVC reads it from .dvc/)
    assert default_remote(tmp_path) == "lab"
    cfg = (tmp_path / ".dvc" / "config").read_text()
    assert "remote = lab" in cfg and f"url = {Path.cwd() / 'store'}" in cfg
    with pytest.raises(MultiError, match="remote name"):
        add_remote(tmp_path, "store", name="a b")
    if importlib.util.find_spec("dvc_s3") is None:
        with pytest.raises(MultiError, match=r"pip install 'reconbench\[s3\]'"):
            add_remote(tmp_path, "s3://bucket/prefix")
    assert default_remote(tmp_path) == "lab"


TOY_DVC = """\
stages:
  make:
    cmd: |-
      echo hello > a.txt && echo '{"n": 1}' > m.json
    outs: [a.txt]
    metrics: [{m.json: {cache: false}}]
  use:
    cmd: cat a.txt a.txt > b.txt
    deps: [a.txt]
    outs: [b.txt]
"""


@pytest.mark.slow   # ~15 dvc/git subprocesses: 20-50 s depending on the machine's load
def test_worker_stages_in_two_clones_share_outputs_through_the_remote(tmp_path):
    """run_pool_stage without Prefect: `make` in clone 1, `use` in clone 2 with make's result; then the
    published lock lets a third clone pull everything with a clean `dvc status`."""
    import os

    from reconbench.multi import empty_result, merge_results
    from reconbench.pool import publish, run_pool_stage

    env = dict(os.environ, GIT_AUTHOR_NAME="t", GIT_AUTHOR_EMAIL="t@t", GIT_COMMITTER_NAME="t",
               GIT_COMMITTER_EMAIL="t@t")
    dvc = str(Path(__import__("sys").executable).with_name("dvc"))

    def sh(cwd, *cmd):
        return subprocess.run(list(cmd), cwd=cwd, check=True, capture_output=True, text=True, env=env).stdout

    origin, remote = tmp_path / "origin.git", tmp_path / "remote"
    sh(tmp_path, "git", "init", "-q", "--bare", str(origin))
    c1 = tmp_path / "c1"
    c1.mkdir()
    sh(c1, "git", "init", "-q")
    sh(c1, dvc, "init", "-q")
    (c1 / "dvc.yaml").write_text(TOY_DVC)
    (c1 / "m.json").write_text("{}\n")       # a committed metrics file, as reports/metrics/*.json
    sh(c1, dvc, "remote", "add", "-d", "store", str(remote))
    sh(c1, "git", "add", "-A")
    sh(c1, "git", "commit", "-qm", "toy")
    sh(c1, "git", "remote", "add", "origin", str(origin))
    sh(c1, "git", "push", "-q", "origin", "HEAD:refs/heads/main")
    commit = sh(c1, "git", "rev-parse", "HEAD").strip()
    c2 = tmp_path / "c2"
    sh(tmp_path, "git", "clone", "-q", "--branch", "main", str(origin), str(c2))
    lines = []
    r1 = run_pool_stage("make", c1, "toy-pid", commit, empty_result(), echo=lines.append)
    assert set(r1["lock"]) == {"make"} and r1["files"] == {"m.json": '{"n": 1}\n'}
    r2 = run_pool_stage("use", c2, "toy-pid", commit, r1, echo=lines.append)
    assert (c2 / "a.txt").read_text() == "hello\n" and (c2 / "b.txt").read_text() == "hello\nhello\n"
    assert (c2 / "m.json").read_text() == '{"n": 1}\n'      # the upstream metrics came with the result
    assert any("[dvc push]" in line for line in lines)
    publish(c2, merge_results(r1, r2), "results", "toy-pid")
    c3 = tmp_path / "c3"
    sh(tmp_path, "git", "clone", "-q", "--branch", "results", str(origin), str(c3))
    sh(c3, dvc, "pull")
    assert (c3 / "b.txt").read_text() == "hello\nhello\n"
    assert "Data and pipelines are up to date" in sh(c3, dvc, "status")
    (c2 / "b.txt").write_text("local edit\n")   # an output (ignored by git) may differ; a code edit may not
    (c2 / "dvc.yaml").write_text(TOY_DVC + "# edit\n")
    with pytest.raises(MultiError, match=r"local edits to \['dvc.yaml'\]"):
        run_pool_stage("use", c2, "toy-pid", commit, r1)

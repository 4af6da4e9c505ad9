"""Issue 13: the tiny pipeline over a Prefect work pool, with real components on 127.0.0.1 only.

A real `prefect server`, a real `mlflow server` (`reconbench tracking-server`, SQLite + artifact folder), a
directory DVC remote, and two workers in two separate clones of a bare git origin: worker-a takes the work
queue `default` (the pipeline flow and the volumetric chain), worker-b the queue `gpu` (params.yaml
`flow.queues: {mvs: gpu}`). One `reconbench deploy --run` of the tiny pipeline (two families), then:

- the family chains ran on both workers (the flow runs' `prefect.worker.name` labels);
- the remote holds every output of the published dvc.lock;
- a third, fresh clone of the published branch `reconbench pull`s, `dvc status` is clean, `reconbench run`
  runs no stage, and the report rebuilds from the pulled evaluations (`dvc repro -s -f report`);
- every MLflow run on the server is FINISHED and carries the lineage tags and the pipeline id;
- nothing started here listens on anything but 127.0.0.1, and nothing is left running.

The 1-worker vs 2-worker wall time is measured by benchmarks/bench_multi_workers.py, not asserted here.
"""

from __future__ import annotations

import time

import pytest
import yaml

from multi_cluster import RECONBENCH, Cluster

pytestmark = pytest.mark.slow

FAMILIES = ["volumetric", "mvs"]


def api(url: str, path: str, body: dict | None = None):
    import httpx

    r = httpx.post(f"{url}{path}", json=body, timeout=10) if body is not None else httpx.get(f"{url}{path}", timeout=10)
    r.raise_for_status()
    return r.json()


def remote_has(remote, md5: str) -> bool:
    return (remote / "files" / "md5" / md5[:2] / md5[2:]).is_file()


def test_tiny_pipeline_on_two_workers(tmp_path):
    t_start = time.perf_counter()
    cl = Cluster(tmp_path, FAMILIES, queues={"mvs": "gpu"})
    try:
        cl.start_servers()
        worker_a = cl.add_worker("worker-a", ["default"])
        worker_b = cl.add_worker("worker-b", ["gpu"])
        t0 = time.perf_counter()
        proc = cl.run_ok(cl.server_root, [*RECONBENCH, "deploy", "--pool", "tiny-pool", "--publish", "results",
                                          "--run", "--timeout", "1500"],
                         env=cl.env(cl.server_root, RECONBENCH_PIPELINE_ID="multi-e2e"), timeout=1600)
        run_s = time.perf_counter() - t0
        assert "COMPLETED" in proc.stdout, proc.stdout[-3000:]
        print(f"servers up in {cl.startup_s}; deployment run of the tiny pipeline ({FAMILIES}): {run_s:.0f} s")

        # Prefect's records: the chains ran, on both workers
        runs = api(cl.api, "/flow_runs/filter", {"limit": 50})
        deps = {d["id"]: d["name"] for d in api(cl.api, "/deployments/filter", {"limit": 50})}
        by_dep = {deps.get(r["deployment_id"]): r for r in runs if r.get("deployment_id")}
        assert {"reconbench-pool", "chain-volumetric", "chain-mvs"} <= set(by_dep), sorted(by_dep)
        assert all(r["state_type"] == "COMPLETED" for r in by_dep.values()), {k: r["state_type"] for k, r in by_dep.items()}
        worker_of = {k: r["labels"].get("prefect.worker.name") for k, r in by_dep.items()}
        assert worker_of["chain-volumetric"] == "worker-a" and worker_of["chain-mvs"] == "worker-b", worker_of
        assert worker_of["reconbench-pool"] == "worker-a", worker_of
        assert (worker_b / "data" / "models" / "mvs").is_dir() and not (worker_b / "data" / "models" / "volumetric").exists()
        # worker-a also runs the stages after the chains: reconstruct@<scene> reads the MVS models (trained on
        # worker-b), so it pulls them, and only then
        assert (worker_a / "data" / "models" / "mvs").is_dir()

        # a fresh clone of the published branch: pull, clean status, nothing to run, report rebuilds
        fresh = cl.fresh_clone("fresh", "results")
        lock = yaml.safe_load((fresh / "dvc.lock").read_text())["stages"]
        expected = {"ingest", "poses", "report"} | {f"{s}@{f}" for s in ("dataset", "train", "evaluate") for f in FAMILIES}
        recon = {st for st in lock if st.startswith("reconstruct@")}
        assert recon and set(lock) - recon == expected, sorted(lock)   # + the per-capture stages
        outs = [o for st in lock.values() for o in st.get("outs", [])]
        missing = [o["path"] for o in outs if o.get("md5") and not remote_has(cl.remote, o["md5"])
                   and not o["path"].startswith("reports/metrics")]
        assert not missing, f"not in the DVC remote: {missing}"
        local = cl.env(fresh, MLFLOW_TRACKING_URI=f"sqlite:///{fresh / 'mlflow.db'}")
        cl.run_ok(fresh, [*RECONBENCH, "pull"], env=local)
        status = cl.run_ok(fresh, ["dvc", "status"], env=local)
        assert "Data and pipelines are up to date" in status.stdout, status.stdout
        rerun = cl.run_ok(fresh, [*RECONBENCH, "run"], env=local)
        assert "Running stage" not in rerun.stdout + rerun.stderr, rerun.stdout[-3000:]
        (fresh / "reports" / "index.html").unlink()
        rebuilt = cl.run_ok(fresh, ["dvc", "repro", "-s", "-f", "report"], env=local)
        assert "Running stage 'report'" in rebuilt.stdout and (fresh / "reports" / "index.html").is_file()

        # MLflow: every run on the server FINISHED, tagged, one pipeline id
        import mlflow

        client = mlflow.tracking.MlflowClient(cl.mlflow_uri)
        exp = client.get_experiment_by_name("reconbench")
        mruns = client.search_runs([exp.experiment_id], max_results=1000)
        assert mruns
        assert {r.info.status for r in mruns} == {"FINISHED"}, [(r.data.tags.get("stage"), r.info.status) for r in mruns]
        for r in mruns:
            for tag in ("stage", "git_commit", "dvc_lock_hash", "params_hash", "profile", "pipeline_id", "pid"):
                assert r.data.tags.get(tag), (tag, r.data.tags)
        assert {r.data.tags["pipeline_id"] for r in mruns} == {"multi-e2e"}
        assert {r.data.tags["git_commit"] for r in mruns} == {cl.commit}
        assert expected <= {r.data.tags["stage"] for r in mruns}
        assert len({r.data.tags["pid"] for r in mruns if "model_run" not in r.data.tags}) >= len(expected)
    finally:
        cl.close()
    assert cl.bound, "the watcher saw no listening socket (the servers must have one)"
    assert {ip for ip, _ in cl.bound} == {"127.0.0.1"}, cl.bound
    assert {cl.prefect_port, cl.mlflow_port} <= {port for _, port in cl.bound}
    assert not cl.left_running()
    print(f"multi-machine e2e test: {time.perf_counter() - t_start:.0f} s")

"""`reconbench run --jobs N` (issue 27) on a toy DVC pipeline of the real shape (ingest -> poses ->
{dataset -> train -> evaluate}@family -> report; seconds per run): the chains run side by side in worktrees
and are merged so that the main checkout's dvc.lock and metrics equal a `--jobs 1` run's, a later `dvc repro`
is a no-op and `dvc status` clean; bad input is one line; a run killed mid-chain leaves the main checkout whole
and the next run cleans its worktrees. The real families on the tiny profile: tests/test_jobs_tiny.py."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

from conftest import REPO, repo_env
from reconbench.parallel import JobPlan, chain_order, cores, restrict

FAMILIES = ("alpha", "beta")

STEP = textwrap.dedent('''
    """Toy stage: python step.py <step> [<family>]; deterministic outputs from its deps."""
    import hashlib, json, os, sys, time
    from pathlib import Path

    step, fam = sys.argv[1], (sys.argv[2] if len(sys.argv) > 2 and sys.argv[1] != "report" else "")
    log = os.environ.get("TOY_LOG")
    t0 = time.time()
    def digest(*paths):
        h = hashlib.sha256()
        for p in paths:
            for f in sorted(Path(p).rglob("*")) if Path(p).is_dir() else [Path(p)]:
                if f.is_file():
                    h.update(f.read_bytes())
        return h.hexdigest()[:16]
    def write(path, text):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(text)
    if step == "ingest":
        write("data/scenes/ring.txt", "ring\\n")
        write("data/scenes/.contents.json", json.dumps({"ring": digest("data/scenes/ring.txt")}))
    elif step == "poses":
        write("data/poses/ring.txt", digest("data/scenes"))
        write("reports/metrics/poses.json", json.dumps({"ring": 1.0}))
    elif step == "dataset":
        write(f"data/datasets/{fam}/d.txt", fam + digest("data/poses"))
    elif step == "train":
        if os.environ.get("TOY_STARTED"):
            write(os.environ["TOY_STARTED"] + f".{fam}", str(os.getpid()))
        time.sleep(float(os.environ.get("TOY_TRAIN_S", "1")))
        write(f"data/models/{fam}/m.txt", digest(f"data/datasets/{fam}") + open("code.py").read())
    elif step == "evaluate":
        write(f"data/eval/{fam}/e.txt", digest(f"data/models/{fam}"))
        write(f"reports/metrics/{fam}.json", json.dumps({"score": int(digest(f"data/models/{fam}")[:6], 16)}))
    elif step == "report":
        write("reports/report.md", "".join(Path(f"reports/metrics/{f}.json").read_text() for f in sys.argv[2:]))
    if log:
        with open(log, "a") as fh:
            fh.write(json.dumps({"stage": f"{step}@{fam}" if fam else step, "t0": t0, "t1": time.time(),
                                 "threads": os.environ.get("OMP_NUM_THREADS"), "cwd": os.getcwd()}) + "\\n")
''')


def toy_dvc_yaml(families=FAMILIES) -> str:
    fams = {f: {"x": 1} for f in families}
    return yaml.safe_dump({
        "vars": [{"fams": fams}],
        "stages": {
            "ingest": {"cmd": "python step.py ingest", "deps": ["step.py"],
                       "outs": [{"data/scenes": {"persist": True}}]},
            "poses": {"cmd": "python step.py poses", "deps": ["step.py", "data/scenes/.contents.json"],
                      "outs": [{"data/poses": {"persist": True}}],
                      "metrics": [{"reports/metrics/poses.json": {"cache": False}}]},
            "dataset": {"foreach": "${fams}", "do": {
                "cmd": "python step.py dataset ${key}", "deps": ["step.py", "data/poses"],
                "outs": [{"data/datasets/${key}": {"persist": True}}]}},
            "train": {"foreach": "${fams}", "do": {
                "cmd": "python step.py train ${key}", "deps": ["step.py", "code.py", "data/datasets/${key}"],
                "outs": [{"data/models/${key}": {"persist": True}}]}},
            "evaluate": {"foreach": "${fams}", "do": {
                "cmd": "python step.py evaluate ${key}", "deps": ["step.py", "data/models/${key}"],
                "outs": [{"data/eval/${key}": {"persist": True}}],
                "metrics": [{"reports/metrics/${key}.json": {"cache": False}}]}},
            "report": {"cmd": f"python step.py report {' '.join(families)}",
                       "deps": ["step.py", *[f"reports/metrics/{f}.json" for f in families],
                                *[f"data/eval/{f}" for f in families]],
                       "outs": ["reports/report.md"]},
        }}, sort_keys=False)


def make_toy(parent: Path, name: str = "toy") -> Path:
    root = parent / name
    root.mkdir(parents=True)
    (root / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\nflow: {retries: 1, retry_delay_s: 0}\n")
    (root / "dvc.yaml").write_text(toy_dvc_yaml())
    (root / "step.py").write_text(STEP)
    (root / "code.py").write_text("# committed\n")
    (root / ".gitignore").write_text("/data/\n/reports/report.md\nmlflow.db\n")
    env = repo_env(root)
    subprocess.run(["git", "init", "-q"], cwd=root, check=True)
    subprocess.run(["dvc", "init", "-q"], cwd=root, check=True, env=env)
    subprocess.run(["dvc", "config", "core.analytics", "false"], cwd=root, check=True, env=env)
    subprocess.run(["git", "add", "-A"], cwd=root, check=True)
    subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "toy"], cwd=root,
                   check=True)
    # an uncommitted edit: a worktree must run the working tree, not HEAD
    (root / "code.py").write_text("# edited, not committed\n")
    return root


def toy_env(root: Path, log: Path | None = None, **extra) -> dict[str, str]:
    env = repo_env(root) | {"PYTHONPATH": str(REPO / "lib"), "RECONBENCH_TRACKING": "0"}
    env.pop("OMP_NUM_THREADS", None)
    if log is not None:
        env["TOY_LOG"] = str(log)
    return env | extra


def run_cli(root: Path, *args: str, env: dict | None = None, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "reconbench.cli", "--root", str(root), "run", *args], cwd=root,
                          env=env or toy_env(root), capture_output=True, text=True, timeout=600)
    if check:
        assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    return proc


def dvc(root: Path, *args: str) -> str:
    proc = subprocess.run(["dvc", *args], cwd=root, env=toy_env(root), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout + proc.stderr


def lock_stages(root: Path) -> dict:
    return yaml.safe_load((root / "dvc.lock").read_text())["stages"]


def metrics(root: Path) -> dict:
    return {p.name: json.loads(p.read_text()) for p in sorted((root / "reports" / "metrics").glob("*.json"))}


def records(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines()] if log.is_file() else []


@pytest.fixture(scope="module")
def serial_and_parallel(tmp_path_factory):
    base = tmp_path_factory.mktemp("jobs")
    one, two = make_toy(base, "one"), make_toy(base, "two")
    run_cli(one, "--jobs", "1", env=toy_env(one, base / "one.log"))
    t0 = time.monotonic()
    out = run_cli(two, "--jobs", "8", env=toy_env(two, base / "two.log"))   # more jobs than chains
    return one, two, out, records(base / "two.log"), time.monotonic() - t0


def test_jobs_2_records_what_jobs_1_does(serial_and_parallel):
    one, two, out, _, _ = serial_and_parallel
    assert metrics(one) == metrics(two)
    assert lock_stages(one) == lock_stages(two)   # every entry: deps, outs hashes, cmd
    assert (one / "reports" / "report.md").read_text() == (two / "reports" / "report.md").read_text()
    for fam in FAMILIES:   # the outputs are in the main checkout, as DVC recorded them
        assert (two / "data" / "models" / fam / "m.txt").read_text().endswith("# edited, not committed\n")


def test_after_jobs_2_dvc_repro_is_a_noop_and_status_clean(serial_and_parallel):
    _, two, _, _, _ = serial_and_parallel
    assert "up to date" in dvc(two, "status").lower()
    out = dvc(two, "repro")
    assert "Running stage" not in out, out


def test_chains_ran_side_by_side_in_worktrees_and_were_removed(serial_and_parallel):
    _, two, out, recs, _ = serial_and_parallel
    by = {r["stage"]: r for r in recs}
    for s in ("ingest", "poses", "report"):
        assert Path(by[s]["cwd"]).resolve() == two.resolve(), s                           # in the main checkout
    trains = [by[f"train@{f}"] for f in FAMILIES]
    assert all(".dvc/tmp/jobs/" in t["cwd"] for t in trains)          # each chain in its worktree
    assert {t["threads"] for t in trains} == {str(max(1, cores() // 2))}  # pinned: 2 jobs share the cores
    # the two chains at once: their trainings overlap in time
    overlaps = sum(a["t0"] < b["t1"] and b["t0"] < a["t1"] for i, a in enumerate(trains) for b in trains[i + 1:])
    assert overlaps >= 1, trains
    assert "--jobs 8: only 2 family chains to run (alpha, beta); running 2 at a time" in out.stdout, out.stdout
    assert "family chains alpha, beta: 2 at a time" in out.stdout, out.stdout
    assert not [p for p in (two / ".dvc" / "tmp" / "jobs").iterdir() if p.is_dir() and not p.is_symlink()]
    assert len(subprocess.run(["git", "worktree", "list"], cwd=two, capture_output=True, text=True)
               .stdout.splitlines()) == 1


def test_an_up_to_date_pipeline_runs_no_chain(serial_and_parallel):
    _, two, _, _, _ = serial_and_parallel
    out = run_cli(two, "--jobs", "2").stdout
    assert "0 family chain(s) to run" in out and "Running stage" not in out, out


@pytest.mark.parametrize("args, needle", [
    (["--jobs", "0"], "--jobs 0: the number of family chains run at once must be 1 or more"),
    (["--jobs", "-3"], "--jobs -3"),
    (["--jobs", "2", "--flow"], "--jobs 2 with --flow"),
    (["--jobs", "two"], "invalid int value"),
])
def test_bad_jobs_is_one_line(tmp_path, capsys, args, needle):
    from reconbench import cli

    root = tmp_path / "toy"   # refused before anything reads the pipeline
    root.mkdir()
    (root / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\n")
    (root / "dvc.yaml").write_text(toy_dvc_yaml())
    before = (root / "params.yaml").read_text()
    try:
        rc = cli.main(["--root", str(root), "run", *args])
    except SystemExit as e:   # argparse's own errors
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert (root / "params.yaml").read_text() == before and not (root / "dvc.lock").exists()


def test_unknown_target_is_one_line(serial_and_parallel):
    _, two, _, _, _ = serial_and_parallel
    proc = run_cli(two, "--jobs", "2", "evaluate@zeta", check=False)
    assert proc.returncode == 2 and "unknown stage(s) ['evaluate@zeta']" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_a_run_killed_mid_chain_leaves_the_main_checkout_whole_and_the_next_run_recovers(tmp_path, capsys):
    root = make_toy(tmp_path)
    started = tmp_path / "started"
    env = toy_env(root, tmp_path / "log", TOY_STARTED=str(started), TOY_TRAIN_S="20")
    proc = subprocess.Popen([sys.executable, "-m", "reconbench.cli", "--root", str(root), "run", "--jobs", "2"],
                            cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 180
    while not list(tmp_path.glob("started.*")):
        assert proc.poll() is None, proc.communicate()[0][-3000:]
        assert time.monotonic() < deadline, "no training started"
        time.sleep(0.2)
    lock_before = (root / "dvc.lock").read_text()
    trainer = int(next(tmp_path.glob("started.*")).read_text())
    proc.send_signal(signal.SIGKILL)      # the orchestrator dies at once; its children follow (PDEATHSIG)
    proc.wait(timeout=30)
    from reconbench.procs import is_alive

    deadline = time.monotonic() + 60
    while is_alive(trainer) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not is_alive(trainer), "a chain's stage outlived the killed run"
    # the main checkout: dvc.lock is the one before the chains (ingest, poses), whole; no chain output in it
    assert (root / "dvc.lock").read_text() == lock_before
    assert set(lock_stages(root)) == {"ingest", "poses"}
    assert not (root / "data" / "models").exists()
    assert any((root / ".dvc" / "tmp" / "jobs").glob("*/dvc.yaml"))   # a worktree was left behind
    # the next run removes the left worktrees and runs the chains again; here its merges stop before dvc.lock
    # (a later run redoes what DVC then calls stale: test_jobs_2_records_what_jobs_1_does covers a whole merge)
    import reconbench.multi
    from reconbench import cli

    def die(*a, **k):
        raise RuntimeError("stopped while merging")

    with pytest.MonkeyPatch.context() as m:
        for k, v in toy_env(root).items():
            m.setenv(k, v)
        m.delenv("OMP_NUM_THREADS", raising=False)
        m.setattr(reconbench.multi, "apply_result", die)
        capsys.readouterr()
        assert cli.main(["--root", str(root), "run", "--jobs", "2"]) == 1
    assert "left by an earlier run" in capsys.readouterr().out
    assert (root / "dvc.lock").read_text() == lock_before     # outputs and metrics moved in, dvc.lock whole
    stale = dvc(root, "status")
    assert "train@alpha" in stale and "up to date" not in stale.lower(), stale


def test_restrict_and_order():
    from reconbench.multi import Plan

    plan = Plan(["ingest", "poses"], {f: [f"{s}@{f}" for s in ("dataset", "train", "evaluate")]
                                      for f in ("mono_depth", "mvs", "splat", "volumetric")}, ["report"])
    anc = {"evaluate@mvs": {"train@mvs", "dataset@mvs", "poses", "ingest"}}
    assert restrict(plan, anc, ["evaluate@mvs"]) == JobPlan(["ingest", "poses"], {"mvs": plan.chains["mvs"]}, [])
    assert restrict(plan, anc, []).post == ["report"]
    assert chain_order(["mono_depth", "splat", "volumetric", "mvs", "zz"]) == [
        "mvs", "volumetric", "mono_depth", "splat", "zz"]

"""A small "lab" on 127.0.0.1 for the multi-machine test and benchmark (issue 13).

`Cluster(tmp, families)` builds, under `tmp`: a bare git `origin`, a server clone (the tiny profile shrunk to
`families`, a directory DVC remote, committed and pushed), and starts a real `prefect server` and a real
`mlflow server` (via `reconbench tracking-server`) on free 127.0.0.1 ports. `add_worker(name, queues)` clones
origin into its own folder and starts `reconbench worker` there. Every process is started in its own session
and `close()` stops them by PID (SIGTERM to the session, SIGKILL after a grace period, then any descendant
that outlived it, by PID). `listening()` lists the addresses bound by anything started here.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml

from conftest import SHARED, TINY_CAPTURES, copy_repo, repo_env, shrink_captures, shrink_tiny

VENV_BIN = Path(sys.executable).parent
RECONBENCH = [sys.executable, "-m", "reconbench.cli"]
TELEMETRY_OFF = {"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1", "MLFLOW_DISABLE_TELEMETRY": "true"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shrink_dvc_families(root: Path, families: list[str]) -> None:
    """In the copy at `root`: dvc.yaml's family stages and the report's family deps for `families` only
    (the tiny pipeline of two families, so the test stays a few minutes)."""
    # of the captures, only the one the tiny profile ingests (its stage reads both families' runs)
    shrink_captures(root, TINY_CAPTURES)
    p = root / "dvc.yaml"
    d = yaml.safe_load(p.read_text())
    code = d["vars"][0]["family_code"]
    for fam in list(code):
        if fam not in families:
            del code[fam]
    drop = {f"data/eval/{f}" for f in set(code) ^ {"volumetric", "mvs", "splat", "mono_depth"}}
    drop |= {f"reports/metrics/{f}.json" for f in set(code) ^ {"volumetric", "mvs", "splat", "mono_depth"}}
    d["stages"]["report"]["deps"] = [x for x in d["stages"]["report"]["deps"] if x not in drop]
    # the captures' stages read the mono_depth, volumetric and splat runs (monocular fallback, tree completion,
    # splat-family novel views) only when those families run
    dropped = set(code) ^ {"volumetric", "mvs", "splat", "mono_depth"}
    gone = ({f"data/models/{f}" for f in dropped} | {f"reports/metrics/{f}.json" for f in dropped}
            | {f"data/datasets/{f}/train.npz" for f in dropped})
    recon = d["stages"]["reconstruct"]["do"]
    recon["deps"] = [x for x in recon["deps"] if x not in gone]
    p.write_text(yaml.safe_dump(d, sort_keys=False))


def git(cwd: Path, *args: str) -> str:
    env = dict(os.environ, GIT_AUTHOR_NAME="t", GIT_AUTHOR_EMAIL="t@t", GIT_COMMITTER_NAME="t",
               GIT_COMMITTER_EMAIL="t@t")
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True, env=env).stdout


def wait_http(url: str, proc: subprocess.Popen, log: Path, timeout: float = 180.0) -> float:
    import httpx

    t0 = time.time()
    while True:
        try:
            if httpx.get(url, timeout=2).status_code == 200:
                return time.time() - t0
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.time() - t0 > timeout:
            raise AssertionError(f"{url} did not come up:\n{log.read_text()[-3000:]}")
        time.sleep(1)


class Cluster:
    def __init__(self, tmp: Path, families: list[str], queues: dict[str, str] | None = None) -> None:
        import psutil

        self.tmp, self.procs, self.logs = tmp, [], {}
        self._seen: dict[int, psutil.Process] = {}   # every descendant seen, to stop leftovers by PID
        self.bound: set[tuple[str, int]] = set()
        self._stop = threading.Event()
        self.origin = tmp / "origin.git"
        git(tmp, "init", "-q", "--bare", str(self.origin))
        self.server_root = copy_repo(tmp / "server")
        shrink_tiny(self.server_root, families)
        shrink_dvc_families(self.server_root, families)
        if queues:
            p = self.server_root / "params.yaml"
            raw = yaml.safe_load(p.read_text())
            raw["flow"]["queues"] = dict(queues)
            p.write_text(yaml.safe_dump(raw, sort_keys=False))
        self.remote = tmp / "dvc-remote"
        self.remote.mkdir()
        self.prefect_port, self.mlflow_port = free_port(), free_port()
        self.api = f"http://127.0.0.1:{self.prefect_port}/api"
        self.mlflow_uri = f"http://127.0.0.1:{self.mlflow_port}"
        self.run_ok(self.server_root, [*RECONBENCH, "remote", "add", str(self.remote)])
        git(self.server_root, "add", "-A")
        git(self.server_root, "commit", "-qm", "tiny pipeline of two families, DVC remote")
        git(self.server_root, "remote", "add", "origin", str(self.origin))
        git(self.server_root, "push", "-q", "origin", "HEAD:refs/heads/main")
        git(self.server_root, "fetch", "-q", "origin")
        self.commit = git(self.server_root, "rev-parse", "HEAD").strip()
        threading.Thread(target=self._watch, daemon=True).start()

    # -- environment and processes ----------------------------------------------------------------------
    def env(self, root: Path, **extra: str) -> dict[str, str]:
        return repo_env(root) | TELEMETRY_OFF | {"PREFECT_API_URL": self.api, "MLFLOW_TRACKING_URI": self.mlflow_uri,
                                                 "PREFECT_HOME": str(root.parent / "prefect-home"),
                                                 "OMP_NUM_THREADS": "1"} | extra

    def start(self, name: str, cmd: list[str], cwd: Path, env: dict[str, str]) -> subprocess.Popen:
        log = self.tmp / f"{name}.log"
        fh = open(log, "w")
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
        fh.close()
        self.procs.append(proc)
        self.logs[name] = log
        return proc

    def run_ok(self, cwd: Path, cmd: list[str], env: dict[str, str] | None = None,
               timeout: float = 1200) -> subprocess.CompletedProcess:
        proc = subprocess.run(cmd, cwd=cwd, env=env or self.env(cwd), capture_output=True, text=True,
                              timeout=timeout)
        assert proc.returncode == 0, f"{cmd} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
        return proc

    def start_servers(self) -> None:
        server_env = self.env(self.server_root, PREFECT_HOME=str(self.tmp / "prefect-server-home"),
                              PREFECT_SERVER_SERVICES_SCHEDULER_LOOP_SECONDS="2")
        ps = self.start("prefect-server", [str(VENV_BIN / "prefect"), "server", "start", "--host", "127.0.0.1",
                                           "--port", str(self.prefect_port)], self.tmp, server_env)
        ml = self.start("mlflow-server", [*RECONBENCH, "tracking-server", "--db",
                                          f"sqlite:///{self.tmp / 'mlflow-server.db'}", "--artifacts",
                                          str(self.tmp / "mlflow-artifacts"), "--port", str(self.mlflow_port)],
                        self.tmp, self.env(self.server_root))
        self.startup_s = {"prefect": wait_http(f"{self.api}/health", ps, self.logs["prefect-server"]),
                          "mlflow": wait_http(f"{self.mlflow_uri}/health", ml, self.logs["mlflow-server"])}

    def add_worker(self, name: str, queues: list[str]) -> Path:
        root = self.tmp / name / "repo"
        root.parent.mkdir()
        git(self.tmp, "clone", "-q", "--branch", "main", str(self.origin), str(root))
        (root.parent / "shared").symlink_to(SHARED)
        cmd = [*RECONBENCH, "worker", "--pool", "tiny-pool", "--name", name]
        for q in queues:
            cmd += ["--queue", q]
        self.start(name, cmd, root, self.env(root, PREFECT_WORKER_QUERY_SECONDS="2",
                                              PREFECT_WORKER_HEARTBEAT_SECONDS="10"))
        return root

    def fresh_clone(self, name: str, branch: str) -> Path:
        root = self.tmp / name / "repo"
        root.parent.mkdir()
        git(self.tmp, "clone", "-q", "--branch", branch, str(self.origin), str(root))
        (root.parent / "shared").symlink_to(SHARED)
        return root

    # -- what the started processes bind --------------------------------------------------------------
    def _descendants(self):
        import psutil

        out = []
        for p in self.procs:
            try:
                top = psutil.Process(p.pid)
                out += [top, *top.children(recursive=True)]
            except psutil.NoSuchProcess:
                continue
        return out

    def _watch(self) -> None:
        import psutil

        while not self._stop.is_set():
            for proc in self._descendants():
                self._seen.setdefault(proc.pid, proc)
                try:
                    for c in proc.net_connections(kind="inet"):
                        if c.status == psutil.CONN_LISTEN:
                            self.bound.add((c.laddr.ip, c.laddr.port))
                except (psutil.NoSuchProcess, psutil.AccessDenied):
                    continue
            self._stop.wait(1.0)

    # -- stopping ---------------------------------------------------------------------------------------
    def close(self) -> None:
        import psutil

        self._stop.set()
        for proc in self._descendants():
            self._seen.setdefault(proc.pid, proc)
        for proc in reversed(self.procs):   # workers first, then the servers
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)   # the session we started for it
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(timeout=30)
        for pid, p in self._seen.items():     # anything of ours that left its session, by PID
            try:
                if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                    p.kill()
            except psutil.NoSuchProcess:
                pass

    def left_running(self) -> list[int]:
        import psutil

        return [pid for pid, p in self._seen.items() if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]

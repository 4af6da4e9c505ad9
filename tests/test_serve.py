"""Issues 9.3 and 9.11: `reconbench serve` against a real Prefect server runs its schedule, with telemetry off.

One test starts `prefect server start` on 127.0.0.1 (free port, PREFECT_HOME in tmp, analytics off), serves
the flow of a one-stage DVC repo every 5 s, and waits for a scheduled flow run to complete. Everything it
starts is stopped by PID (each in its own session, so the server's children go with it).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from conftest import repo_env

LIB = Path(__file__).resolve().parents[1] / "lib"
TELEMETRY_VARS = ("PREFECT_SERVER_ANALYTICS_ENABLED", "DO_NOT_TRACK")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def without_telemetry_vars(env: dict[str, str]) -> dict[str, str]:
    """The environment of a user who never heard of Prefect's telemetry: the project must turn it off."""
    return {k: v for k, v in env.items() if k not in TELEMETRY_VARS and not k.startswith("PREFECT_API")}


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)  # the session we started: proc and its own children only
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)


def test_offline_env_turns_client_and_server_telemetry_off(tmp_path):
    code = textwrap.dedent("""
        import os
        from reconbench.flows import get_flow
        get_flow()
        from prefect.settings import get_current_settings
        from prefect._internal.analytics.enabled import is_telemetry_enabled
        print("SERVER", get_current_settings().server.analytics_enabled, "CLIENT", is_telemetry_enabled(),
              "CHILD", os.environ["DO_NOT_TRACK"], os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"])
    """)
    env = without_telemetry_vars(dict(os.environ)) | {"PREFECT_HOME": str(tmp_path), "PYTHONPATH": str(LIB)}
    env = {k: v for k, v in env.items() if k not in ("CI", "GITHUB_ACTIONS")}  # Prefect skips telemetry in CI
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert "SERVER False CLIENT False CHILD 1 false" in proc.stdout, proc.stdout + proc.stderr


def one_stage_repo(tmp_path: Path) -> Path:
    """A DVC repo whose only stage records the telemetry settings its environment carries."""
    root = tmp_path / "toy"
    root.mkdir()
    (root / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\n"
                                      "flow: {retries: 0, retry_delay_s: 0, deployment: toy-every-5s}\n")
    (root / "dvc.yaml").write_text(textwrap.dedent("""
        stages:
          record:
            cmd: env | grep -E '^(DO_NOT_TRACK|PREFECT_SERVER_ANALYTICS_ENABLED)=' | sort > telemetry.txt
            outs: [telemetry.txt]
    """))
    env = repo_env(root)
    subprocess.run(["git", "init", "-q"], cwd=root, check=True)
    subprocess.run(["dvc", "init", "-q"], cwd=root, check=True, env=env)
    return root


def api(url: str, path: str, body: dict | None = None):
    import httpx

    r = httpx.post(f"{url}{path}", json=body or {}, timeout=10) if body is not None else \
        httpx.get(f"{url}{path}", timeout=10)
    r.raise_for_status()
    return r.json()


@pytest.mark.slow
def test_serve_runs_a_scheduled_flow_on_a_real_server(tmp_path):
    import httpx

    root = one_stage_repo(tmp_path)
    port = free_port()
    url = f"http://127.0.0.1:{port}/api"
    base = repo_env(root) | {"PREFECT_HOME": str(tmp_path / "prefect"), "PYTHONPATH": str(LIB)}
    server_env = base | {"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1",
                         "PREFECT_SERVER_SERVICES_SCHEDULER_LOOP_SECONDS": "2"}
    server_log, serve_log = open(tmp_path / "server.log", "w"), open(tmp_path / "serve.log", "w")
    server = subprocess.Popen([str(Path(sys.executable).with_name("prefect")), "server", "start", "--host",
                               "127.0.0.1", "--port", str(port)], env=server_env, stdout=server_log,
                              stderr=subprocess.STDOUT, start_new_session=True)
    served = None
    try:
        deadline = time.time() + 120
        while True:
            try:
                if httpx.get(f"{url}/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert server.poll() is None and time.time() < deadline, (tmp_path / "server.log").read_text()[-3000:]
            time.sleep(1)
        print(f"server up after {time.time() - deadline + 120:.0f} s")
        serve_env = without_telemetry_vars(base) | {"PREFECT_API_URL": url, "PREFECT_RUNNER_POLL_FREQUENCY": "2"}
        served = subprocess.Popen([sys.executable, "-m", "reconbench.cli", "--root", str(root), "serve",
                                   "--interval", "5"], env=serve_env, stdout=serve_log, stderr=subprocess.STDOUT,
                                  start_new_session=True)
        deadline, done = time.time() + 150, []
        while not done:
            assert served.poll() is None, (tmp_path / "serve.log").read_text()[-3000:]
            assert time.time() < deadline, (tmp_path / "serve.log").read_text()[-3000:]
            time.sleep(2)
            runs = api(url, "/flow_runs/filter", {"sort": "EXPECTED_START_TIME_ASC", "limit": 50})
            done = [r for r in runs if r["state_type"] == "COMPLETED"]
        print(f"flow run completed after {time.time() - deadline + 150:.0f} s of serving")
        run = done[0]
        assert run["auto_scheduled"] is True  # created by the server's scheduler, not by hand
        deployment = api(url, f"/deployments/{run['deployment_id']}")
        assert deployment["name"] == "toy-every-5s" and deployment["id"] == run["deployment_id"]
        assert run["state_name"] == "Completed" and run["flow_id"] == deployment["flow_id"]
        assert deployment["schedules"][0]["schedule"]["interval"] == 5.0
        assert (root / "telemetry.txt").read_text() == "DO_NOT_TRACK=1\nPREFECT_SERVER_ANALYTICS_ENABLED=false\n"
        settings = api(url, "/admin/settings")
        assert settings["server"]["analytics_enabled"] is False
    finally:
        for proc in (served, server):
            if proc is not None:
                stop(proc)
        server_log.close()
        serve_log.close()
    assert "Failed to send telemetry" not in (tmp_path / "server.log").read_text()

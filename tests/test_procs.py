"""SIGTERM/SIGINT of `reconbench run` and of the Prefect flow stop the `dvc repro` child and the stage it runs
before the parent exits; no later stage starts (issue 9 item 6)."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from conftest import REPO, repo_env
from reconbench.procs import Interrupted, is_alive, run_group

SLOW = ("import os, pathlib, time; pathlib.Path('started.txt').write_text(str(os.getpid())); time.sleep(40); "
        "pathlib.Path('a.txt').write_text('a')")


@pytest.fixture
def toy(tmp_path) -> Path:
    """A DVC repo: stage `slow` (records its PID, sleeps 40 s) then stage `after` (depends on it)."""
    root = tmp_path / "toy"
    root.mkdir()
    (root / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\nflow: {retries: 1, retry_delay_s: 0}\n")
    (root / "dvc.yaml").write_text(textwrap.dedent(f"""
        stages:
          slow:
            cmd: python -c "{SLOW}"
            outs: [a.txt]
          after:
            cmd: echo ran > b.txt
            deps: [a.txt]
            outs: [b.txt]
    """))
    env = repo_env(root)
    subprocess.run(["git", "init", "-q"], cwd=root, check=True)
    subprocess.run(["dvc", "init", "-q"], cwd=root, check=True, env=env)
    return root


def env_for(root: Path) -> dict[str, str]:
    return repo_env(root) | {"PYTHONPATH": str(REPO / "lib")}  # the toy repo has no lib/: use this checkout's


def interrupt_when_started(proc: subprocess.Popen, root: Path, sig: int) -> int:
    """Send `sig` to `proc` once the stage has started; wait for `proc`; return the stage's PID."""
    deadline = time.monotonic() + 120
    while not (root / "started.txt").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the stage never started"
        time.sleep(0.1)
    stage_pid = int((root / "started.txt").read_text())
    proc.send_signal(sig)
    proc.wait(timeout=120)
    return stage_pid


def assert_stopped(root: Path, stage_pid: int) -> None:
    assert not is_alive(stage_pid), "the stage outlived the process that was signalled"
    time.sleep(2)
    assert not (root / "a.txt").exists() and not (root / "b.txt").exists()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_cli_run_stops_dvc_and_its_stage(toy, sig):
    proc = subprocess.Popen([sys.executable, "-m", "reconbench.cli", "--root", str(toy), "run"], cwd=toy,
                            env=env_for(toy), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stage_pid = interrupt_when_started(proc, toy, sig)
    out = proc.stdout.read()
    assert proc.returncode == 128 + sig, out
    assert f"{signal.Signals(sig).name}: forwarded to process group" in out
    assert_stopped(toy, stage_pid)


@pytest.mark.slow
def test_prefect_flow_stops_its_stage_and_does_not_retry(toy, tmp_path):
    script = ("import sys\nfrom reconbench.flows import get_flow\n"
              "get_flow()(root=sys.argv[1])\n")
    env = env_for(toy) | {"PREFECT_HOME": str(tmp_path / "prefect")}
    proc = subprocess.Popen([sys.executable, "-c", script, str(toy)], cwd=toy, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    stage_pid = interrupt_when_started(proc, toy, signal.SIGTERM)
    out = proc.stdout.read()
    assert proc.returncode == 128 + signal.SIGTERM, out[-3000:]
    assert_stopped(toy, stage_pid)
    assert out.count("Running stage 'slow'") == 1, out[-3000:]  # an interrupted stage is not retried


def test_run_group_kills_a_child_that_ignores_sigterm(tmp_path):
    """A group member that ignores the forwarded signal is killed after the grace period; the caller
    still gets Interrupted only after it is gone."""
    import threading

    code = ("import signal, time, os, pathlib; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
            f"pathlib.Path({str(tmp_path / 'pid')!r}).write_text(str(os.getpid())); time.sleep(60)")

    def term_when_started():
        while not (tmp_path / "pid").exists():
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)
    threading.Thread(target=term_when_started, daemon=True).start()
    t0 = time.monotonic()
    with pytest.raises(Interrupted) as e:
        run_group([sys.executable, "-c", code], grace_s=1.0)
    assert e.value.code == 128 + signal.SIGTERM and time.monotonic() - t0 < 30
    assert not is_alive(int((tmp_path / "pid").read_text()))
    assert signal.getsignal(signal.SIGTERM) is before  # the caller's handler is back


def test_run_group_returns_the_exit_code_and_streams_lines():
    lines = []
    rc = run_group([sys.executable, "-c", "print('one'); print('two'); raise SystemExit(3)"], on_line=lines.append)
    assert rc == 3 and lines == ["one", "two"]

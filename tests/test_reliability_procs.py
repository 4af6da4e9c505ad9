"""Issue 28, concurrency and signals: the run lock, the whole process tree ending with `reconbench run`
(SIGHUP, kill -9), bounded commands, per-command temp folders, and `serve` ending on SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest

from reconbench import cli
from reconbench.procs import is_alive, run_group

LIB = str(Path(__file__).resolve().parents[1] / "lib")


def _env(**extra) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": LIB, **extra}


def _wait_for(pred, timeout: float = 20.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.1)
    return pred()


def _pids(path: Path, n: int) -> list[int]:
    assert _wait_for(lambda: path.is_file() and len(path.read_text().split()) >= n, 30), "children did not start"
    return [int(x) for x in path.read_text().split()[:n]]


def _gone(pid: int) -> bool:
    return not is_alive(pid)


# A stand-in for `reconbench run` -> `dvc repro` -> stage: the driver calls run_group on a "dvc" that sets
# nothing itself and starts a "stage" that does what reconbench.pipeline.stage does (die_with_parent).
STAGE = textwrap.dedent("""
    import os, sys, time
    from reconbench.procs import die_with_parent
    die_with_parent()
    open(sys.argv[1], "a").write(f"{os.getpid()} ")
    time.sleep(120)
""")
DVC = textwrap.dedent("""
    import os, subprocess, sys, time
    open(sys.argv[1], "a").write(f"{os.getpid()} ")
    subprocess.Popen([sys.executable, "-c", sys.argv[2], sys.argv[1]])
    time.sleep(120)
""")
DRIVER = textwrap.dedent("""
    import sys
    from reconbench.procs import run_group
    sys.exit(run_group([sys.executable, "-c", sys.argv[2], sys.argv[1], sys.argv[3]], grace_s=5.0))
""")


def _start_tree(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    pidfile = tmp_path / "pids"
    driver = subprocess.Popen([sys.executable, "-c", DRIVER, str(pidfile), DVC, STAGE], env=_env(),
                              start_new_session=True, stderr=subprocess.PIPE, text=True)
    return driver, _pids(pidfile, 2)


def test_kill_9_of_the_run_ends_dvc_and_its_stage(tmp_path):
    driver, (dvc, stage) = _start_tree(tmp_path)
    try:
        os.kill(driver.pid, signal.SIGKILL)   # the run only: dvc is in its own process group
        driver.wait(10)
        assert _wait_for(lambda: _gone(dvc) and _gone(stage), 15), "dvc or its stage outlived the run"
    finally:
        for pid in (dvc, stage):
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)


def test_sighup_of_the_run_is_forwarded_and_the_tree_ends(tmp_path):
    driver, (dvc, stage) = _start_tree(tmp_path)
    try:
        os.killpg(driver.pid, signal.SIGHUP)   # a closed terminal: its (foreground) group gets SIGHUP
        rc = driver.wait(30)
        assert rc == 128 + signal.SIGHUP, (rc, driver.stderr.read())
        assert _wait_for(lambda: _gone(dvc) and _gone(stage), 15)
        assert "SIGHUP: forwarded" in driver.stderr.read()
    finally:
        for pid in (dvc, stage):
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)


def test_a_stage_unwinds_on_sighup(tmp_path):
    """pipeline.stage turns SIGHUP into an exit (so its MLflow run and temp files are cleaned up)."""
    root = tmp_path / "r"
    root.mkdir()
    (root / "params.yaml").write_text("profile: default\nseed: 0\nprofiles: {default: {}}\n")
    code = textwrap.dedent("""
        import os, signal, sys, time
        from reconbench.pipeline import stage
        with stage("demo", root=sys.argv[1]) as s:
            try:
                os.kill(os.getpid(), signal.SIGHUP)
                time.sleep(5)
            finally:
                print("unwound", flush=True)
    """)
    proc = subprocess.run([sys.executable, "-c", code, str(root)], capture_output=True, text=True, timeout=120,
                          env=_env(RECONBENCH_TRACKING="0"))
    assert proc.returncode == 128 + signal.SIGHUP and "unwound" in proc.stdout, proc.stderr[-2000:]


def test_run_group_timeout_stops_the_group_and_raises():
    from reconbench.procs import TimedOut

    t0 = time.monotonic()
    with pytest.raises(TimedOut, match="did not finish in 1 s"):
        run_group([sys.executable, "-c", "import time; time.sleep(60)"], timeout_s=1.0, grace_s=2.0)
    assert time.monotonic() - t0 < 10


def test_run_lock_refuses_a_second_holder_and_is_reentrant(tmp_path):
    from reconbench.procs import Busy, run_lock

    (tmp_path / ".dvc").mkdir()   # the holder is described in .dvc/tmp/
    code = textwrap.dedent("""
        import sys, time
        from reconbench.procs import run_lock
        with run_lock(sys.argv[1], "reconbench run"):
            print("locked", flush=True)
            time.sleep(60)
    """)
    holder = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], env=_env(), stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(Busy, match=rf"`reconbench run` \(pid {holder.pid}"):
            with run_lock(tmp_path):
                pass
    finally:
        holder.kill()
        holder.wait()
    with run_lock(tmp_path):          # released by the holder's death (even kill -9)
        with run_lock(tmp_path):      # re-entrant in one process (cmd_run -> the Prefect flow)
            pass
    assert not (tmp_path / ".dvc" / "tmp" / "reconbench-run.lock").exists()
    plain = tmp_path / "plain"        # without .dvc/: the lock writes nothing at all
    plain.mkdir()
    with run_lock(plain):
        assert list(plain.iterdir()) == []


def _repo(tmp_path: Path) -> Path:
    from test_cli import make_repo

    root = make_repo(tmp_path, "default")
    (root / ".dvc" / "tmp").mkdir(parents=True)
    return root


def test_a_second_run_with_another_profile_is_refused_before_params_change(tmp_path, capsys):
    """The issue's case: `reconbench run --profile default` while a tiny run goes used to rewrite the profile
    line before DVC refused it."""
    root = _repo(tmp_path)
    (root / "params.yaml").write_text((root / "params.yaml").read_text().replace("profile: default", "profile: tiny"))
    before = (root / "params.yaml").read_bytes()
    code = "import sys, time\nfrom reconbench.procs import run_lock\nwith run_lock(sys.argv[1]):\n" \
           "    print('locked', flush=True); time.sleep(60)\n"
    holder = subprocess.Popen([sys.executable, "-c", code, str(root)], env=_env(), stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        rc = cli.main(["--root", str(root), "run", "--profile", "default"])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "is running in this checkout" in err, err
        assert (root / "params.yaml").read_bytes() == before
    finally:
        holder.kill()
        holder.wait()


def test_a_profile_switch_is_refused_while_dvc_holds_its_lock(tmp_path, capsys):
    """A plain `dvc repro` (not through reconbench) holds .dvc/tmp/lock: no profile switch under it."""
    import fcntl

    root = _repo(tmp_path)
    before = (root / "params.yaml").read_bytes()
    with open(root / ".dvc" / "tmp" / "lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)   # what DVC's zc.lockfile does
        code = "import sys\nfrom reconbench import cli\nsys.exit(cli.main(['--root', sys.argv[1], 'run', " \
               "'--profile', 'tiny']))\n"
        proc = subprocess.run([sys.executable, "-c", code, str(root)], env=_env(), capture_output=True, text=True,
                              timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "holds the repo lock" in proc.stderr, proc.stderr
    assert (root / "params.yaml").read_bytes() == before


# --------------------------------------------------------------------------- temp folders

def test_every_command_gets_a_temp_folder_that_is_removed_and_stale_ones_are_swept(tmp_path, monkeypatch, capsys):
    from reconbench import atomic

    base = tmp_path / "tmp"
    base.mkdir()
    monkeypatch.setenv("TMPDIR", str(base))
    monkeypatch.setattr(tempfile, "tempdir", None)
    # torch leaves its default inductor folder in os.environ once inductor ran (in an earlier test, say)
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", "/tmp/torchinductor_someone")
    # what a `reconbench ingest` killed during its reader check leaves: its folder, tagged with a dead process
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = base / f".reconbench-cmd-ingest.tmp.{int(dead.stdout)}-1.abc123"
    (stale / "reconbench-ingest-check-x").mkdir(parents=True)
    keep = base / "someone-elses"
    keep.mkdir()
    seen = {}

    def fake(args):
        seen["tmpdir"] = os.environ["TMPDIR"]
        seen["gettempdir"] = tempfile.gettempdir()
        seen["inductor"] = os.environ["TORCHINDUCTOR_CACHE_DIR"]
        return 0

    root = _repo(tmp_path)
    monkeypatch.setattr(cli, "cmd_stages", fake)
    assert cli.main(["--root", str(root), "stages"]) == 0
    assert not stale.exists() and keep.is_dir()
    assert Path(seen["tmpdir"]).parent == base and seen["gettempdir"] == seen["tmpdir"]
    assert seen["inductor"].startswith(seen["tmpdir"])
    assert not Path(seen["tmpdir"]).exists()            # removed when the command ended
    assert os.environ["TMPDIR"] == str(base)            # and the environment restored
    assert sorted(p.name for p in base.iterdir()) == ["someone-elses"]
    assert atomic.sweep_tmp(base) == []


def test_the_ingest_reader_check_works_inside_the_commands_temp_folder(tmp_path, monkeypatch):
    """kill -9 during the reader check left $TMPDIR/reconbench-ingest-check-* behind: it now lives inside
    the command's own folder, which the next command sweeps."""
    from test_cli import make_repo, photo_folder

    base = tmp_path / "tmp"
    base.mkdir()
    monkeypatch.setenv("TMPDIR", str(base))
    monkeypatch.setattr(tempfile, "tempdir", None)
    root = make_repo(tmp_path)
    photos = photo_folder(tmp_path / "photos")
    seen = []
    import reconbench.ingest as ingest_pkg

    real = ingest_pkg.get_reader

    def spy(kind):
        fn = real(kind)

        def wrapped(src, scenes_root, ctx):
            seen.append(Path(scenes_root))
            return fn(src, scenes_root, ctx)
        return wrapped

    monkeypatch.setattr(ingest_pkg, "get_reader", spy)
    assert cli.main(["--root", str(root), "ingest", str(photos), "--no-run"]) == 0
    [check] = seen
    assert check.parent.parent == base and check.parent.name.startswith(".reconbench-cmd-ingest.tmp.")
    assert list(base.iterdir()) == []


def test_a_stage_points_tmpdir_pycolmap_and_torch_at_its_own_folder(tmp_path, monkeypatch):
    base = tmp_path / "tmp"
    base.mkdir()
    root = tmp_path / "r"
    root.mkdir()
    (root / "params.yaml").write_text("profile: default\nseed: 0\nprofiles: {default: {}}\n")
    code = textwrap.dedent("""
        import os, sys, tempfile
        from reconbench.pipeline import stage
        with stage("demo", root=sys.argv[1]) as s:
            print(os.environ["TMPDIR"], tempfile.gettempdir(), os.environ["TORCHINDUCTOR_CACHE_DIR"])
            open(os.path.join(tempfile.gettempdir(), "colmap.INFO"), "w").write("x")
    """)
    proc = subprocess.run([sys.executable, "-c", code, str(root)], capture_output=True, text=True, timeout=120,
                          env=_env(TMPDIR=str(base), RECONBENCH_TRACKING="0"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    env_tmp, gettmp, inductor = proc.stdout.split()
    assert env_tmp == gettmp and Path(env_tmp).parent == base and inductor.startswith(env_tmp)
    assert list(base.iterdir()) == []


def test_sfm_sends_pycolmap_logs_to_the_temp_folder(tmp_path, monkeypatch):
    import pycolmap

    from reconbench.poses import sfm

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    old = pycolmap.logging.log_dir
    try:
        with pytest.raises(Exception):
            sfm.run_sfm(tmp_path / "nothing", [], tmp_path / "work", None)
        assert pycolmap.logging.log_dir == str(tmp_path)
    finally:
        pycolmap.logging.log_dir = old


# --------------------------------------------------------------------------- serve

def test_serve_ends_on_sigterm_even_when_prefects_shutdown_hangs(tmp_path):
    """Prefect's runner stops gracefully on SIGTERM, talking to its server; when that server stops at the same
    moment the shutdown hung (SIGKILL was needed). The stop guard ends the process after its grace period."""
    code = textwrap.dedent("""
        import logging, signal, time
        from prefect.runner import Runner
        from reconbench.flows import stop_guard

        with stop_guard(grace_s=1.0):
            r = Runner.__new__(Runner)               # a started runner whose shutdown never completes
            r.started, r.stopping, r._loop = True, False, object()
            r._logger = logging.getLogger("runner")
            r.execute_in_background = lambda *a, **k: None
            signal.signal(signal.SIGTERM, r.handle_sigterm)
            print("serving", flush=True)
            time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], env=_env(PREFECT_HOME=str(tmp_path / "prefect")),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "serving", proc.stderr.read()
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(30)
        assert rc == 128 + signal.SIGTERM and time.monotonic() - t0 < 15
        assert "did not stop within 1 s of SIGTERM" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()

import pytest

from reconbench.atomic import atomic_dir, atomic_path, write_json


def test_atomic_path_keeps_old_file_on_crash(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("good")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert target.read_text() == "good"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]  # no temp file left behind


def test_atomic_dir_replaces_only_on_success(tmp_path):
    target = tmp_path / "scenes"
    target.mkdir()
    (target / "a").write_text("old")
    with pytest.raises(ValueError):
        with atomic_dir(target) as tmp:
            (tmp / "b").write_text("new")
            raise ValueError("crash")
    assert sorted(p.name for p in target.iterdir()) == ["a"]
    with atomic_dir(target) as tmp:
        (tmp / "b").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["b"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenes"]


def test_write_json_nan_becomes_null(tmp_path):
    write_json(tmp_path / "m.json", {"a": float("nan"), "b": 1.5})
    assert (tmp_path / "m.json").read_text().replace(" ", "").replace("\n", "") == '{"a":null,"b":1.5}'


def _dead_writer(tmp_path):
    """A process that has exited: (pid, start time) as a temp name records them."""
    import subprocess
    import sys

    from reconbench.procs import start_time

    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    start = start_time(proc.pid)
    proc.kill()
    proc.wait()
    return proc.pid, start


def test_temp_paths_carry_the_writers_pid(tmp_path):
    import os

    from reconbench.procs import process_tag

    with atomic_path(tmp_path / "m.json") as tmp:
        assert tmp.name.startswith(f".m.json.tmp.{process_tag()}.") and tmp.suffix == ".json"
    with atomic_dir(tmp_path / "scenes") as tmp:
        assert tmp.name.startswith(f".scenes.tmp.{os.getpid()}-")


def test_killed_writer_temps_are_swept_live_ones_kept(tmp_path):
    """kill -9 inside atomic_dir/atomic_path leaves PID-named temps; sweep_stale removes exactly those of dead
    writers (beside an output and deep inside an output folder), keeps a live writer's, and moves a `.old.`
    swapped-out folder back when the crash fell between the two renames."""
    import os
    import signal
    import subprocess
    import sys

    from reconbench.atomic import sweep_stale
    from reconbench.procs import process_tag

    scenes, models = tmp_path / "data" / "scenes", tmp_path / "data" / "models"
    (models / "run_a").mkdir(parents=True)
    (models / "run_a" / "last.pt").write_text("good checkpoint")
    script = ("import sys, time\nfrom pathlib import Path\nfrom reconbench.atomic import atomic_dir, atomic_path\n"
              "with atomic_dir(Path(sys.argv[1])) as d, atomic_path(Path(sys.argv[2]) / 'last.pt') as f:\n"
              "    (d / 'half.png').write_bytes(b'x' * 1000); f.write_text('half')\n"
              "    print('writing', flush=True); time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", script, str(scenes), str(models / "run_a")],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    left = sorted(p.name for p in (tmp_path / "data").iterdir()) + sorted(p.name for p in (models / "run_a").iterdir())
    assert any(n.startswith(f".scenes.tmp.{proc.pid}-") for n in left), left
    assert any(n.startswith(f".last.pt.tmp.{proc.pid}-") for n in left), left
    live = tmp_path / "data" / f".scenes.tmp.{process_tag()}.live"  # a concurrent writer (this process)
    live.mkdir()
    pid, start = _dead_writer(tmp_path)
    (tmp_path / "data" / "poses").mkdir()
    (tmp_path / "data" / f".poses.old.{pid}-{start}").mkdir()  # crash between `target -> old` and `tmp -> target`
    (tmp_path / "data" / f".poses.old.{pid}-{start}" / "cameras.parquet").write_text("last good")
    (tmp_path / "data" / "poses").rmdir()

    removed = sweep_stale([scenes, models, tmp_path / "data" / "poses"])
    assert len(removed) == 2
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == [live.name, "models", "poses"]
    assert (tmp_path / "data" / "poses" / "cameras.parquet").read_text() == "last good"
    assert [p.name for p in (models / "run_a").iterdir()] == ["last.pt"]
    assert (models / "run_a" / "last.pt").read_text() == "good checkpoint"


def test_pid_reuse_counts_as_gone(tmp_path):
    """A temp whose PID is alive but belongs to a process started at another time is stale."""
    import os

    from reconbench.atomic import stale_writer
    from reconbench.procs import start_time

    me = start_time(os.getpid())
    assert stale_writer(f".x.tmp.{os.getpid()}-{me}.abc") is None
    assert stale_writer(f".x.tmp.{os.getpid()}-{me - 3600}.abc") == ("x", "tmp")
    assert stale_writer(".x.tmp.nopid") is None and stale_writer("x") is None


def test_stage_start_sweeps_only_its_own_outputs(tmp_path, monkeypatch):
    """`pipeline.stage("train@mvs")` removes dead writers' temps of its dvc.yaml outs (foreach expanded),
    not those of another stage's outputs."""
    from reconbench.pipeline import stage, stage_outs

    (tmp_path / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\n")
    (tmp_path / "dvc.yaml").write_text(
        "stages:\n  train:\n    foreach: [mvs, volumetric]\n    do:\n      cmd: x\n"
        "      outs:\n        - data/models/${item}:\n            persist: true\n"
        "      metrics:\n        - reports/m/${item}.json\n"
        "  ingest:\n    cmd: y\n    outs: [data/scenes]\n")
    assert stage_outs(tmp_path, "train@mvs") == [tmp_path / "data/models/mvs", tmp_path / "reports/m/mvs.json"]
    assert stage_outs(tmp_path, "ingest") == [tmp_path / "data/scenes"] and stage_outs(tmp_path, "nope") == []
    pid, start = _dead_writer(tmp_path)
    data = tmp_path / "data"
    (data / "models" / "mvs" / "run1").mkdir(parents=True)
    stale = [data / "models" / f".mvs.tmp.{pid}-{start}.ab", data / "models" / "mvs" / "run1" /
             f".last.pt.tmp.{pid}-{start}.cd.pt", tmp_path / "reports" / "m" / f".mvs.json.tmp.{pid}-{start}.ef.json"]
    others = [data / f".scenes.tmp.{pid}-{start}.gh", data / "models" / f".volumetric.tmp.{pid}-{start}.ij"]
    for p in stale + others:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("half")
    monkeypatch.setenv("RECONBENCH_TRACKING", "0")
    with stage("train@mvs", root=tmp_path):
        assert [p for p in stale if p.exists()] == []
    assert all(p.exists() for p in others)

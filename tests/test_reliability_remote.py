"""Issue 28: remotes checked on `remote add`, `pull` bounded with one summary line; relative paths in outputs."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import pytest

from reconbench import cli
from reconbench.multi import MultiError

DVC = str(Path(sys.executable).with_name("dvc"))


def _dvc_repo(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    subprocess.run(["git", "init", "-q"], cwd=path, check=True)
    subprocess.run([DVC, "init", "-q"], cwd=path, check=True)
    for f in ("params.yaml", "dvc.yaml"):
        (path / f).write_text((Path(__file__).resolve().parents[1] / f).read_text())
    return path


def _one_line(rc, err, *needles):
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, (rc, err)
    for n in needles:
        assert n in err, err


@pytest.mark.parametrize("url, needle", [
    ("http://dvc-store.invalid/x", "does not answer within 5 s"),
    ("file:///etc", "holds other files and is not a DVC store"),
    ("/nonexistent/dvc-store", "does not exist; create it first (mkdir -p /nonexistent/dvc-store)"),
    ("ftp://host/x", "unknown scheme ftp://"),
])
def test_remote_add_refuses_unusable_urls_in_one_line(tmp_path, capsys, url, needle):
    root = _dvc_repo(tmp_path / "r")
    before = (root / ".dvc" / "config").read_bytes()
    rc = cli.main(["--root", str(root), "remote", "add", url])
    _one_line(rc, capsys.readouterr().err, needle)
    assert (root / ".dvc" / "config").read_bytes() == before


@pytest.mark.skipif(importlib.util.find_spec("dvc_gs") is not None, reason="dvc-gs is installed here")
def test_remote_add_refuses_a_scheme_without_its_plugin(tmp_path, capsys):
    root = _dvc_repo(tmp_path / "r")
    rc = cli.main(["--root", str(root), "remote", "add", "gs://bucket/prefix"])
    _one_line(rc, capsys.readouterr().err, "needs the DVC plugin dvc-gs", "pip install dvc-gs")


def test_remote_add_accepts_an_empty_or_dvc_folder(tmp_path):
    from reconbench.multi import check_remote_url

    empty = tmp_path / "store"
    empty.mkdir()
    assert check_remote_url(str(empty)) == str(empty)
    assert check_remote_url(empty.as_uri()) == str(empty)
    (empty / "files" / "md5" / "ab").mkdir(parents=True)
    assert check_remote_url(str(empty)) == str(empty)
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(MultiError, match="is not a folder"):
        check_remote_url(str(tmp_path / "file.txt"))


class _Silent(BaseHTTPRequestHandler):
    def do_HEAD(self):  # noqa: N802
        self.send_response(200)
        self.end_headers()

    def log_message(self, *a):  # noqa: D401
        pass


def test_remote_add_accepts_an_http_server_that_answers():
    from reconbench.multi import check_remote_url

    server = HTTPServer(("127.0.0.1", 0), _Silent)
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        url = f"http://127.0.0.1:{server.server_port}/store"
        assert check_remote_url(url) == url
    finally:
        server.shutdown()


def test_pull_from_a_vanished_folder_is_one_line_not_one_per_file(tmp_path, capsys):
    """The issue's case: a missing remote folder printed 70 lines, one per file."""
    root = _dvc_repo(tmp_path / "r")
    store = tmp_path / "store"
    store.mkdir()
    assert cli.main(["--root", str(root), "remote", "add", str(store)]) == 0
    store.rmdir()
    capsys.readouterr()
    rc = cli.main(["--root", str(root), "pull"])
    _one_line(rc, capsys.readouterr().err, f"remote folder {store} does not exist")


def test_pull_from_a_hanging_http_remote_is_bounded(tmp_path, capsys):
    """An http remote that accepts connections and never answers: `pull` used to hang > 120 s silently."""
    import socket

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(16)   # accepts (the kernel does) but never answers
    try:
        root = _dvc_repo(tmp_path / "r")
        url = f"http://127.0.0.1:{sock.getsockname()[1]}/store"
        subprocess.run([DVC, "remote", "add", "-d", "storage", url], cwd=root, check=True, capture_output=True)
        t0 = time.monotonic()
        rc = cli.main(["--root", str(root), "pull"])
        err = capsys.readouterr().err
        _one_line(rc, err, "does not answer within 5 s")
        assert time.monotonic() - t0 < 30
    finally:
        sock.close()


def test_pull_timeout_stops_dvc_with_one_line(tmp_path, monkeypatch, capsys):
    import reconbench.multi as multi

    root = _dvc_repo(tmp_path / "r")
    store = tmp_path / "store"
    store.mkdir()
    assert cli.main(["--root", str(root), "remote", "add", str(store)]) == 0
    slow = tmp_path / "slowdvc"
    slow.write_text(f"#!{sys.executable}\nimport time\nfor i in range(100):\n    print('md5: x', i, flush=True)\n"
                    f"time.sleep(60)\n")
    slow.chmod(0o755)
    monkeypatch.setattr(multi, "dvc_bin", lambda: str(slow))
    capsys.readouterr()
    t0 = time.monotonic()
    rc = cli.main(["--root", str(root), "pull", "--timeout", "2"])
    out, err = capsys.readouterr()
    _one_line(rc, err, "did not finish in 2 s and was stopped", "longer --timeout")
    assert time.monotonic() - t0 < 20 and "md5: x" not in out   # not one line per file


# --------------------------------------------------------------------------- outputs the same in every clone

def _no_abs(blob: bytes, *roots: Path) -> None:
    for r in roots:
        assert str(r).encode() not in blob and str(r.resolve()).encode() not in blob, f"{r} is in the output"


def test_the_volumetric_manifest_holds_repo_relative_paths(tmp_path):
    import pandas as pd
    from test_volumetric_data import build_tiny, tiny_cfg

    root = tmp_path / "clone"
    ctx = build_tiny(root, tiny_cfg(scan={"enabled": False}))
    man = pd.read_parquet(ctx.dataset / "manifest.parquet")
    assert all(m.startswith("data/scenes/trees_") and m.endswith("/geometry/leafy.ply") for m in man["mesh"])
    assert all((root / m).is_file() for m in man["mesh"])
    _no_abs((ctx.dataset / "manifest.parquet").read_bytes(), root)


def test_the_mvs_summary_holds_repo_relative_paths(tmp_path):
    from test_mvs_data import TINY, tiny_cfg
    from types import SimpleNamespace

    from reconbench.families import StageContext
    from reconbench.families.mvs import dataset
    from reconbench.synthetic import tabletop

    root = tmp_path / "clone"
    tabletop.ingest(SimpleNamespace(name="tt", options=dict(TINY)), root / "data" / "scenes", SimpleNamespace(seed=0))
    ctx = StageContext(root=root, family="mvs")
    summary = dataset.build(tiny_cfg(real_scenes=["fountain_p11"]), ctx)   # not ingested: skipped, naming the folder
    text = (ctx.dataset / "summary.json").read_text()
    assert "not in data/scenes; skipped" in text and any("data/scenes" in s for s in summary["skipped"])
    _no_abs(text.encode(), root)


def test_pull_that_works_prints_one_summary_line(tmp_path, capsys):
    root = _dvc_repo(tmp_path / "r")
    (root / "dvc.yaml").write_text("stages: {}\n")
    (root / "a.txt").write_text("hello\n")
    subprocess.run([DVC, "add", "-q", "a.txt"], cwd=root, check=True)
    store = tmp_path / "store"
    store.mkdir()
    assert cli.main(["--root", str(root), "remote", "add", str(store)]) == 0
    subprocess.run([DVC, "push", "-q"], cwd=root, check=True)
    import shutil

    shutil.rmtree(root / ".dvc" / "cache")
    (root / "a.txt").unlink()
    capsys.readouterr()
    assert cli.main(["--root", str(root), "pull"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 2 and out[-1].startswith("[reconbench] pulled from 'storage': ") and "fetched" in out[-1], out
    assert (root / "a.txt").read_text() == "hello\n"


def test_pull_with_files_missing_on_the_remote_is_one_summary_line(tmp_path, capsys):
    root = _dvc_repo(tmp_path / "r")
    (root / "dvc.yaml").write_text("stages: {}\n")
    for i in range(5):
        (root / f"f{i}.txt").write_text(f"{i}\n")
        subprocess.run([DVC, "add", "-q", f"f{i}.txt"], cwd=root, check=True)
    store = tmp_path / "store"
    store.mkdir()
    assert cli.main(["--root", str(root), "remote", "add", str(store)]) == 0   # never pushed
    import shutil

    shutil.rmtree(root / ".dvc" / "cache")
    for i in range(5):
        (root / f"f{i}.txt").unlink()
    capsys.readouterr()
    rc = cli.main(["--root", str(root), "pull"])
    _one_line(rc, capsys.readouterr().err, "5 file(s) are missing on the remote", "dvc push")

import pytest

from reconbench import cli, config
from reconbench.config import ConfigError

PARAMS = """\
# comment kept
profile: default
ingest:
  max_image_size: 1600
  sources:
    - {name: ring, kind: synthetic_ring}
profiles:
  default: {}
  tiny: {}
"""


def test_set_profile_rewrites_only_the_profile_line(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text(PARAMS)
    config.set_profile(p, "tiny")
    assert p.read_text() == PARAMS.replace("profile: default", "profile: tiny")
    with pytest.raises(ConfigError, match=r"valid: \['default', 'tiny'\]"):
        config.set_profile(p, "huge")


def test_add_source_keeps_comments_and_refuses_duplicates(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text(PARAMS)
    config.add_source(p, "desk", "images", "/data/desk")
    text = p.read_text()
    assert "# comment kept" in text and "name: desk" in text and "kind: images" in text
    import yaml

    assert [s["name"] for s in yaml.safe_load(text)["ingest"]["sources"]] == ["ring", "desk"]
    with pytest.raises(ConfigError, match="already"):
        config.add_source(p, "desk", "images", "/data/desk")


# ----------------------------------------------------------------------------- user errors and `ingest`

import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

REPO_PARAMS = """\
# reconbench params for CLI tests; this comment and the wrapping below must survive an ingest
profile: {profile}
seed: 0
families: []
ingest:
  max_image_size: 64
  sources:
    - {{name: ring, kind: synthetic_ring,
       options: {{n_views: 3, width: 32, height: 24}}}}
    - name: long
      kind: synthetic_ring
      options: {{n_views: 3, width: 32,
                height: 24}}

flow: {{retries: 0}}
profiles:
  default:
    ingest: {{}}
  tiny:
    ingest:
      sources:
        - {{name: ring, kind: synthetic_ring, options: {{n_views: 3}}}}   # tiny ring
    flow: {{}}
"""


def make_repo(tmp_path: Path, profile: str = "default") -> Path:
    root = tmp_path / "repo"
    root.mkdir()
    (root / "params.yaml").write_text(REPO_PARAMS.format(profile=profile))
    (root / "dvc.yaml").write_text("stages: {}\n")
    return root


def photo_folder(path: Path, n: int = 3) -> Path:
    path.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        Image.fromarray(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)).save(path / f"img{i}.png")
    return path


def run_cli(argv, capsys) -> tuple[int, str, str]:
    try:
        rc = cli.main(argv)
    except SystemExit as e:  # argparse
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err, *needles):
    lines = err.strip().splitlines()
    assert rc != 0 and len(lines) == 1, (rc, err)
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err


@pytest.mark.parametrize("profile, key", [("default", "ingest.sources"), ("tiny", "profiles.tiny.ingest.sources")])
def test_ingest_adds_one_line_where_the_active_profile_reads_sources(tmp_path, capsys, profile, key):
    import difflib

    import yaml

    from reconbench.config import load_raw, resolve

    root = make_repo(tmp_path, profile)
    before = (root / "params.yaml").read_text()
    photos = photo_folder(tmp_path / "my photos")
    rc, out, err = run_cli(["--root", str(root), "ingest", str(photos), "--no-run"], capsys)
    assert rc == 0, err
    after = (root / "params.yaml").read_text()
    diff = [d for d in difflib.unified_diff(before.splitlines(), after.splitlines(), lineterm="", n=0)
            if d[:1] in "+-" and not d.startswith(("+++", "---"))]
    assert len(diff) == 1 and diff[0].startswith("+") and "name: my_photos" in diff[0], diff
    assert key in out
    sources = resolve(load_raw(root / "params.yaml"))["ingest"]["sources"]
    # a capture no family reads: adding it re-runs no family stage (scene_views)
    assert sources[-1] == {"name": "my_photos", "kind": "images", "path": "../my photos", "benchmark": False}
    # the active list gained it, nothing else did
    raw = yaml.safe_load(after)
    other = raw["profiles"]["tiny"]["ingest"]["sources"] if profile == "default" else raw["ingest"]["sources"]
    assert "my_photos" not in [s["name"] for s in other]


@pytest.mark.parametrize("make_input, args, needle", [
    (lambda t: t / "missing", [], "does not exist"),
    (lambda t: (t / "empty").mkdir() or t / "empty", [], "no known layout"),
    (lambda t: (t / "txt").mkdir() or [(t / "txt" / f"{i}.txt").write_text("x") for i in range(3)] and t / "txt",
     [], "no known layout"),
    (lambda t: (t / "fake").mkdir() or [(t / "fake" / f"{i}.jpg").write_text("not a jpeg") for i in range(3)]
     and t / "fake", [], "cannot read image"),
    (lambda t: photo_folder(t / "p1"), ["--kind", "foo"], "valid kinds"),
    (lambda t: photo_folder(t / "p2"), ["--kind", "strecha"], "not a Strecha folder"),
    (lambda t: photo_folder(t / "p3"), ["--name", "../../etc"], "not allowed"),
    (lambda t: photo_folder(t / "p4"), ["--name", "ring"], "already"),
    (lambda t: photo_folder(t / "p5", n=2), [], "need at least 3"),
])
def test_ingest_bad_input_is_one_line_and_leaves_params_byte_identical(tmp_path, capsys, make_input, args, needle):
    root = make_repo(tmp_path)
    before = (root / "params.yaml").read_bytes()
    target = make_input(tmp_path)
    rc, out, err = run_cli(["--root", str(root), "ingest", str(target), "--no-run", *args], capsys)
    assert_one_line_error(rc, err, needle)
    assert (root / "params.yaml").read_bytes() == before
    assert not (root / "data").exists() and not (tmp_path / "etc").exists()


@pytest.mark.parametrize("replacement", ["      sources: [{name: ring, kind: synthetic_ring}]\n",
                                         "      sources: *base\n"])
def test_ingest_refuses_a_sources_list_it_cannot_edit_line_by_line(tmp_path, capsys, replacement):
    root = make_repo(tmp_path)
    text = REPO_PARAMS.format(profile="tiny").replace("  sources:\n", "  sources: &base\n", 1)
    (root / "params.yaml").write_text(text.replace(
        "      sources:\n        - {name: ring, kind: synthetic_ring, options: {n_views: 3}}   # tiny ring\n",
        replacement))
    before = (root / "params.yaml").read_bytes()
    rc, out, err = run_cli(["--root", str(root), "ingest", str(photo_folder(tmp_path / "p")), "--no-run"], capsys)
    assert_one_line_error(rc, err, "profiles.tiny.ingest.sources", "by hand")
    assert (root / "params.yaml").read_bytes() == before


@pytest.mark.parametrize("argv, needle", [
    (["run", "--profile", "huge"], "valid"),
    (["run", "--bogus"], "unrecognized arguments"),
    (["serve", "--interval", "-5"], "positive"),
    (["serve", "--interval", "soon"], "invalid float"),
    (["serve", "--cron", "every day"], "cron"),
    (["stages", "extra"], "unrecognized arguments"),
    (["ui", "--bogus"], "unrecognized arguments"),
    (["frobnicate"], "invalid choice"),
    (["ingest"], "required"),
    (["remote"], "required"),
    (["remote", "add", "/x", "--name", "a b"], "not a valid name"),
    (["deploy"], "required"),
    (["deploy", "--pool", "lab; rm"], "not a valid name"),
    (["worker", "--pool", "lab", "--limit", "many"], "invalid int"),
    (["tracking-server", "--db", "mlflow.db", "--artifacts", "a"], "database URI"),
    (["tracking-server", "--db", "sqlite:///m.db", "--artifacts", "a", "--port", "0"], "not a TCP port"),
])
def test_every_subcommand_reports_a_bad_argument_in_one_line(tmp_path, capsys, argv, needle):
    root = make_repo(tmp_path)
    before = (root / "params.yaml").read_bytes()
    rc, out, err = run_cli(["--root", str(root), *argv], capsys)
    assert_one_line_error(rc, err, needle)
    assert (root / "params.yaml").read_bytes() == before


def test_a_bad_root_or_misspelt_section_is_one_line(tmp_path, capsys):
    rc, out, err = run_cli(["--root", str(tmp_path / "nowhere"), "stages"], capsys)
    assert_one_line_error(rc, err, "not a reconbench checkout")
    root = make_repo(tmp_path)
    (root / "dvc.yaml").write_text("stages:\n  a: {cmd: [unclosed\n")
    rc, out, err = run_cli(["--root", str(root), "stages"], capsys)
    assert_one_line_error(rc, err, "dvc.yaml")
    (root / "dvc.yaml").write_text("stages: {}\n")
    (root / "params.yaml").write_text(REPO_PARAMS.format(profile="default") + "volumetirc: {}\n")
    for argv in (["run"], ["ingest", str(photo_folder(tmp_path / "p")), "--no-run"]):
        rc, out, err = run_cli(["--root", str(root), *argv], capsys)
        assert_one_line_error(rc, err, "volumetirc", "known sections", "registered families")


def test_serve_without_a_prefect_server_exits_nonzero_with_the_command(tmp_path):
    """In a subprocess: Prefect reads PREFECT_API_URL when it is first imported."""
    import os

    root = make_repo(tmp_path)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_API")}
    env |= {"PREFECT_HOME": str(tmp_path / "prefect"), "PYTHONPATH": str(Path(cli.__file__).parents[1])}
    proc = subprocess.run([sys.executable, "-m", "reconbench.cli", "--root", str(root), "serve", "--interval", "5"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert_one_line_error(proc.returncode, proc.stderr, "no Prefect server", "prefect server start --host 127.0.0.1",
                          "PREFECT_API_URL=")
    assert "served" not in proc.stdout.lower()


@pytest.mark.parametrize("profile", ["default", "tiny", "large"])
def test_the_repo_params_gain_exactly_one_line_in_every_profile(tmp_path, profile):
    """On the repo's own params.yaml + profiles/: the file the active profile reads its sources from (its
    profile file when it overrides them) gains one line; every other file stays byte-identical."""
    import re
    import shutil

    from reconbench.config import DEFAULT_PARAMS, load_raw, resolve

    params = tmp_path / "params.yaml"
    params.write_text(re.sub(r"(?m)^profile:\s*\S+", f"profile: {profile}", DEFAULT_PARAMS.read_text(), count=1))
    shutil.copytree(DEFAULT_PARAMS.parent / "profiles", tmp_path / "profiles")
    files = [params, *sorted((tmp_path / "profiles").glob("*.yaml"))]
    before = {f: f.read_text() for f in files}
    old_sources = resolve(load_raw(params))["ingest"]["sources"]
    entry = {"name": "desk", "kind": "images", "path": "../shared/my desk: photos"}
    edited = config.add_source(params, entry["name"], entry["kind"], entry["path"])
    assert edited == (tmp_path / "profiles" / f"{profile}.yaml" if profile != "default" else params)
    for f in files:
        old_lines, new_lines = before[f].splitlines(keepends=True), f.read_text().splitlines(keepends=True)
        if f != edited:
            assert new_lines == old_lines, f
            continue
        assert len(new_lines) == len(old_lines) + 1
        [at] = [i for i, line in enumerate(new_lines) if "name: desk" in line]
        assert new_lines[:at] + new_lines[at + 1:] == old_lines
    assert resolve(load_raw(params))["ingest"]["sources"] == old_sources + [entry]


def test_ingest_prints_failed_and_exits_nonzero_for_a_failed_new_scene(tmp_path, monkeypatch, capsys):
    """`reconbench ingest`: the new scene is judged on its own, even when the poses stage passed."""
    import json

    (tmp_path / "params.yaml").write_text(PARAMS)
    (tmp_path / "dvc.yaml").write_text("stages: {}\n")
    (tmp_path / "ring16").mkdir()
    (tmp_path / "ring16" / "a.png").write_bytes(b"")
    scenes = {"ring": {"status": "ok", "num_registered": 24, "num_images": 24},
              "ring16": {"status": "failed", "num_registered": 6, "num_images": 16, "reason": "only 6/16 registered"}}

    def fake_repro(cmd, cwd, env):  # what the poses stage leaves behind
        (tmp_path / "reports" / "metrics").mkdir(parents=True, exist_ok=True)
        (tmp_path / "reports" / "metrics" / "poses.json").write_text(json.dumps({"scenes": scenes}))
        return 0

    import reconbench.procs

    monkeypatch.setattr(reconbench.procs, "run_group", fake_repro)
    monkeypatch.setattr(cli, "check_source", lambda entry, root: ["ring16"])   # the reader check is tested above
    rc = cli.main(["--root", str(tmp_path), "ingest", str(tmp_path / "ring16"), "--kind", "images"])
    err = capsys.readouterr().err
    assert rc == 1 and "FAILED: ring16 registered 6/16 (only 6/16 registered)" in err
    scenes["ring16"] = dict(scenes["ring16"], status="ok", num_registered=16)
    (tmp_path / "params.yaml").write_text(PARAMS)
    assert cli.main(["--root", str(tmp_path), "ingest", str(tmp_path / "ring16"), "--kind", "images"]) == 0


def test_ingest_gives_a_capture_its_reconstruct_stage(tmp_path, capsys):
    root = make_repo(tmp_path)
    dvc_yaml = ("vars:\n  - profile: default\n  # captures\n  - reconstruct_sources: [fountain_p11, rgbd_real]\n"
                "stages: {}\n")
    (root / "dvc.yaml").write_text(dvc_yaml)
    rc, out, err = run_cli(["--root", str(root), "ingest", str(photo_folder(tmp_path / "shots")), "--no-run"], capsys)
    assert rc == 0, err
    assert (root / "dvc.yaml").read_text() == dvc_yaml.replace("rgbd_real]", "rgbd_real, shots]")
    assert "reconstruct@shots" in out
    from reconbench.config import add_reconstruct_source

    assert add_reconstruct_source(root / "dvc.yaml", "shots") is False           # already there: unchanged
    (root / "dvc.yaml").write_text("vars:\n  - reconstruct_sources:\n      - a\n")
    with pytest.raises(ConfigError, match="by hand"):
        add_reconstruct_source(root / "dvc.yaml", "shots")

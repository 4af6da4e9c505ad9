import pytest

from reconbench import cli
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
    cli.set_profile(p, "tiny")
    assert p.read_text() == PARAMS.replace("profile: default", "profile: tiny")
    with pytest.raises(ConfigError, match=r"valid: \['default', 'tiny'\]"):
        cli.set_profile(p, "huge")


def test_add_source_keeps_comments_and_refuses_duplicates(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text(PARAMS)
    cli.add_source(p, "desk", "images", "/data/desk")
    text = p.read_text()
    assert "# comment kept" in text and "name: desk" in text and "kind: images" in text
    import yaml

    assert [s["name"] for s in yaml.safe_load(text)["ingest"]["sources"]] == ["ring", "desk"]
    with pytest.raises(ConfigError, match="already"):
        cli.add_source(p, "desk", "images", "/data/desk")


def test_ingest_prints_failed_and_exits_nonzero_for_a_failed_new_scene(tmp_path, monkeypatch, capsys):
    """`reconbench ingest`: the new scene is judged on its own, even when the poses stage passed."""
    import json

    (tmp_path / "params.yaml").write_text(PARAMS)
    (tmp_path / "ring16").mkdir()
    (tmp_path / "ring16" / "a.png").write_bytes(b"")
    scenes = {"ring": {"status": "ok", "num_registered": 24, "num_images": 24},
              "ring16": {"status": "failed", "num_registered": 6, "num_images": 16, "reason": "only 6/16 registered"}}

    def fake_repro(cmd, cwd, env):  # what the poses stage leaves behind
        (tmp_path / "reports" / "metrics").mkdir(parents=True, exist_ok=True)
        (tmp_path / "reports" / "metrics" / "poses.json").write_text(json.dumps({"scenes": scenes}))
        return 0

    monkeypatch.setattr(cli.subprocess, "call", fake_repro)
    rc = cli.main(["--root", str(tmp_path), "ingest", str(tmp_path / "ring16"), "--kind", "images"])
    err = capsys.readouterr().err
    assert rc == 1 and "FAILED: ring16 registered 6/16 (only 6/16 registered)" in err
    scenes["ring16"] = dict(scenes["ring16"], status="ok", num_registered=16)
    (tmp_path / "params.yaml").write_text(PARAMS)
    assert cli.main(["--root", str(tmp_path), "ingest", str(tmp_path / "ring16"), "--kind", "images"]) == 0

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

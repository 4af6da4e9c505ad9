from dataclasses import dataclass, field

import pytest
import yaml

from reconbench import config
from reconbench.config import ConfigError


@dataclass
class Inner:
    a: int = 1
    b: float = 2.0


@dataclass
class Outer:
    inner: Inner = field(default_factory=Inner)
    items: list[Inner] = field(default_factory=list)
    name: str = "x"


def test_nested_dataclass_from_dict():
    cfg = config.from_dict(Outer, {"inner": {"a": 5}, "items": [{"b": 3}], "name": "y"}, "sec")
    assert cfg.inner.a == 5 and cfg.inner.b == 2.0 and cfg.items[0].b == 3.0 and cfg.name == "y"


def test_misspelt_key_lists_valid_keys():
    with pytest.raises(ConfigError) as e:
        config.from_dict(Outer, {"inner": {"aa": 5}}, "sec")
    msg = str(e.value)
    assert "sec.inner" in msg and "'aa'" in msg and "['a', 'b']" in msg


def test_wrong_type_named():
    with pytest.raises(ConfigError, match=r"sec.inner.a: expected int"):
        config.from_dict(Outer, {"inner": {"a": "five"}}, "sec")


def test_profile_overrides_merge_recursively():
    raw = {"profile": "tiny", "poses": {"x": 1, "y": {"z": 2, "w": 3}},
           "profiles": {"default": {}, "tiny": {"poses": {"y": {"z": 9}}}}}
    eff = config.resolve(raw)
    assert eff["poses"] == {"x": 1, "y": {"z": 9, "w": 3}} and eff["profile"] == "tiny"
    assert config.resolve(raw, "default")["poses"]["y"]["z"] == 2


def test_unknown_profile_lists_profiles():
    with pytest.raises(ConfigError, match=r"valid profiles: \['default'\]"):
        config.resolve({"profile": "huge", "profiles": {"default": {}}})


def test_repo_params_every_profile_lists_every_section():
    """DVC tracks `profiles/<p>.yaml: <section>` keys; a missing one makes `dvc repro` fail."""
    raw = config.load_raw(config.REPO_ROOT / "params.yaml")
    assert set(raw["profiles"]) == {"default", "tiny", "large", "cpu_long"}
    sections = {k for k in raw if isinstance(raw[k], dict) and k not in ("profiles", "flow")}
    for name, prof in raw["profiles"].items():
        assert sections <= set(prof or {}), f"profile {name} lacks {sorted(sections - set(prof or {}))}"
        config.resolve(raw, name)


@pytest.mark.parametrize("profile", ["default", "tiny", "large"])
def test_repo_params_build_every_typed_section(profile):
    """Every stage section of params.yaml, in every profile, builds its typed config (no misspelt key)."""
    from reconbench.families import FAMILIES, family_module
    from reconbench.flows import FlowConfig
    from reconbench.ingest import IngestConfig
    from reconbench.poses import PosesConfig

    eff = config.resolve(config.load_raw(config.REPO_ROOT / "params.yaml"), profile)
    config.from_dict(IngestConfig, eff["ingest"], "ingest")
    config.from_dict(PosesConfig, eff["poses"], "poses")
    config.from_dict(FlowConfig, eff["flow"], "flow")
    assert eff["families"] and set(eff["families"]) <= set(FAMILIES)
    for fam in eff["families"]:
        cls = getattr(family_module(fam, "config"), FAMILIES[fam].config_class)
        config.from_dict(cls, eff[fam], fam)


def test_profile_files_load_under_profiles_and_write_back(tmp_path):
    (tmp_path / "params.yaml").write_text("profile: tiny\nposes: {x: 1}\n")
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "default.yaml").write_text("poses: {}\n")
    (tmp_path / "profiles" / "tiny.yaml").write_text("# tiny\nposes: {x: 2}\n")
    raw = config.load_raw(tmp_path / "params.yaml")
    assert raw["profiles"] == {"default": {"poses": {}}, "tiny": {"poses": {"x": 2}}}
    assert config.resolve(raw)["poses"] == {"x": 2}
    raw["profiles"]["tiny"]["poses"]["x"] = 3
    config.write_raw(raw, tmp_path / "params.yaml")
    assert "profiles" not in (tmp_path / "params.yaml").read_text()
    assert config.resolve(config.load_raw(tmp_path / "params.yaml"))["poses"] == {"x": 3}


def test_a_profile_both_inline_and_in_a_file_is_an_error(tmp_path):
    (tmp_path / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\n")
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "default.yaml").write_text("{}\n")
    with pytest.raises(ConfigError, match="both inline and in"):
        config.load_raw(tmp_path / "params.yaml")


def test_family_section_files_merge_into_their_section_and_write_back_where_they_were(tmp_path):
    (tmp_path / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\nmvs: {tabletop: {n: 1}}\n"
                                          "splat: {}\n")
    (tmp_path / "params").mkdir()
    (tmp_path / "params" / "mvs.yaml").write_text("# comment\nmvs: {data: {h: 2}, eval: {b: 3}}\n")
    (tmp_path / "params" / "splat.yaml").write_text("splat: {data: {s: 4}}\n")
    raw = config.load_raw(tmp_path / "params.yaml")
    assert raw["mvs"] == {"tabletop": {"n": 1}, "data": {"h": 2}, "eval": {"b": 3}}
    assert raw["splat"] == {"data": {"s": 4}}
    raw["mvs"]["tabletop"]["n"] = 5
    raw["mvs"]["data"]["h"] = 6
    config.write_raw(raw, tmp_path / "params.yaml")
    assert yaml.safe_load((tmp_path / "params.yaml").read_text())["mvs"] == {"tabletop": {"n": 5}}
    assert yaml.safe_load((tmp_path / "params" / "mvs.yaml").read_text()) == {"mvs": {"data": {"h": 6}, "eval": {"b": 3}}}
    assert config.load_raw(tmp_path / "params.yaml") == raw


@pytest.mark.parametrize("text, match", [("mvs: {tabletop: {n: 2}}\n", r"mvs\.tabletop is defined both in"),
                                         ("mvs: {data: {}}\nsplat: {}\n", "one top-level key 'mvs'"),
                                         ("- 1\n", "one top-level key 'mvs'")])
def test_a_family_section_file_that_repeats_a_key_or_holds_another_section_is_an_error(tmp_path, text, match):
    (tmp_path / "params.yaml").write_text("profile: default\nprofiles: {default: {}}\nmvs: {tabletop: {n: 1}}\n")
    (tmp_path / "params").mkdir()
    (tmp_path / "params" / "mvs.yaml").write_text(text)
    with pytest.raises(ConfigError, match=match):
        config.load_raw(tmp_path / "params.yaml")

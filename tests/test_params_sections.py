"""Issue 9.8: a misspelt top-level params key (e.g. `volumetirc:`) is an error, not silently ignored."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from reconbench.config import DEFAULT_PARAMS, ConfigError, check_sections, load_raw
from reconbench.families import FAMILIES

BASE = {"profile": "default", "seed": 0, "families": [], "ingest": {}, "profiles": {"default": {}, "tiny": {}}}


def test_repo_params_pass():
    raw = load_raw(DEFAULT_PARAMS)
    assert check_sections(raw) is raw


@pytest.mark.parametrize("where, bad", [("top", "volumetirc"), ("top", "pose"), ("tiny", "ingets"),
                                        ("tiny", "profiles")])
def test_unknown_key_lists_sections_and_families(where, bad):
    raw = {**BASE, "profiles": {"default": {}, "tiny": {}}}
    (raw if where == "top" else raw["profiles"]["tiny"])[bad] = {}
    with pytest.raises(ConfigError) as e:
        check_sections(raw, "p.yaml")
    msg = str(e.value)
    assert f"unknown top-level key(s) ['{bad}']" in msg and ("profiles.tiny" in msg) == (where == "tiny")
    assert "known sections: ['families', 'flow', 'ingest', 'poses', 'profile', 'profiles', 'reconstruct', 'seed']" in msg
    assert f"registered families: {sorted(FAMILIES)}" in msg


def test_every_registered_family_is_a_section():
    assert check_sections({**BASE, **{f: {} for f in FAMILIES}})


def test_a_stage_refuses_a_misspelt_section_in_one_line(tmp_path):
    (tmp_path / "params.yaml").write_text("profile: default\nseed: 0\nvolumetirc: {}\nprofiles: {default: {}}\n")
    code = "import sys; from reconbench.pipeline import stage\nwith stage('ingest', sys.argv[1]): print('RAN')"
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=120,
                          env={"PYTHONPATH": str(Path(__file__).parents[1] / "lib"), "PATH": "/usr/bin:/bin",
                               "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path / 'mlflow.db'}"})
    assert proc.returncode == 2 and "RAN" not in proc.stdout, proc.stdout + proc.stderr
    [line] = proc.stderr.strip().splitlines()
    assert line.startswith("[ingest] error:") and "'volumetirc'" in line and "registered families" in line

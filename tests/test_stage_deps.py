"""Every DVC stage declares the files it imports (the entry script's imports and, for family stages,
the step module the runner loads), so an edit re-runs exactly the stages it can change. The end-to-end
test checks the same for everything a real run imported, lazy imports included."""

import os
from pathlib import Path

import pytest
import yaml

from reconbench.depcheck import expand_stages, imported_files, undeclared

REPO = Path(__file__).resolve().parents[1]
STAGES = expand_stages(yaml.safe_load((REPO / "dvc.yaml").read_text()))


def _entry_imports(script: str) -> str:
    return "\n".join(line for line in (REPO / script).read_text().splitlines() if line.startswith(("import ", "from ")))


@pytest.mark.parametrize("name", sorted(STAGES))
def test_stage_imports_are_declared_deps(name):
    stage = STAGES[name]
    script = stage["cmd"].split()[1]
    code = _entry_imports(script)
    if "@" in name:
        step, family = name.split("@")
        code += (f"\nfrom reconbench.families.runner import load_family_config"
                 f"\nimport reconbench.families.{family}.{step}")
    env = dict(os.environ, PYTHONPATH=str(REPO / "lib"))
    missing = undeclared(imported_files(code, REPO, env), stage["deps"], REPO)
    assert not missing, f"{name} imports files missing from its dvc.yaml deps: {missing}"


def test_families_in_dvc_yaml_match_params():
    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    dvc_families = {n.split("@")[1] for n in STAGES if n.startswith("train@")}
    assert dvc_families == set(raw["families"]), "dvc.yaml vars.family_code and params `families` differ"


def test_report_of_one_family_is_not_a_dep_of_its_training():
    for fam in {n.split("@")[1] for n in STAGES if "@" in n}:
        report = f"lib/reconbench/families/{fam}/report.py"
        assert undeclared([report], STAGES["report"]["deps"], REPO) == []
        for step in ("dataset", "train"):
            assert undeclared([report], STAGES[f"{step}@{fam}"]["deps"], REPO) == [report], \
                f"{step}@{fam} depends on {report}: a report edit would rebuild or retrain"
        assert f"lib/reconbench/families/{fam}/models.py" not in STAGES[f"dataset@{fam}"]["deps"]


@pytest.mark.parametrize("name", sorted(n for n in STAGES if n != "report"))
def test_each_stage_tracks_its_section_in_params_and_in_the_active_profile_file(name):
    """A stage's params: its own section of params.yaml, of `params/<family>.yaml` for a family stage, and
    of `profiles/${profile}.yaml` (the active profile's file, so a profile switch changes the tracked file
    and re-runs the stage), the global seed where it reads it, and nothing of other stages (an edit of
    another family's params must not re-run it)."""
    section = name.split("@")[1] if "@" in name else name
    params = STAGES[name]["params"]
    keys = {p for p in params if isinstance(p, str)}
    assert section in keys and keys <= {"seed", section}, params     # poses has its own poses.seed
    files = [p for p in params if isinstance(p, dict)]
    own = [{f"params/{section}.yaml": [section]}] if "@" in name else []
    assert files == own + [{"profiles/${profile}.yaml": [section]}], files
    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    assert section in raw, f"params.yaml lacks `{section}` (DVC fails; a family's stub may be `{{}}`)"
    for prof in sorted((REPO / "profiles").glob("*.yaml")):
        assert section in (yaml.safe_load(prof.read_text()) or {}), f"{prof.name} lacks `{section}` (DVC fails)"
    assert "profiles" not in raw, "profiles live in profiles/<name>.yaml, which dvc.yaml tracks"


def test_each_family_section_file_is_tracked_by_its_stages_and_the_report():
    """`params/<family>.yaml` exists for every family in params `families` and holds that section only."""
    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    report_files = {k for p in STAGES["report"]["params"] if isinstance(p, dict) for k in p}
    for fam in raw["families"]:
        path = REPO / "params" / f"{fam}.yaml"
        assert list(yaml.safe_load(path.read_text())) == [fam], path
        assert f"params/{fam}.yaml" in report_files
    assert sorted(p.stem for p in (REPO / "params").glob("*.yaml")) == sorted(raw["families"])

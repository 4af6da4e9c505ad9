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
    if "@" in name and not name.startswith("reconstruct@"):   # reconstruct@<source>: not a family stage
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
    for fam in {n.split("@")[1] for n in STAGES if n.startswith("train@")}:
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
    if name.startswith("reconstruct@"):   # one stage per capture source, all reading section `reconstruct`
        section = "reconstruct"
    params = STAGES[name]["params"]
    keys = {p for p in params if isinstance(p, str)}
    assert section in keys and keys <= {"seed", section}, params     # poses has its own poses.seed
    files = [p for p in params if isinstance(p, dict)]
    assert files[-1] == {"profiles/${profile}.yaml": [section]}, files
    if "@" in name and section != "reconstruct":
        own = [f for f in files if f"params/{section}.yaml" in f]
        assert len(own) == 1 and len(files) == 2, files
        keys = own[0][f"params/{section}.yaml"]
        if name.startswith("dataset@"):     # a dataset build reads its data keys, not the runs or eval
            assert f"{section}.data" in keys and all(k.startswith(f"{section}.") for k in keys), keys
            assert not {f"{section}.models", f"{section}.eval"} & set(keys), keys
        else:
            assert keys == [section], keys
    else:
        assert len(files) == 1, files
    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    assert section in raw, f"params.yaml lacks `{section}` (DVC fails; a family's stub may be `{{}}`)"
    for prof in sorted((REPO / "profiles").glob("*.yaml")):
        assert section in (yaml.safe_load(prof.read_text()) or {}), f"{prof.name} lacks `{section}` (DVC fails)"
    assert "profiles" not in raw, "profiles live in profiles/<name>.yaml, which dvc.yaml tracks"


def test_each_family_section_file_holds_its_section_and_the_report_tracks_what_it_reads():
    """`params/<family>.yaml` exists for every family in params `families` and holds that section only; the
    report reads no family's params (evaluate writes what a section needs into the family's metrics)."""
    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    for fam in raw["families"]:
        path = REPO / "params" / f"{fam}.yaml"
        assert list(yaml.safe_load(path.read_text())) == [fam], path
    assert sorted(p.stem for p in (REPO / "params").glob("*.yaml")) == sorted(raw["families"])
    report = STAGES["report"]["params"]
    assert set(report) == {"profile", "seed", "families"}, report
    report_src = "\n".join(p.read_text() for p in (REPO / "lib/reconbench/report").glob("*.py"))
    for fam in raw["families"]:
        family_report = (REPO / "lib/reconbench/families" / fam / "report.py").read_text()
        assert "load_section" not in family_report and "params.yaml" not in family_report, fam
    assert "load_section" not in report_src


@pytest.mark.parametrize("family", sorted(yaml.safe_load((REPO / "params.yaml").read_text())["families"]))
def test_a_dataset_build_reads_only_the_params_its_stage_tracks(family):
    """The top-level config attributes `dataset.build(cfg, ctx)` reads are tracked by dataset@<family>
    (params.yaml's shared keys or `params/<family>.yaml`'s data keys). Only the body of `build` is checked."""
    import ast

    tree = ast.parse((REPO / "lib/reconbench/families" / family / "dataset.py").read_text())
    build = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "build")
    cfg = build.args.args[0].arg
    read = {n.attr for n in ast.walk(build) if isinstance(n, ast.Attribute)
            and isinstance(n.value, ast.Name) and n.value.id == cfg}
    stage = STAGES[f"dataset@{family}"]["params"]
    tracked = {k.split(".", 1)[1] for p in stage if isinstance(p, dict) for f, keys in p.items()
               if f.startswith("params/") for k in keys}
    tracked |= set(yaml.safe_load((REPO / "params.yaml").read_text()).get(family) or {})
    assert read and read <= tracked, f"dataset@{family} reads cfg.{sorted(read - tracked)} untracked"

"""The report reads metrics, not evaluation code: no report module (lib/reconbench/report/ or a family's
report.py) imports a family's `evaluate` or `curve` module, directly, lazily or through a family module it
imports, and the report stage's dvc.yaml deps name those modules rather than whole family folders."""

import ast
from pathlib import Path

import pytest
import yaml

from reconbench.depcheck import expand_stages, undeclared

REPO = Path(__file__).resolve().parents[1]
LIB = REPO / "lib"
FAMILIES = sorted(p.parent.name for p in (LIB / "reconbench" / "families").glob("*/report.py"))
REPORT_MODULES = sorted([*(LIB / "reconbench" / "report").glob("*.py"),
                         *(LIB / "reconbench" / "families").glob("*/report.py")])
EVALUATION = ("evaluate", "curve")


def imported_names(path: Path) -> set[str]:
    """Every module name `path` imports, function-level imports included (`from a import b` gives `a`
    and `a.b`, as `b` may be a submodule)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def module_file(name: str) -> Path | None:
    """The source file of reconbench module `name` (None for a name that is not a module of the package)."""
    base = LIB.joinpath(*name.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def family_imports(path: Path) -> set[str]:
    """The reconbench.families modules `path` reaches, following the family modules it imports."""
    seen: set[str] = set()
    todo = [path]
    while todo:
        for name in imported_names(todo.pop()):
            if name.startswith("reconbench.families.") and name not in seen and (f := module_file(name)):
                seen.add(name)
                todo.append(f)
    return seen


@pytest.mark.parametrize("path", REPORT_MODULES, ids=lambda p: str(p.relative_to(LIB)))
def test_no_report_module_imports_evaluation_code(path):
    reached = family_imports(path)
    bad = sorted(n for n in reached if n.rsplit(".", 1)[-1] in EVALUATION)
    assert not bad, f"{path.relative_to(REPO)} imports evaluation code {bad}: have evaluate write it into the metrics"


def test_the_checker_sees_a_lazy_import_of_a_curve_module(tmp_path):
    src = tmp_path / "section.py"
    src.write_text("def f():\n    from reconbench.families.mvs.curve import measure\n")
    assert "reconbench.families.mvs.curve" in family_imports(src)


def test_report_stage_deps_are_the_report_modules_not_family_folders():
    stage = expand_stages(yaml.safe_load((REPO / "dvc.yaml").read_text()))["report"]
    deps = stage["deps"]
    families = "lib/reconbench/families"
    assert families not in deps and not any(d in deps for d in (f"{families}/{f}" for f in FAMILIES)), deps
    reached = {f for p in REPORT_MODULES for n in family_imports(p) if (f := module_file(n))}
    needed = sorted(str(p.relative_to(REPO)) for p in reached | set(REPORT_MODULES))
    assert undeclared(needed, deps, REPO) == []
    for fam in FAMILIES:
        for part in EVALUATION:
            code = f"{families}/{fam}/{part}.py"
            assert undeclared([code], deps, REPO) == [code], f"the report stage depends on {code}"
        assert f"reports/metrics/{fam}.json" in deps

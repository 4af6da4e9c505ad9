"""docs/results/*.md: every number in a generated block equals the committed metrics file it names.

The blocks between `<!-- BEGIN generated: ... -->` markers are rendered by scripts/docs_results.py from
reports/metrics/*.json and benchmarks/results/**; these tests re-render them and compare, so a metrics
file that changed without `python3 scripts/docs_results.py` (or a hand edit inside a block) fails here.
"""
from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("docs_results", ROOT / "scripts" / "docs_results.py")
docs_results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(docs_results)

# The source key of a file ("commit abc1234, 2026-12-21", "not yet committed", "no git history") is checked
# separately below: committing a metrics file after generating must not read as a wrong number.
KEY = re.compile(r"commit [0-9a-f]{7}, \d{4}-\d\d-\d\d|not yet committed|no git history")
SOURCE = re.compile(r"`(?P<path>[^`*]+)` \(commit (?P<commit>[0-9a-f]{7}), (?P<date>\d{4}-\d\d-\d\d)\)")


def _normalise(text: str) -> str:
    return KEY.sub("<source key>", text)


def _pages():
    pages = docs_results.pages(ROOT)
    assert pages, "docs/results/*.md is missing"
    return pages


@pytest.mark.parametrize("page", _pages(), ids=lambda p: p.name)
def test_generated_blocks_equal_the_metrics_files(page):
    text = page.read_text()
    assert docs_results.blocks_in(text), f"{page.name} has no generated block"
    new = docs_results.regenerate(text, ROOT)
    old_blocks, new_blocks = docs_results.blocks_in(text), docs_results.blocks_in(new)
    stale = [n for n in old_blocks if _normalise(old_blocks[n]) != _normalise(new_blocks[n])]
    assert not stale, (f"{page.name}: blocks {stale} differ from the metrics files; "
                       "run `python3 scripts/docs_results.py` and commit docs/results")


def test_every_block_is_shown_somewhere():
    shown = {n for p in _pages() for n in docs_results.blocks_in(p.read_text())}
    assert set(docs_results.BLOCKS) <= shown, sorted(set(docs_results.BLOCKS) - shown)


def test_source_keys_name_the_commit_of_the_file_as_it_is():
    """A block's `path (commit C, date)` means the file's content at C is its content now."""
    if subprocess.run(["git", "rev-parse", "--git-dir"], cwd=ROOT, capture_output=True).returncode:
        pytest.skip("not a git checkout")
    checked = 0
    for page in _pages():
        for m in SOURCE.finditer(page.read_text()):
            path, commit = m["path"], m["commit"]
            shown = subprocess.run(["git", "show", f"{commit}:{path}"], cwd=ROOT, capture_output=True)
            assert shown.returncode == 0, f"{page.name}: {path} is not in commit {commit}"
            date = subprocess.run(["git", "log", "-1", "--format=%ad", "--date=short", commit], cwd=ROOT,
                                  capture_output=True, text=True).stdout.strip()
            assert date == m["date"], f"{page.name}: commit {commit} is dated {date}, not {m['date']}"
            assert json.loads(shown.stdout) == json.loads((ROOT / path).read_text()), (
                f"{page.name}: {path} changed since commit {commit}; rerun scripts/docs_results.py")
            checked += 1
    assert checked


def _copy_sources(tmp_path: Path) -> Path:
    for rel in ("docs/results", "reports/metrics", "benchmarks/results"):
        shutil.copytree(ROOT / rel, tmp_path / rel)
    return tmp_path


def test_a_changed_metric_is_caught(tmp_path):
    """The check can fail: one metric moved by 1 mm in a copy of the files makes the MVS page stale."""
    root = _copy_sources(tmp_path)
    mvs = root / "reports/metrics/mvs.json"
    d = json.loads(mvs.read_text())
    d["mvsnet"]["overall"] += 0.001
    mvs.write_text(json.dumps(d))
    page = root / "docs/results/mvs.md"
    text = page.read_text()
    new = docs_results.regenerate(text, root)
    assert _normalise(new) != _normalise(text)
    assert docs_results.mm(d["mvsnet"]["overall"]) in docs_results.blocks_in(new)["mvs.main"]


def test_new_keys_are_tolerated_and_shown(tmp_path):
    """A metric added later (e.g. LPIPS in splat.json) gets a column; the other blocks are unchanged."""
    root = _copy_sources(tmp_path)
    sp = root / "reports/metrics/splat.json"
    d = json.loads(sp.read_text())
    for run in d.values():
        if isinstance(run, dict):
            run["new_key"] = {"nested": 1}
            for v in (run.get("views") or {}).values():
                v["lpips"] = 0.4321
    sp.write_text(json.dumps(d))
    block = docs_results.render_block("splat.views", root)
    assert "lpips" in block.splitlines()[2] and "0.432" in block


def test_regenerate_is_idempotent():
    for page in _pages():
        once = docs_results.regenerate(page.read_text(), ROOT)
        assert docs_results.regenerate(once, ROOT) == once


def test_prose_outside_blocks_is_kept():
    text = ("intro 1.23\n<!-- BEGIN generated: mvs.refine (scripts/docs_results.py; do not edit) -->\nold 9.99\n"
            "<!-- END generated: mvs.refine -->\noutro 4.56\n")
    new = docs_results.regenerate(text, ROOT)
    assert new.startswith("intro 1.23\n") and new.endswith("<!-- END generated: mvs.refine -->\noutro 4.56\n")
    assert "old 9.99" not in new

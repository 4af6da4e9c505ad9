"""The committed results belong to the committed code: every source dependency and every tracked params
value that `dvc.lock` records equals the working tree.

`tests/test_default_metrics.py` gates the committed `reports/metrics/*.json`; those gates mean something
only while the code, the reference tables and the params that produced the files are the ones in the tree.
A change to `lib/`, `stages/`, `scripts/`, `benchmarks/`, `../shared/reference/` or a params file without
a rerun of the pipeline fails here, with the command that regenerates the results.

Only what git (or ../shared) holds is checked: `data/` outputs are absent in a fresh clone. Hashes are
DVC's own (schema 2.0, `hash: md5`): a file's md5 of its bytes; a directory's md5 of the JSON list of
its files' {"md5", "relpath"} sorted by relpath, plus ".dir", skipping what `.dvcignore` lists
(`__pycache__/`, `*.pyc`). Reads files only: about half a second.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
REGENERATE = ("the committed metrics no longer belong to this code: rerun the default pipeline "
              "(`make repro`, i.e. `dvc repro`) and commit dvc.lock with reports/metrics/*.json")
SKIP_PREFIXES = ("data/",)          # pipeline outputs, not in git


def _lock() -> dict:
    return yaml.safe_load((REPO / "dvc.lock").read_text())["stages"]


def _ignored_name(name: str, is_dir: bool) -> bool:
    return (is_dir and name == "__pycache__") or (not is_dir and name.endswith(".pyc"))


def _file_md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def dir_md5(path: Path) -> tuple[str, int]:
    """DVC's hash of a directory (and its file count)."""
    entries = []
    for root, dirs, files in os.walk(path):
        dirs[:] = [d for d in dirs if not _ignored_name(d, True)]
        for f in files:
            if not _ignored_name(f, False):
                p = Path(root) / f
                entries.append({"md5": _file_md5(p), "relpath": p.relative_to(path).as_posix()})
    entries.sort(key=lambda e: e["relpath"])
    return hashlib.md5(json.dumps(entries, sort_keys=True).encode()).hexdigest() + ".dir", len(entries)


def _source_deps() -> list[tuple[str, dict]]:
    return [(stage, d) for stage, s in _lock().items() for d in s.get("deps", [])
            if not d["path"].startswith(SKIP_PREFIXES)]


def test_dir_md5_is_dvcs_hash():
    """Known answer: the hash `dvc repro` (DVC 3.67, with this repo's .dvcignore) recorded for this folder."""
    import tempfile

    with tempfile.TemporaryDirectory() as t:
        root = Path(t)
        (root / "b").mkdir()
        (root / "a.txt").write_bytes(b"a\n")
        (root / "b" / "c.txt").write_bytes(b"c\n")
        (root / "b" / "__pycache__").mkdir()
        (root / "b" / "__pycache__" / "c.cpython-312.pyc").write_bytes(b"x")
        assert dir_md5(root) == ("fe84379d2acb24b0012994e6490ece92.dir", 2)
        assert _file_md5(root / "a.txt") == "60b725f10c9c85c70d97880dfe8191b3"


def test_every_source_dependency_in_dvc_lock_matches_the_working_tree():
    deps = _source_deps()
    assert len(deps) > 50, "dvc.lock lists too few source dependencies: is it the pipeline's lock?"
    stale: dict[str, list[str]] = {}            # "path (lock md5 -> tree md5)" -> the stages that read it
    for stage, d in deps:
        path = (REPO / d["path"]).resolve()
        if not path.exists():
            got = "missing"
        elif d["md5"].endswith(".dir"):
            got = dir_md5(path)[0]
        else:
            got = _file_md5(path)
        if got != d["md5"]:
            stale.setdefault(f"{d['path']} (dvc.lock {d['md5']}, working tree {got})", []).append(stage)
    lines = [f"{k}: read by {', '.join(dict.fromkeys(v))}" for k, v in stale.items()]
    assert not stale, f"{REGENERATE}.\n{len(stale)} changed dependencies:\n  " + "\n  ".join(lines[:40])


def _lookup(tree, dotted: str):
    node = tree
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return KeyError
        node = node[part]
    return node


def test_every_params_value_in_dvc_lock_matches_the_params_files():
    stale, n = [], 0
    files: dict[str, dict] = {}
    for stage, s in _lock().items():
        for fname, values in (s.get("params") or {}).items():
            if fname not in files:
                p = REPO / fname
                files[fname] = yaml.safe_load(p.read_text()) if p.exists() else None
            tree = files[fname]
            for key, value in values.items():
                n += 1
                got = KeyError if tree is None else _lookup(tree, key)
                if got != value:
                    stale.append(f"{stage}: {fname}:{key}" + (" is gone" if got is KeyError else " changed"))
    assert n > 10, "dvc.lock records too few params"
    assert not stale, f"{REGENERATE}.\n{len(stale)} changed params:\n  " + "\n  ".join(stale[:40])

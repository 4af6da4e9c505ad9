"""Digest views of data/scenes and data/poses: the small files later stages depend on instead of whole folders.

Each view is JSON {scene: digest of its folder's files}; its bytes change exactly when a scene it covers
does. `.contents.json` covers every scene; `.benchmark.json` only the scenes of the sources the families
may read (a source with `benchmark: false`, such as a capture added by `reconbench ingest`, is left out,
so adding one re-runs no family stage); `.source.<name>.json` one source's scenes (its
`reconstruct@<name>` stage). Ingest writes data/scenes' views and the index `.sources.json` they are
grouped by; poses writes data/poses' from that index.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from reconbench.digest import file_digest

CONTENTS = ".contents.json"
BENCHMARK_VIEW = ".benchmark.json"
SOURCES_INDEX = ".sources.json"   # data/scenes only: {source: {"scenes": [...], "benchmark": bool}}


def source_view(source: str) -> str:
    """File name of the digest view of one source's scenes."""
    return f".source.{source}.json"


def folder_contents(root: str | Path) -> dict[str, str]:
    """{sub-folder name: digest of its files (relative paths and contents)} for every sub-folder of `root`
    (a scene of data/scenes or data/poses; not a hidden one, such as a temporary folder), in name order. Renaming, adding, removing or editing a file
    changes the digest."""
    out: dict[str, str] = {}
    for d in sorted(p for p in Path(root).iterdir() if p.is_dir() and not p.name.startswith(".")):
        h = hashlib.blake2b(digest_size=16)
        for f in sorted(q for q in d.rglob("*") if q.is_file()):
            h.update(f"{f.relative_to(d).as_posix()}\0{file_digest(f, algorithm='blake2b', names=False, length=None)}\0"
                     .encode())
        out[d.name] = h.hexdigest()
    return out


def write_views(root: str | Path, contents: dict[str, str], index: dict[str, dict]) -> None:
    """Write `root`'s digest views from `contents` ({scene: digest}) and `index` ({source: {"scenes": [...],
    "benchmark": bool}}, ingest's SOURCES_INDEX): CONTENTS (every scene), BENCHMARK_VIEW (the scenes of
    benchmark sources) and one `source_view` per source of the index (an empty one for a source that
    produced nothing, so its stage can still run and say so). Views of sources no longer indexed are removed;
    a view whose bytes are unchanged is not rewritten."""
    root = Path(root)

    def dump(name: str, scenes) -> None:
        text = json.dumps({s: contents[s] for s in sorted(scenes) if s in contents}, indent=1) + "\n"
        p = root / name
        if not p.is_file() or p.read_text() != text:
            tmp = p.with_name(p.name + ".tmp")
            tmp.write_text(text)
            os.replace(tmp, p)

    dump(CONTENTS, contents)
    dump(BENCHMARK_VIEW, [s for e in index.values() if e.get("benchmark", True) for s in e["scenes"]])
    for source, e in index.items():
        dump(source_view(source), e["scenes"])
    wanted = {source_view(n) for n in index}
    for stale in root.glob(".source.*.json"):
        if stale.name not in wanted:
            stale.unlink()


def benchmark_names(scenes_root: str | Path) -> set[str] | None:
    """Names of the scenes the families may read (data/scenes/.benchmark.json); None for a folder that has no
    such view (one not written by the ingest stage), where every scene may be read."""
    p = Path(scenes_root) / BENCHMARK_VIEW
    return set(json.loads(p.read_text())) if p.is_file() else None


def only_benchmark(scenes_root: str | Path, scenes: list) -> list:
    """`scenes` (Scene objects or names) less those of `benchmark: false` sources."""
    names = benchmark_names(scenes_root)
    return [s for s in scenes if names is None or getattr(s, "name", s) in names]


def require_benchmark(scenes_root: str | Path, name: str, where: str) -> None:
    """ValueError naming the source and the fix when `where` (e.g. `mvs.data.real_scenes`) asks for scene
    `name` of a `benchmark: false` source: its changes would not re-run the family's stages."""
    names = benchmark_names(scenes_root)
    if names is None or name in names:
        return
    index_file = Path(scenes_root) / SOURCES_INDEX
    index = json.loads(index_file.read_text()) if index_file.is_file() else {}
    source = next((s for s, e in index.items() if name in e.get("scenes", [])), name)
    raise ValueError(f"{where} names scene {name!r}, but its ingest source {source!r} has `benchmark: false` "
                     f"(a capture no family reads, so changing it re-runs no family stage); set "
                     f"`benchmark: true` on that source in params ingest.sources, or drop {name!r} from {where}")

"""Per-source reuse for the ingest stage: a source whose config, context, reader code and input
file contents are unchanged is copied from the previous `data/scenes` instead of being re-read.

The previous output doubles as the cache (DVC keeps it in place: `persist: true`); its manifest
`data/scenes/.ingest_sources.json` maps each source name to its key and the scenes it produced.
Reused scene folders are hard-linked into the new output (copied where links fail), so the previous
output stays intact until the new one replaces it atomically.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import os
import shutil
from pathlib import Path

from reconbench import digest, scene_views
from reconbench.ingest.common import IngestContext
from reconbench.ingest.registry import PROCEDURAL_KINDS, READERS

MANIFEST = ".ingest_sources.json"
# The digest view the stages after ingest depend on instead of the whole folder (reconbench.scene_views).
CONTENTS = scene_views.CONTENTS
# Bump when a change outside the hashed code alters what a reader writes.
CACHE_VERSION = 1


def _file_blake2b(path: Path) -> str:
    """blake2b (16 bytes) of a file's contents (~1 GB/s: cheap next to decoding); the manifest stores these."""
    return digest.file_digest(path, algorithm="blake2b", names=False, length=None)


def scene_contents(scenes_root: Path) -> dict[str, str]:
    """{scene name: digest of its files} for every scene folder of `scenes_root` (`scene_views.folder_contents`)."""
    return scene_views.folder_contents(scenes_root)


def input_files(path: Path) -> list[Path]:
    """Every file a reader of `path` may read: the file itself or all files below the folder, plus the
    SOURCE_* / README* notes beside it (`license_note` reads them), in a stable order."""
    if path.is_file():
        files = [path]
        folder = path.parent
    else:
        files = sorted(p for p in path.rglob("*") if p.is_file())
        folder = path
    notes = sorted(p for d in (folder, folder.parent) for pat in ("SOURCE_*", "README*") for p in d.glob(pat)
                   if p.is_file())
    return files + [p for p in notes if p not in files]


def code_files(kind: str) -> list[Path]:
    """Source files whose code decides what a reader of `kind` writes."""
    module = READERS[kind].split(":")[0]
    here = Path(__file__).resolve().parent
    files = [Path(importlib.util.find_spec(module).origin), here / "common.py", here.parent / "scene.py"]
    if kind in PROCEDURAL_KINDS:  # generators import each other and shared helpers
        files += sorted((here.parent / "synthetic").glob("*.py"))
    if kind == "video":           # its frames go on as photos (EXIF focal and the photo layout)
        files.append(here / "readers" / "images.py")
    return sorted(set(files))


def source_key(src, ctx: IngestContext, path: Path | None) -> str:
    """sha256 over the source config, the context, the reader code and the input file contents."""
    h = hashlib.sha256()
    src_fields = {k: v for k, v in dataclasses.asdict(src).items() if k != "benchmark"}  # changes no scene
    h.update(json.dumps({"version": CACHE_VERSION, "src": src_fields, "seed": ctx.seed,
                         "max_image_size": ctx.max_image_size, "png": ctx.png_compress_level},
                        sort_keys=True, default=str).encode())
    for f in code_files(src.kind):
        h.update(f.name.encode() + bytes.fromhex(_file_blake2b(f)))
    if path is not None:
        for f in input_files(path):
            rel = f.relative_to(path) if f.is_relative_to(path) else Path("..") / f.name
            h.update(str(rel).encode() + b"\0" + bytes.fromhex(_file_blake2b(f)))
    return h.hexdigest()


def read_manifest(scenes_root: Path) -> dict:
    """{source name: {"key": str, "scenes": [names]}} of the previous output ({} if none or unreadable)."""
    try:
        data = json.loads((Path(scenes_root) / MANIFEST).read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, json.JSONDecodeError):
        return {}


def cached_scenes(manifest: dict, scenes_root: Path, name: str, key: str) -> list[str] | None:
    """The scene names to reuse for source `name` with `key`, or None (no entry, other key, folder gone)."""
    entry = manifest.get(name)
    if not isinstance(entry, dict) or entry.get("key") != key:
        return None
    scenes = entry.get("scenes")
    if not isinstance(scenes, list) or not all((Path(scenes_root) / s / "scene.json").is_file() for s in scenes):
        return None
    return list(scenes)


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def reuse_scenes(old_root: Path, new_root: Path, scenes: list[str]) -> None:
    """Hard-link (else copy) the folders `old_root/<scene>` into `new_root`."""
    for s in scenes:
        shutil.copytree(Path(old_root) / s, Path(new_root) / s, copy_function=_link_or_copy)

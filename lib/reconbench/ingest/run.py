"""`run_ingest`: turn every configured source into canonical scenes under data/scenes, atomically,
re-reading only the sources whose inputs changed (`reconbench.ingest.cache`)."""

from __future__ import annotations

import json
from pathlib import Path

from tqdm import tqdm

import yaml

from reconbench import scene_views
from reconbench.config import REPO_ROOT
from reconbench.atomic import atomic_dir
from reconbench.ingest import cache
from reconbench.ingest.common import IngestContext, IngestError, log
from reconbench.ingest.config import IngestConfig
from reconbench.ingest.registry import PROCEDURAL_KINDS, get_reader


def reconstruct_sources(dvc_yaml: Path) -> list[str]:
    """dvc.yaml's `vars: - reconstruct_sources: [...]` (the captures with a `reconstruct@<name>` stage)."""
    if not dvc_yaml.is_file():
        return []
    for entry in (yaml.safe_load(dvc_yaml.read_text()) or {}).get("vars") or []:
        if isinstance(entry, dict) and isinstance(entry.get("reconstruct_sources"), list):
            return [str(n) for n in entry["reconstruct_sources"]]
    return []


def sources_index(cfg: IngestConfig, entries: dict[str, dict], also: list[str]) -> dict[str, dict]:
    """{source: {"scenes": [...], "benchmark": bool}} for every configured source (a skipped optional one
    with no scenes) and every name of `also` (dvc.yaml's reconstruct_sources, which may name sources this
    profile does not ingest), so each `reconstruct@<name>` stage finds its digest view."""
    index = {n: {"scenes": [], "benchmark": False} for n in also}
    for src in cfg.sources:
        index[src.name] = {"scenes": list(entries.get(src.name, {}).get("scenes", [])), "benchmark": src.benchmark}
    return index


def run_ingest(cfg: IngestConfig, scenes_root: Path, seed: int, repo_root: Path | None = None,
               reuse: bool = True) -> list[str]:
    """Ingest every source of `cfg` into `scenes_root` and return the scene names written, in order.

    All scenes are built in a temporary folder next to `scenes_root` that replaces it only when
    every source succeeded, so any failure leaves the previous `scenes_root` unchanged. A missing
    path of an optional source is skipped with one log line; of a required source it is an error.
    Relative source paths are resolved against `repo_root` (default: the reconbench checkout).
    With `reuse`, a source whose key (config, seed, image limits, reader code, input file contents)
    equals the one recorded in the previous output is linked from there instead of being re-read.
    """
    scenes_root = Path(scenes_root)
    ctx = IngestContext(seed=seed, max_image_size=cfg.max_image_size, repo_root=Path(repo_root or REPO_ROOT),
                        png_compress_level=cfg.png_compress_level)
    manifest = cache.read_manifest(scenes_root) if reuse else {}
    names: list[str] = []
    entries: dict[str, dict] = {}
    n_reused = 0
    with atomic_dir(scenes_root) as tmp:
        for i, src in enumerate(tqdm(cfg.sources, desc="ingest", unit="source")):
            path = None
            if src.kind not in PROCEDURAL_KINDS:
                path = ctx.resolve(src.path)
                if not path.exists():
                    if src.optional:
                        log.warning("ingest: skipping optional source %r (%s): %s not found", src.name, src.kind, path)
                        continue
                    raise IngestError(f"ingest.sources[{i}] {src.name!r} ({src.kind}): path {src.path!r} "
                                      f"({path}) does not exist; fix the path or set optional: true")
            key = cache.source_key(src, ctx, path)
            produced = cache.cached_scenes(manifest, scenes_root, src.name, key)
            reused = produced is not None and not set(produced) & set(names)
            if reused:
                cache.reuse_scenes(scenes_root, tmp, produced)
                n_reused += 1
            else:
                produced = get_reader(src.kind)(src, tmp, ctx)
            dupes = sorted(set(produced) & set(names))
            if dupes or len(set(produced)) != len(produced):
                raise IngestError(f"source {src.name!r}: duplicate scene name(s) {dupes or produced}")
            missing = [n for n in produced if not (tmp / n / "scene.json").is_file()]
            if missing:
                raise IngestError(f"source {src.name!r} ({src.kind}): reader returned {missing} but wrote no "
                                  f"scene.json for them")
            log.info("ingest: source %r (%s)%s -> %s", src.name, src.kind, " unchanged, reused" if reused else "",
                     ", ".join(produced))
            names.extend(produced)
            entries[src.name] = {"key": key, "scenes": list(produced)}
        (tmp / cache.MANIFEST).write_text(json.dumps(entries, indent=1, sort_keys=True) + "\n")
        index = sources_index(cfg, entries, reconstruct_sources(ctx.repo_root / "dvc.yaml"))
        (tmp / scene_views.SOURCES_INDEX).write_text(json.dumps(index, indent=1, sort_keys=True) + "\n")
        scene_views.write_views(tmp, cache.scene_contents(tmp), index)
    log.info("ingest: %d source(s) reused unchanged, %d read", n_reused, len(entries) - n_reused)
    return names

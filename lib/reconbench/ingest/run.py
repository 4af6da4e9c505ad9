"""`run_ingest`: turn every configured source into canonical scenes under data/scenes, atomically."""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from reconbench.config import REPO_ROOT
from reconbench.atomic import atomic_dir
from reconbench.ingest.common import IngestContext, IngestError, log
from reconbench.ingest.config import IngestConfig
from reconbench.ingest.registry import PROCEDURAL_KINDS, get_reader


def run_ingest(cfg: IngestConfig, scenes_root: Path, seed: int, repo_root: Path | None = None) -> list[str]:
    """Ingest every source of `cfg` into `scenes_root` and return the scene names written, in order.

    All scenes are built in a temporary folder next to `scenes_root` that replaces it only when
    every source succeeded, so any failure leaves the previous `scenes_root` unchanged. A missing
    path of an optional source is skipped with one log line; of a required source it is an error.
    Relative source paths are resolved against `repo_root` (default: the reconbench checkout).
    """
    ctx = IngestContext(seed=seed, max_image_size=cfg.max_image_size, repo_root=Path(repo_root or REPO_ROOT),
                        png_compress_level=cfg.png_compress_level)
    names: list[str] = []
    with atomic_dir(scenes_root) as tmp:
        for i, src in enumerate(tqdm(cfg.sources, desc="ingest", unit="source")):
            if src.kind not in PROCEDURAL_KINDS:
                path = ctx.resolve(src.path)
                if not path.exists():
                    if src.optional:
                        log.warning("ingest: skipping optional source %r (%s): %s not found", src.name, src.kind, path)
                        continue
                    raise IngestError(f"ingest.sources[{i}] {src.name!r} ({src.kind}): path {src.path!r} "
                                      f"({path}) does not exist; fix the path or set optional: true")
            reader = get_reader(src.kind)
            produced = reader(src, tmp, ctx)
            dupes = sorted(set(produced) & set(names))
            if dupes or len(set(produced)) != len(produced):
                raise IngestError(f"source {src.name!r}: duplicate scene name(s) {dupes or produced}")
            missing = [n for n in produced if not (tmp / n / "scene.json").is_file()]
            if missing:
                raise IngestError(f"source {src.name!r} ({src.kind}): reader returned {missing} but wrote no "
                                  f"scene.json for them")
            log.info("ingest: source %r (%s) -> %s", src.name, src.kind, ", ".join(produced))
            names.extend(produced)
    return names

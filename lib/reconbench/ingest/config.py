"""Typed config of the ingest stage (params.yaml section `ingest`).

Example::

    ingest:
      max_image_size: 1600
      sources:
        - {name: ring, kind: synthetic_ring, options: {n_views: 24}}
        - {name: fountain, kind: strecha, path: ../shared/data/strecha_fountain-P11, optional: true}

Source paths are relative to the repo root. Each reader checks its own `options` with a typed
dataclass (see the reader modules), so a misspelt option also fails with the valid keys listed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from reconbench.ingest.registry import PROCEDURAL_KINDS, READERS
from reconbench.scene import check_scene_name


@dataclass
class SourceConfig:
    """One input source. `name` names its scene (or prefixes them when a source yields several)."""

    name: str
    kind: str
    path: str = ""
    optional: bool = False
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in READERS:
            raise ValueError(f"source {self.name!r}: unknown kind {self.kind!r}; valid kinds: {sorted(READERS)}")
        check_scene_name(self.name, "source name")  # it names a folder under data/scenes
        if self.kind not in PROCEDURAL_KINDS and not self.path:
            raise ValueError(f"source {self.name!r} (kind {self.kind}) needs a `path`")


@dataclass
class IngestConfig:
    """The ingest section: the sources, and limits applied to every image source."""

    sources: list[SourceConfig] = field(default_factory=list)
    max_image_size: int = 1600          # long side in pixels; larger images are downscaled, K scaled to match
    png_compress_level: int = 3         # 0-9; 3 is ~3x faster to write than PIL's 6 for ~10% larger files

    def __post_init__(self) -> None:
        if self.max_image_size < 16:
            raise ValueError(f"max_image_size must be at least 16 pixels, got {self.max_image_size}")
        if not 0 <= self.png_compress_level <= 9:
            raise ValueError(f"png_compress_level must be 0-9, got {self.png_compress_level}")
        names = [s.name for s in self.sources]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"duplicate source name(s) {dupes}; every source needs its own name")

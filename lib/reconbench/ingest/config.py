"""Typed config of the ingest stage (params.yaml section `ingest`).

Example::

    ingest:
      max_image_size: 1600
      video_frames: 24
      sources:
        - {name: ring, kind: synthetic_ring, options: {n_views: 24}}
        - {name: fountain, kind: strecha, path: ../shared/data/strecha_fountain-P11, optional: true}

Source paths are relative to the repo root. Each reader checks its own `options` with a typed
dataclass (see the reader modules), so a misspelt option also fails with the valid keys listed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from reconbench.ingest.readers.video import DEFAULT_FRAMES, MAX_FRAMES, MIN_CLIP_FRAMES
from reconbench.ingest.registry import PROCEDURAL_KINDS, READERS
from reconbench.scene import check_scene_name


@dataclass
class SourceConfig:
    """One input source. `name` names its scene (or prefixes them when a source yields several).

    `benchmark: false` marks a capture that no family reads (what `reconbench ingest` adds): its scenes
    are left out of data/scenes/.benchmark.json, the file the family stages depend on, so adding or
    changing it re-runs only its own `reconstruct@<name>` stage and the report. A family configured to read
    such a scene stops with an error naming the source."""

    name: str
    kind: str
    path: str = ""
    optional: bool = False
    options: dict[str, Any] = field(default_factory=dict)
    benchmark: bool = True

    def __post_init__(self) -> None:
        if self.kind not in READERS:
            raise ValueError(f"source {self.name!r}: unknown kind {self.kind!r}; valid kinds: {sorted(READERS)}")
        check_scene_name(self.name, "source name")  # it names a folder under data/scenes
        if self.kind not in PROCEDURAL_KINDS and not self.path:
            raise ValueError(f"source {self.name!r} (kind {self.kind}) needs a `path`")


@dataclass
class IngestConfig:
    """The ingest section: the sources, and limits applied to every image source.

    `video_frames` is how many frames a `video` source keeps per clip (the sharpest of each of that many
    equal time bins, capped by the clip's frame count) unless the source sets its own option `frames`.
    """

    sources: list[SourceConfig] = field(default_factory=list)
    max_image_size: int = 1600          # long side in pixels; larger images are downscaled, K scaled to match
    png_compress_level: int = 3         # 0-9; 3 is ~3x faster to write than PIL's 6 for ~10% larger files
    video_frames: int = DEFAULT_FRAMES  # frames kept per video clip (see the class docstring)

    def __post_init__(self) -> None:
        if self.max_image_size < 16:
            raise ValueError(f"max_image_size must be at least 16 pixels, got {self.max_image_size}")
        if not 0 <= self.png_compress_level <= 9:
            raise ValueError(f"png_compress_level must be 0-9, got {self.png_compress_level}")
        if not MIN_CLIP_FRAMES <= self.video_frames <= MAX_FRAMES:
            raise ValueError(f"video_frames must be {MIN_CLIP_FRAMES}-{MAX_FRAMES} (frames kept per clip), "
                             f"got {self.video_frames}")
        for s in self.sources:
            # into the source's own options (its setting wins), which the ingest cache key hashes
            if s.kind == "video" and "frames" not in (s.options or {}):
                s.options = {**(s.options or {}), "frames": self.video_frames}
        names = [s.name for s in self.sources]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"duplicate source name(s) {dupes}; every source needs its own name")

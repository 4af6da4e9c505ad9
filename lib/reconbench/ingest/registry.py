"""The reader registry, as data: source kind -> "module:function" (imported only when used).

Each reader has the signature ``fn(src: SourceConfig, scenes_root: Path, ctx: IngestContext) -> list[str]``:
it writes one or more canonical scenes ``scenes_root/<name>/`` and returns their names.
Adding a source kind is one entry here plus its module.
"""

from __future__ import annotations

import importlib
from typing import Callable

READERS: dict[str, str] = {
    "images": "reconbench.ingest.readers.images:read_images",
    "strecha": "reconbench.ingest.readers.strecha:read_strecha",
    "middlebury_mvs": "reconbench.ingest.readers.middlebury:read_middlebury_mvs",
    "middlebury_stereo": "reconbench.ingest.readers.middlebury:read_middlebury_stereo",
    "rgbd": "reconbench.ingest.readers.rgbd:read_rgbd",
    "pointcloud": "reconbench.ingest.readers.pointcloud:read_pointcloud",
    "colmap": "reconbench.ingest.readers.colmap:read_colmap",
    "synthetic_ring": "reconbench.synthetic.ring_scene:ingest",
    "synthetic_trees": "reconbench.synthetic.trees:ingest",
    "synthetic_tabletop": "reconbench.synthetic.tabletop:ingest",
    "synthetic_dark_ring": "reconbench.synthetic.dark_ring:ingest",
    "synthetic_room": "reconbench.synthetic.room:ingest",
}

# Procedural kinds generate their scene from options alone; every other kind reads `path`.
PROCEDURAL_KINDS: frozenset[str] = frozenset({"synthetic_ring", "synthetic_trees", "synthetic_tabletop",
                                              "synthetic_dark_ring", "synthetic_room"})


def get_reader(kind: str) -> Callable:
    """Import and return the reader function of `kind`; unknown kind -> KeyError listing valid kinds."""
    if kind not in READERS:
        raise KeyError(f"unknown source kind {kind!r}; valid kinds: {sorted(READERS)}")
    module_name, func_name = READERS[kind].split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise ImportError(f"source kind {kind!r}: cannot import {module_name} ({e})") from e
    try:
        return getattr(module, func_name)
    except AttributeError as e:
        raise ImportError(f"source kind {kind!r}: {module_name} has no function {func_name}") from e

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
    "video": "reconbench.ingest.readers.video:read_video",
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


# The typed options dataclass of each kind (what its reader builds from `options`), so params can be
# checked before the ingest stage runs; a dict value maps option keys to their own dataclasses.
OPTIONS: dict[str, str | dict[str, str]] = {
    "images": "reconbench.ingest.readers.images:ImagesOptions",
    "video": "reconbench.ingest.readers.video:VideoOptions",
    "strecha": "reconbench.ingest.readers.strecha:StrechaOptions",
    "middlebury_mvs": "reconbench.ingest.readers.middlebury:MiddleburyMVSOptions",
    "middlebury_stereo": "reconbench.ingest.readers.middlebury:MiddleburyStereoOptions",
    "rgbd": "reconbench.ingest.readers.rgbd:RGBDOptions",
    "pointcloud": "reconbench.ingest.readers.pointcloud:PointCloudOptions",
    "colmap": "reconbench.ingest.readers.colmap:ColmapOptions",
    "synthetic_ring": "reconbench.synthetic.ring_scene:RingSceneConfig",
    "synthetic_trees": {"trees": "reconbench.synthetic.trees:TreeGenConfig",
                        "render": "reconbench.synthetic.trees:RenderConfig"},
    "synthetic_tabletop": "reconbench.synthetic.tabletop:TabletopConfig",
    "synthetic_dark_ring": "reconbench.synthetic.dark_ring:DarkRingConfig",
    "synthetic_room": "reconbench.synthetic.room:RoomConfig",
}


def _import(ref: str):
    module_name, name = ref.split(":")
    return getattr(importlib.import_module(module_name), name)


def check_options(src) -> None:
    """Build the typed options of source `src` (a SourceConfig) as its reader will: ConfigError (one line,
    naming the source and key) for an unknown key or a value of the wrong type."""
    from reconbench.config import ConfigError, from_dict

    ref = OPTIONS.get(src.kind)
    where = f"ingest source {src.name!r} ({src.kind}) options"
    if ref is None:
        return
    if isinstance(ref, str):
        from_dict(_import(ref), dict(src.options or {}), where)
        return
    opts = src.options or {}
    unknown = sorted(set(opts) - set(ref))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; valid keys: {sorted(ref)}")
    for key, sub in ref.items():
        from_dict(_import(sub), opts.get(key, {}), f"{where}.{key}")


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

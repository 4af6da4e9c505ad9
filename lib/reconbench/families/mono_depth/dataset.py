"""dataset@mono_depth: RGB-D samples of every procedural and real scene at one CPU-sized resolution.

Renders the procedural rooms (`mono_depth.rooms`) as canonical scenes in a scratch folder (dropped once
packed: thousands of small files in a DVC output slow every `dvc repro`; ingest kind `synthetic_room`
writes the same rooms as scenes for a look), then takes every view of the rooms, of the ingested
tabletops (the MVS family's scenes) and of the other procedural scenes in `data.train_kinds`, plus the
ingested real RGB-D frames (kind `rgbd`), resizes each to `data.height x data.width` and writes

    <dataset>/{train,val,test,tabletop,real}.npz    rgb uint8, depth float32 (NaN unknown), scene, view
    <dataset>/manifest.parquet                       one row per frame: split, scene, kind, view, valid_share,
                                                     source (the ingest source that made the scene)
    <dataset>/train_features_vgg16.npz               (data.pretrained_features) the frozen VGG16's relu3_3 /
                                                     relu4_3 maps of each training frame and its mirror

Splits are by scene (no scene in two splits): rooms -> train / val / test; tabletops -> train / val /
`tabletop` (the MVS test scenes); train_kinds -> train; real frames -> `real` (never trained on).
A frame without enough valid depth (or with NaN / inf only) is skipped with a log line naming it.
The whole folder is replaced atomically at the end: a failed run keeps the previous dataset.
"""

from __future__ import annotations

import logging
import shutil

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from reconbench.atomic import atomic_dir, atomic_path
from reconbench.families.mono_depth.config import MonoDepthConfig
from reconbench.families.mono_depth.data import FEATURES, SPLITS, DepthArrays, clean_depth, load_split, resize_sample, save_split
from reconbench.scene import Scene, list_scenes
from reconbench.scene_views import only_benchmark
from reconbench.synthetic.room import write_room

log = logging.getLogger("reconbench.families.mono_depth")


def split_by_scene(names: list[str], n_test: int, n_val: int) -> dict[str, str]:
    """Sorted scene names -> {name: "train" | "val" | "test"}: the last n_test test, n_val before them val.

    >>> split_by_scene(["a", "b", "c", "d"], 1, 1)
    {'a': 'train', 'b': 'train', 'c': 'val', 'd': 'test'}
    """
    names = sorted(names)
    n = len(names)
    out = {}
    for i, s in enumerate(names):
        out[s] = "test" if i >= n - n_test else "val" if i >= n - n_test - n_val else "train"
    return out


def scene_frames(scene: Scene, height: int, width: int, max_depth: float, min_valid: float
                 ) -> list[tuple[int, np.ndarray, np.ndarray, float]]:
    """Every usable view of a scene -> [(view, rgb (H,W,3), depth (H,W), valid share)]; skips are logged."""
    out = []
    for i, _ in enumerate(scene.image_paths()):
        depth = scene.load_depth(i)
        if depth is None:
            log.warning("skipping %s view %d: no depth/%04d.npy", scene.name, i, i)
            continue
        depth = clean_depth(depth, max_depth)
        valid = float(np.isfinite(depth).mean())
        if valid < min_valid:
            log.warning("skipping %s view %d: only %.1f%% of its depth is valid (finite, > 0, <= %g m; "
                        "min_valid_share %.2f)", scene.name, i, 100 * valid, max_depth, min_valid)
            continue
        rgb, d = resize_sample(scene.load_image(i), depth, height, width)
        share = float(np.isfinite(d).mean())
        if share < min_valid:
            log.warning("skipping %s view %d: no valid depth left at %dx%d", scene.name, i, width, height)
            continue
        out.append((i, rgb, d, share))
    return out


def _source(sc: Scene) -> str:
    return str((sc.info.extra or {}).get("source") or sc.name)


def real_splits(real: list[Scene], train_sources: list[str], every: int) -> dict[str, tuple[str, Scene]]:
    """Real RGB-D scenes -> {name: (split, scene)}: "real" (a test set), except that frame k (natural name
    order) of a source in `train_sources` goes to "train" unless k % every == 0 (held out)."""
    import re

    def natural(name: str) -> list:
        return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]

    out, by_source = {}, {}
    for sc in real:
        by_source.setdefault(_source(sc), []).append(sc)
    for src, scenes in by_source.items():
        for k, sc in enumerate(sorted(scenes, key=lambda s: natural(s.name))):
            out[sc.name] = ("train" if src in train_sources and k % every else "real", sc)
    return out


def write_feature_cache(folder, train: DepthArrays) -> None:
    """The frozen VGG16's encoder maps of every training frame and its mirror (pretrained.extract_features)."""
    from reconbench import pretrained
    from reconbench.families.mono_depth.registry import ENCODER_TAPS

    net = pretrained.vgg16_features()
    feats = pretrained.extract_features(net, train.rgb, ENCODER_TAPS, progress=True)
    pretrained.save_feature_cache(folder / FEATURES, "vgg16", feats, train.rgb)
    log.info("mono_depth dataset: frozen VGG16 features of %d training frames (%.0f MB)", len(train),
             sum(v.nbytes for v in feats.values()) / 2**20)


def build(cfg: MonoDepthConfig, ctx) -> dict[str, int]:
    """Write the dataset folder (see the module docstring) -> frames per split."""
    dc = cfg.data
    with atomic_dir(ctx.dataset) as tmp:
        rooms_root = tmp / "rooms"
        rooms_root.mkdir()
        rcfg = cfg.rooms
        import dataclasses

        rcfg = dataclasses.replace(rcfg, seed=int(rcfg.seed) + 1000 * int(ctx.seed))
        for s in tqdm(range(rcfg.n_scenes), desc="render rooms", mininterval=2.0):
            d = rooms_root / f"room_{s:02d}"
            d.mkdir()
            write_room(rcfg, s, d, f"room_{s:02d}")
        rooms = list_scenes(rooms_root)
        ingested = only_benchmark(ctx.scenes, list_scenes(ctx.scenes))   # not `benchmark: false` captures
        tabletops = [s for s in ingested if s.info.kind == dc.tabletop_kind]
        split_of: dict[str, tuple[str, Scene]] = {}
        for s, sp in split_by_scene([r.name for r in rooms], dc.room_test, dc.room_val).items():
            split_of[s] = (sp, next(r for r in rooms if r.name == s))
        for s, sp in split_by_scene([t.name for t in tabletops], dc.tabletop_test, dc.tabletop_val).items():
            split_of[s] = ("tabletop" if sp == "test" else sp, next(t for t in tabletops if t.name == s))
        real = [sc for sc in ingested if sc.info.kind == dc.real_kind and sc.info.kind not in dc.train_kinds]
        for sc in ingested:
            if sc.info.kind in dc.train_kinds:
                split_of[sc.name] = ("train", sc)
        split_of.update(real_splits(real, dc.real_train_sources, dc.real_holdout_every))
        if not any(sp == "real" for sp, _ in split_of.values()):
            log.warning("no ingested scene of kind %r: the real-frame test set is empty", dc.real_kind)
        rows, per_split = [], {k: [] for k in SPLITS}
        for name in sorted(split_of):
            sp, sc = split_of[name]
            for view, rgb, d, share in scene_frames(sc, dc.height, dc.width, dc.max_depth, dc.min_valid_share):
                per_split[sp].append((name, view, rgb, d))
                rows.append({"split": sp, "scene": name, "kind": sc.info.kind, "view": view, "valid_share": share,
                             "source": _source(sc)})
        if not per_split["train"]:
            raise ValueError("mono_depth: no training frames (no rooms, tabletops or train_kinds scenes with depth); "
                             "check mono_depth.rooms.n_scenes and the ingest sources")
        counts = {}
        for sp, frames in per_split.items():
            H, W = dc.height, dc.width
            arrays = DepthArrays(np.stack([f[2] for f in frames]) if frames else np.zeros((0, H, W, 3), np.uint8),
                                 np.stack([f[3] for f in frames]) if frames else np.zeros((0, H, W), np.float32),
                                 np.array([f[0] for f in frames], dtype=str), np.array([f[1] for f in frames], np.int64))
            save_split(tmp, sp, arrays)
            counts[sp] = len(frames)
        if dc.pretrained_features:
            write_feature_cache(tmp, load_split(tmp, "train"))
        with atomic_path(tmp / "manifest.parquet") as p:
            pd.DataFrame(rows, columns=["split", "scene", "kind", "view", "valid_share", "source"]).to_parquet(p, index=False)
        shutil.rmtree(rooms_root)
    log.info("mono_depth dataset: %s", ", ".join(f"{k} {v}" for k, v in counts.items()))
    return counts

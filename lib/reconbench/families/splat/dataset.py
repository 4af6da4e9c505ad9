"""dataset@splat: tabletop scenes (with class / instance masks) and real posed scenes as view arrays.

Every view is resized to S x S (S = data.image_size; K scaled per axis) and stored once; episodes
(context + target views) are drawn from them at training and evaluation time (`episode_views`).
Splits are by scene: the last `test_scenes` sorted tabletop scenes test, the `val_scenes` before
them validate, the rest train; real scenes (`real`) are only evaluated (cross-dataset, never trained).

    data/datasets/splat/{train,val,test,real}.npz   images uint8 [N, S, S, 3], depth float32 [N, S, S]
        (NaN unknown), cls / inst uint8 [N, S, S] (255 = unlabelled), viewmats float32 [N, 4, 4]
        (world-to-camera), Ks float32 [N, 3, 3] (rasterizer convention: pixel u's centre at u + 0.5),
        scene int32 [N] (index into the manifest's scene list of that split), view int32 [N]
    data/datasets/splat/manifest.json               scenes per split, sizes, class names
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from PIL import Image

from reconbench.atomic import atomic_path, write_json
from reconbench.geometry import resize_nearest, scale_intrinsics
from reconbench.scene import Camera, Scene, SceneError, list_scenes, read_cameras
from reconbench.scene_views import only_benchmark, require_benchmark
from reconbench.families.splat.data import FIELDS, SPLITS, UNLABELLED, Views, load_views  # noqa: F401  (re-exported)
from reconbench.synthetic.tabletop import CLASSES

log = logging.getLogger("reconbench.splat.dataset")


class DatasetError(ValueError):
    pass


def raster_K(cam: Camera, size: int) -> np.ndarray:
    """K (3, 3) of `cam` for its image resized to size x size, in the rasterizer's pixel convention.

    Scene cameras put pixel centres at integer coordinates (`geometry.scale_intrinsics`); the
    rasterizer (gsplat) at u + 0.5, so the principal point moves by half a pixel.
    """
    K = scale_intrinsics(cam.K, size / cam.width, size / cam.height)
    K[:2, 2] += 0.5
    return K


def resize_rgb(img: np.ndarray, size: int) -> np.ndarray:
    return np.asarray(Image.fromarray(img).convert("RGB").resize((size, size), Image.Resampling.BOX))


def scene_views(sc: Scene, cams: list[Camera], size: int) -> dict[str, np.ndarray]:
    """Arrays of one scene's views (those with an image and a camera)."""
    paths = {int(p.stem): p for p in sc.image_paths() if p.stem.isdigit()}
    unposed = sorted(set(paths) - {c.view for c in cams})
    if unposed:
        log.warning("scene %s: view(s) %s have no camera (no pose); skipped", sc.name, unposed[:10])
    rows = {k: [] for k in FIELDS if k != "scene"}
    for cam in cams:
        if cam.view not in paths:
            log.warning("scene %s: view %d has a camera but no image; skipped", sc.name, cam.view)
            continue
        img = np.asarray(Image.open(paths[cam.view]).convert("RGB"))
        if img.shape[:2] != (cam.height, cam.width):
            raise DatasetError(f"{paths[cam.view]}: image is {img.shape[1]}x{img.shape[0]} but its camera says "
                               f"{cam.width}x{cam.height}; re-run ingest")
        depth = sc.load_depth(cam.view)
        masks = sc.load_masks(cam.view)
        rows["images"].append(resize_rgb(img, size))
        rows["depth"].append(resize_nearest(depth, size, size).astype(np.float32) if depth is not None
                             else np.full((size, size), np.nan, np.float32))
        rows["cls"].append(resize_nearest(masks[0], size, size) if masks else np.full((size, size), UNLABELLED, np.uint8))
        rows["inst"].append(resize_nearest(masks[1], size, size) if masks else np.full((size, size), UNLABELLED, np.uint8))
        rows["viewmats"].append(cam.world_to_cam.astype(np.float32))
        rows["Ks"].append(raster_K(cam, size).astype(np.float32))
        rows["view"].append(cam.view)
    return {k: np.stack(v) for k, v in rows.items()} if rows["images"] else {}


def split_tabletop(names: list[str], val: int, test: int) -> dict[str, list[str]]:
    names = sorted(names)
    if len(names) < val + test + 1:
        raise DatasetError(f"splat: {len(names)} tabletop scene(s) cannot fill val={val}, test={test} and a train "
                           "split; raise the tabletop n_scenes or lower splat.data.val_scenes / test_scenes")
    n_train = len(names) - val - test
    return {"train": names[:n_train], "val": names[n_train:n_train + val], "test": names[n_train + val:]}


def _cameras(sc: Scene, poses_root: Path, source: str) -> list[Camera]:
    if source == "sfm":
        cams = read_cameras(poses_root / sc.name / "cameras.parquet")
    else:
        cams = sc.cameras()
    if not cams:
        raise SceneError(f"scene {sc.name!r}: no {source} cameras; the splat family needs posed views")
    return cams


def build(cfg, ctx) -> dict:
    """Write the split arrays and manifest.json under ctx.dataset (atomically, manifest last)."""
    dc = cfg.data
    scenes = {s.name: s for s in list_scenes(ctx.scenes)}
    tabletop = only_benchmark(ctx.scenes, [n for n, s in scenes.items() if s.info.kind == "synthetic_tabletop"])
    if not tabletop:
        raise DatasetError(f"{ctx.scenes}: no scene of kind synthetic_tabletop; add a synthetic_tabletop source "
                           "to ingest.sources (the splat family trains on its labelled views)")
    assignment = split_tabletop(tabletop, dc.val_scenes, dc.test_scenes)
    real = []
    for name in dc.real_scenes:
        if name not in scenes:
            log.info("splat: real scene %s is not ingested (optional source missing?); skipped", name)
            continue
        try:
            require_benchmark(ctx.scenes, name, "splat.data.real_scenes")
        except ValueError as e:
            raise DatasetError(str(e)) from None
        real.append(name)
    assignment["real"] = real
    out = Path(ctx.dataset)
    out.mkdir(parents=True, exist_ok=True)
    manifest = {"image_size": dc.image_size, "classes": list(CLASSES), "splits": {}}
    for split in SPLITS:
        parts, names = [], []
        for name in assignment[split]:
            sc = scenes[name]
            try:
                arrays = scene_views(sc, _cameras(sc, Path(ctx.poses), dc.poses_source if split == "real" else "gt"),
                                     dc.image_size)
            except SceneError as e:
                if split == "real":
                    log.warning("splat: real scene %s skipped: %s", name, e)
                    continue
                raise
            if not arrays:
                log.warning("splat: scene %s has no usable views; skipped", name)
                continue
            if split != "real" and not (arrays["cls"] != UNLABELLED).any():
                raise DatasetError(f"scene {name!r} has no masks/ (class, instance); re-run ingest with this version "
                                   "of the tabletop generator")
            arrays["scene"] = np.full(len(arrays["view"]), len(names), np.int32)
            parts.append(arrays)
            names.append(name)
        merged = {k: np.concatenate([p[k] for p in parts]) if parts else np.zeros((0,)) for k in FIELDS}
        with atomic_path(out / f"{split}.npz") as tmp:
            np.savez(tmp, **merged)
        manifest["splits"][split] = {"scenes": names, "views": int(sum(len(p["view"]) for p in parts))}
    write_json(out / "manifest.json", manifest)
    log.info("splat dataset: %s", {k: v["views"] for k, v in manifest["splits"].items()})
    return manifest

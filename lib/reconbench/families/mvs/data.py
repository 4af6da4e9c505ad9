"""On-disk MVS samples (written by dataset.py) and their loader, the contract with models/train.

Layout of `data/datasets/mvs/`::

    splits.json          {split: {kind, samples, height, width, scenes}}; kind synthetic | real | stereo
    manifest.parquet     one row per sample: split, index, scene, ref_view, src_views, src_scores,
                         neighbors, depth_min, depth_max, height, width, kind, disp_scale
    arrays/<split>.npz   images uint8 (N,V,3,H,W), intrinsics (N,V,3,3), extrinsics (N,V,4,4),
                         depth_gt float32 (N,H,W) NaN = unknown, depth_min/depth_max (N,)

Splits: `train`, `val`, `test` (tabletop scenes, split by scene) and one split per real scene,
named after it (e.g. `fountain-P11`, `cones`). In the real and test splits every view of a scene is
the reference of one sample, so `scene_views` gives all views of a scene for fusion.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from reconbench.atomic import atomic_path


class DatasetError(ValueError):
    """The MVS dataset on disk is missing or malformed; the message names the file and the fix."""


@dataclass
class MVSBatchArrays:
    """N samples of V views each (view 0 the reference), numpy.

    images (N,V,3,H,W) float32 in [0,1]; intrinsics (N,V,3,3) at (H,W); extrinsics (N,V,4,4)
    world-to-camera; depth_min, depth_max (N,) the hypothesis range; depth_gt (N,H,W) z-depth,
    NaN = unknown; scene (N,) str; ref_view (N,) int; src_views (N,V-1) int; neighbors (N,K) int,
    -1 padded (views for fusion); disp_scale (N,) f*baseline for stereo samples (disparity = disp_scale
    / depth), NaN otherwise.
    """

    images: np.ndarray
    intrinsics: np.ndarray
    extrinsics: np.ndarray
    depth_min: np.ndarray
    depth_max: np.ndarray
    depth_gt: np.ndarray
    scene: np.ndarray
    ref_view: np.ndarray
    src_views: np.ndarray
    neighbors: np.ndarray
    disp_scale: np.ndarray

    def __len__(self) -> int:
        return len(self.images)

    def select(self, idx) -> "MVSBatchArrays":
        """The samples at `idx` (an index array, a slice or a boolean mask)."""
        return MVSBatchArrays(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def scenes(self) -> list[str]:
        return sorted(set(self.scene.tolist()))

    def scene_indices(self, scene: str) -> np.ndarray:
        """Indices of the samples of `scene`, ordered by reference view."""
        idx = np.flatnonzero(self.scene == scene)
        return idx[np.argsort(self.ref_view[idx], kind="stable")]


def scene_views(arrays: MVSBatchArrays, scene: str) -> dict[str, np.ndarray]:
    """Every view of `scene` that is a sample's reference -> {view (M,), images (M,3,H,W),
    intrinsics (M,3,3), extrinsics (M,4,4), depth_gt (M,H,W), neighbors (M,K), index (M,) sample indices}."""
    idx = arrays.scene_indices(scene)
    if len(idx) == 0:
        raise DatasetError(f"scene {scene!r} has no samples in this split; scenes here: {arrays.scenes()}")
    return {"view": arrays.ref_view[idx], "images": arrays.images[idx, 0], "intrinsics": arrays.intrinsics[idx, 0],
            "extrinsics": arrays.extrinsics[idx, 0], "depth_gt": arrays.depth_gt[idx],
            "neighbors": arrays.neighbors[idx], "index": idx}


# ----------------------------------------------------------------------------- writing (dataset.py)

def write_split(dataset_dir: Path, split: str, arrays: MVSBatchArrays) -> None:
    """Write arrays/<split>.npz atomically (images as uint8)."""
    with atomic_path(Path(dataset_dir) / "arrays" / f"{split}.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, images=np.round(np.clip(arrays.images, 0, 1) * 255).astype(np.uint8),
                     intrinsics=arrays.intrinsics.astype(np.float32), extrinsics=arrays.extrinsics.astype(np.float32),
                     depth_min=arrays.depth_min.astype(np.float32), depth_max=arrays.depth_max.astype(np.float32),
                     depth_gt=arrays.depth_gt.astype(np.float32))


def write_manifest(dataset_dir: Path, rows: list[dict], splits: dict[str, dict]) -> None:
    """manifest.parquet (one row per sample) and splits.json, atomically."""
    dataset_dir = Path(dataset_dir)
    table = pa.table({
        "split": pa.array([r["split"] for r in rows], pa.string()),
        "index": pa.array([r["index"] for r in rows], pa.int32()),
        "scene": pa.array([r["scene"] for r in rows], pa.string()),
        "kind": pa.array([r["kind"] for r in rows], pa.string()),
        "ref_view": pa.array([r["ref_view"] for r in rows], pa.int32()),
        "src_views": pa.array([list(map(int, r["src_views"])) for r in rows], pa.list_(pa.int32())),
        "src_scores": pa.array([list(map(float, r["src_scores"])) for r in rows], pa.list_(pa.float64())),
        "neighbors": pa.array([list(map(int, r["neighbors"])) for r in rows], pa.list_(pa.int32())),
        "depth_min": pa.array([float(r["depth_min"]) for r in rows], pa.float64()),
        "depth_max": pa.array([float(r["depth_max"]) for r in rows], pa.float64()),
        "height": pa.array([r["height"] for r in rows], pa.int32()),
        "width": pa.array([r["width"] for r in rows], pa.int32()),
        "disp_scale": pa.array([float(r.get("disp_scale", np.nan)) for r in rows], pa.float64()),
    })
    with atomic_path(dataset_dir / "manifest.parquet") as tmp:
        pq.write_table(table, tmp)
    with atomic_path(dataset_dir / "splits.json") as tmp:
        tmp.write_text(json.dumps(splits, indent=2, sort_keys=True) + "\n")


# ----------------------------------------------------------------------------- reading

def list_splits(dataset_dir: str | Path) -> dict[str, dict]:
    """splits.json -> {split: {kind, samples, height, width, scenes}}."""
    p = Path(dataset_dir) / "splits.json"
    if not p.is_file():
        raise DatasetError(f"{p}: missing; run the dataset@mvs stage (dvc repro dataset@mvs)")
    return json.loads(p.read_text())


def read_manifest(dataset_dir: str | Path, split: str | None = None) -> list[dict]:
    p = Path(dataset_dir) / "manifest.parquet"
    if not p.is_file():
        raise DatasetError(f"{p}: missing; run the dataset@mvs stage")
    rows = pq.read_table(p).to_pylist()
    return [r for r in rows if split is None or r["split"] == split]


def load_samples(dataset_dir: str | Path, split: str) -> MVSBatchArrays:
    """All samples of `split` (see module doc) as MVSBatchArrays; checks shapes and ranges.

    Raises DatasetError naming the file (and the sample) when something is inconsistent.
    """
    dataset_dir = Path(dataset_dir)
    splits = list_splits(dataset_dir)
    if split not in splits:
        raise DatasetError(f"{dataset_dir}: no split {split!r}; available: {sorted(splits)}")
    rows = sorted(read_manifest(dataset_dir, split), key=lambda r: r["index"])
    path = dataset_dir / "arrays" / f"{split}.npz"
    if not path.is_file():
        raise DatasetError(f"{path}: missing although splits.json lists {split!r}; re-run dataset@mvs")
    with np.load(path) as z:
        raw = {k: z[k] for k in z.files}
    n = len(rows)
    if raw["images"].shape[0] != n or [r["index"] for r in rows] != list(range(n)):
        raise DatasetError(f"{path}: holds {raw['images'].shape[0]} samples but the manifest lists {n} for "
                           f"{split!r}; the dataset is stale, re-run dataset@mvs")
    V = raw["images"].shape[1]
    k = max([len(r["neighbors"]) for r in rows] + [1])
    neighbors = np.full((n, k), -1, np.int64)
    for i, r in enumerate(rows):
        neighbors[i, : len(r["neighbors"])] = r["neighbors"]
    arrays = MVSBatchArrays(
        images=raw["images"].astype(np.float32) / 255.0,
        intrinsics=raw["intrinsics"], extrinsics=raw["extrinsics"],
        depth_min=raw["depth_min"], depth_max=raw["depth_max"], depth_gt=raw["depth_gt"],
        scene=np.array([r["scene"] for r in rows], dtype=object),
        ref_view=np.array([r["ref_view"] for r in rows], np.int64),
        src_views=np.array([r["src_views"] for r in rows], np.int64).reshape(n, V - 1),
        neighbors=neighbors,
        disp_scale=np.array([r["disp_scale"] if r["disp_scale"] is not None else np.nan for r in rows], np.float64))
    bad = np.flatnonzero(~(np.isfinite(arrays.depth_min) & (arrays.depth_min > 0) & (arrays.depth_max > arrays.depth_min)))
    if len(bad):
        i = int(bad[0])
        raise DatasetError(f"{path}: sample {rows[i]['scene']}/view{rows[i]['ref_view']} has depth range "
                           f"[{arrays.depth_min[i]}, {arrays.depth_max[i]}]; re-run dataset@mvs")
    return arrays

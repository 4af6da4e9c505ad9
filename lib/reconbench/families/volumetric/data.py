"""The volumetric dataset loader that the models, the training and the evaluation share.

`load_split(dataset_dir, split)` returns a `VoxelSplit`: numpy arrays with one row per sample, in
the view-aligned object frame (grids indexed [z, y, x]), as written by `dataset.build`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

SPLITS = ("train", "val", "test")


class DataError(ValueError):
    """The dataset on disk is missing or malformed; the message names the file and the fix."""


@dataclass
class VoxelSplit:
    """One split of the volumetric dataset (N samples, grid G, image S, points P).

    partial:        (N, G, G, G) float32 in {0, 0.5, 1}: the D3D input (occupied 1, unknown 0.5, free 0)
    unknown_mask:   (N, G, G, G) bool: voxels unknown in the input
    target:         (N, G, G, G) uint8: ground truth (skeleton or full tree, see meta["target"])
    image_leafy:    (N, C, S, S) float32: the D2D input from the leafy tree's view
    image_leafless: (N, C, S, S) float32: the same view of the leafless tree
    points:         (N, P, 3) float32: surface points of the leafless tree in [0, 1]^3 (grid cube)
    tree_id, species, view: (N,) arrays; sample: (N,) sample names
    partial_scan, unknown_mask_scan, target_scan: the scan-like D3D input (a simulated laser scan seen
                    from the same view, data.scan) and its target (the voxelised full scan); None when the
                    dataset was built without data.scan.enabled. `for_input("scan")` swaps them in.
    """

    partial: np.ndarray
    unknown_mask: np.ndarray
    target: np.ndarray
    image_leafy: np.ndarray
    image_leafless: np.ndarray
    points: np.ndarray
    tree_id: np.ndarray
    species: np.ndarray
    view: np.ndarray
    sample: np.ndarray
    partial_scan: np.ndarray | None = None
    unknown_mask_scan: np.ndarray | None = None
    target_scan: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.target)

    @property
    def grid(self) -> int:
        return int(self.target.shape[1])

    def subset(self, idx) -> "VoxelSplit":
        """The samples at `idx` (index array, slice or boolean mask) as a new VoxelSplit."""
        return VoxelSplit(**{k: None if getattr(self, k) is None else getattr(self, k)[idx]
                             for k in self.__dataclass_fields__})

    def for_input(self, kind: str) -> "VoxelSplit":
        """The split a run with D3D input `kind` reads: "render" (self) or "scan" (partial, unknown_mask and
        target replaced by their scan-like versions)."""
        if kind == "render":
            return self
        if kind != "scan":
            raise DataError(f"unknown D3D input kind {kind!r}; use 'render' or 'scan'")
        if self.partial_scan is None:
            raise DataError("the dataset has no scan-like inputs; set volumetric.data.scan.enabled: true and rebuild "
                            "it (dvc repro dataset@volumetric), or give the run input: render")
        return dataclasses.replace(self, partial=self.partial_scan, unknown_mask=self.unknown_mask_scan,
                                   target=self.target_scan)


def _meta_path(dataset_dir: Path) -> Path:
    p = Path(dataset_dir) / "meta.json"
    if not p.is_file():
        raise DataError(f"{p}: missing; build the dataset first (dvc repro dataset@volumetric)")
    return p


def read_meta(dataset_dir: str | Path) -> dict:
    """The dataset's meta.json (grid, origin, pitch, extent, encoding, difficulty, ...)."""
    return json.loads(_meta_path(Path(dataset_dir)).read_text())


def grid_meta(dataset_dir: str | Path) -> dict:
    """{"origin": [x, y, z] corner of the voxel cube, "pitch": voxel edge, "G": voxels per side, "extent": cube side}."""
    m = read_meta(dataset_dir)
    return {"origin": m["origin"], "pitch": m["pitch"], "G": m["grid"], "extent": m["extent"]}


def read_manifest(dataset_dir: str | Path) -> pd.DataFrame:
    p = Path(dataset_dir) / "manifest.parquet"
    if not p.is_file():
        raise DataError(f"{p}: missing; build the dataset first (dvc repro dataset@volumetric)")
    return pd.read_parquet(p)


def load_split(dataset_dir: str | Path, split: str) -> VoxelSplit:
    """All samples of `split` ("train", "val" or "test"), in manifest order."""
    if split not in SPLITS:
        raise DataError(f"unknown split {split!r}; valid splits: {list(SPLITS)}")
    dataset_dir = Path(dataset_dir)
    man = read_manifest(dataset_dir)
    man = man[man.split == split]
    if man.empty:
        raise DataError(f"{dataset_dir}: split {split!r} has no samples; raise trees.n_trees or data.splits.{split}")
    scan = bool(read_meta(dataset_dir).get("scan_like"))
    keys = ("code", "target", "points", "image_leafy", "image_leafless") + (("code_scan", "target_scan") if scan else ())
    parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    for shard, rows in man.groupby("shard", sort=False):
        p = dataset_dir / "shards" / shard
        if not p.is_file():
            raise DataError(f"{p}: shard listed in the manifest is missing; rebuild the dataset")
        with np.load(p) as z:
            idx = rows["index"].to_numpy()
            for k in parts:
                if k not in z:
                    raise DataError(f"{p}: array {k!r} missing; rebuild the dataset")
                parts[k].append(z[k][idx])
    order = np.concatenate([rows.index.to_numpy() for _, rows in man.groupby("shard", sort=False)])
    # groupby order may differ from the manifest's (interleaved splits); restore manifest order
    perm = np.argsort(order, kind="stable")
    cat = {k: np.concatenate(v)[perm] for k, v in parts.items()}
    code = cat["code"]
    return VoxelSplit(
        partial=(code.astype(np.float32) / 2.0), unknown_mask=code == 1, target=cat["target"].astype(np.uint8),
        image_leafy=cat["image_leafy"].astype(np.float32), image_leafless=cat["image_leafless"].astype(np.float32),
        points=cat["points"].astype(np.float32), tree_id=man.tree_id.to_numpy(), species=man.species.to_numpy(),
        view=man.view.to_numpy(), sample=man["sample"].to_numpy(),
        **({"partial_scan": cat["code_scan"].astype(np.float32) / 2.0, "unknown_mask_scan": cat["code_scan"] == 1,
            "target_scan": cat["target_scan"].astype(np.uint8)} if scan else {}))

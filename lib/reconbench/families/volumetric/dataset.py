"""dataset@volumetric: D2D and D3D samples from the synthetic tree scenes (seed 003, sections 3.2-3.3).

For every tree scene (ingest kind `synthetic_trees`) and each of `views_per_tree` views:

- the *view-aligned object frame*: the tree rotated about z so that the view's camera sits where
  view 0's camera is (the seed rotates the tree, not the camera). Every array of the sample is in
  this frame, so input and target align voxel for voxel.
- D3D input from the leafy (or leafless) tree's depth image: back-projected points voxelised as
  known occupied; voxel carving marks known free space (a voxel is free only when every ray through
  its footprint ends behind it, so nothing that a ray hit is carved away); everything else unknown.
  Encoded occupied 1, unknown 0.5, free 0, plus the mask of unknown voxels.
- ground truth: the surface voxelisation of the bark mesh (target "skeleton") or of bark + leaves
  (target "full"): voxels the mesh surface passes through, as open3d's VoxelGrid does.
- D2D input: the same camera's image of the leafy and of the leafless tree (RGB, depth or RGB-D),
  cropped to the pixels that see the voxel cube; 1000 surface points of the leafless tree.

Output (built in a temp dir and renamed into place)::

    data/datasets/volumetric/meta.json            grid origin/pitch/G, frame, config, difficulty summary
                             manifest.parquet     one row per sample (split, shard, tree, species, view, counts)
                             shards/<split>_NNN.npz
                             binvox/<sample>_{input,target}.binvox   (only with data.export_binvox)
"""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import ndimage
from tqdm.auto import tqdm

from reconbench.atomic import atomic_dir
from reconbench.geometry import sample_mesh_surface
from reconbench.scene import Camera, list_scenes
from reconbench.scene_views import only_benchmark
from reconbench.synthetic import trees as T

log = logging.getLogger("reconbench.volumetric.dataset")

FREE, UNKNOWN, OCCUPIED = 0, 1, 2   # stored codes; the network input is code / 2


class DatasetError(ValueError):
    """The dataset cannot be built from what is on disk; the message names the file and the fix."""


# ----------------------------------------------------------------------------- grid geometry

def grid_origin(extent: float) -> np.ndarray:
    """(3,) xyz corner of the voxel cube of side `extent` centred on the tree's bounding cylinder."""
    return T.CUBE_CENTER - extent / 2


def voxel_centers(origin: np.ndarray, pitch: float, G: int) -> np.ndarray:
    """(G, G, G, 3) xyz centres, indexed [z, y, x]."""
    c = (np.arange(G) + 0.5) * pitch
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    return np.stack([x, y, z], -1) + origin


def voxelize_points(points: np.ndarray, origin: np.ndarray, pitch: float, G: int) -> np.ndarray:
    """(G, G, G) int32 count of `points` (N, 3) xyz per voxel [z, y, x]; points outside are dropped."""
    idx = np.floor((np.asarray(points) - origin) / pitch).astype(np.int64)
    ok = np.all((idx >= 0) & (idx < G), axis=1)
    idx = idx[ok]
    flat = (idx[:, 2] * G + idx[:, 1]) * G + idx[:, 0]
    return np.bincount(flat, minlength=G ** 3).reshape(G, G, G).astype(np.int32)


def sample_surface_dense(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """Points (M, 3) on every triangle on a barycentric lattice no coarser than `spacing`.

    Deterministic (no random sampling), so a voxelisation from these points has no holes where a
    random sample happened to be thin.
    """
    tri = np.asarray(vertices, np.float64)[faces]                        # (F, 3, 3)
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(1)
    n_sub = np.maximum(1, np.ceil(edges / spacing)).astype(np.int64)
    out = []
    for n in np.unique(n_sub):
        t = tri[n_sub == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        a, b = i[keep] / n, j[keep] / n                                   # (L,)
        w = np.stack([1 - a - b, a, b], 1)                                # (L, 3) barycentric
        out.append(np.einsum("lk,fkd->fld", w, t).reshape(-1, 3))
    return np.concatenate(out) if out else np.zeros((0, 3))


def backproject(depth: np.ndarray, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """World points (M, 3) of the finite pixels of z-depth image `depth` (H, W), and their (M,) flat indices."""
    v, u = np.nonzero(np.isfinite(depth))
    z = depth[v, u].astype(np.float64)
    pc = np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], 1)
    return (pc - cam.t) @ cam.R, v * depth.shape[1] + u


def carve_free(depth: np.ndarray, cam: Camera, origin: np.ndarray, pitch: float, G: int) -> np.ndarray:
    """(G, G, G) bool: voxels known to be free because every ray through them ends behind them.

    A voxel's footprint is approximated by a square pixel window of the projected half-diagonal
    (the largest over the grid, so the test is conservative); the voxel is free if its far extent
    (centre depth + half-diagonal) lies before the nearest depth in that window. Background pixels
    count as infinitely far; voxels projecting outside the image stay unknown.
    """
    d = np.where(np.isfinite(depth), depth, np.inf)
    centres = voxel_centers(origin, pitch, G).reshape(-1, 3)
    pc = centres @ cam.R.T + cam.t
    z = pc[:, 2]
    if z.min() <= 0:
        raise DatasetError("the voxel cube reaches behind the camera; raise render.distance")
    half_diag = pitch * math.sqrt(3) / 2
    radius = int(math.ceil(cam.fx * half_diag / (z.min() - half_diag)))
    d_min = ndimage.minimum_filter(d, size=2 * radius + 1, mode="nearest")
    u = np.round(pc[:, 0] / z * cam.fx + cam.cx).astype(np.int64)
    v = np.round(pc[:, 1] / z * cam.fy + cam.cy).astype(np.int64)
    inside = (u >= 0) & (u < depth.shape[1]) & (v >= 0) & (v < depth.shape[0])
    free = np.zeros(len(z), bool)
    free[inside] = z[inside] + half_diag < d_min[v[inside], u[inside]]
    return free.reshape(G, G, G)


def partial_grid(depth: np.ndarray, label: np.ndarray, cam: Camera, origin: np.ndarray, pitch: float,
                 G: int, points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The D3D input of one depth image.

    Returns code (G, G, G) uint8 (FREE 0 / UNKNOWN 1 / OCCUPIED 2) and bark_hits (G, G, G) int32, the
    number of back-projected bark points per voxel (occupied voxels without bark hits are foliage).
    `points` (M, 3), if given, are the observed points themselves (a scan splatted into `depth`):
    they, not the splats, mark the occupied voxels, and all count as bark.
    """
    if not np.isfinite(depth).any():
        raise DatasetError("empty depth image: the camera sees nothing of the tree")
    if points is None:
        pts, flat = backproject(depth, cam)
        bark = voxelize_points(pts[label.reshape(-1)[flat] == T.BARK], origin, pitch, G)
    else:
        pts = np.asarray(points, np.float64)
        bark = voxelize_points(pts, origin, pitch, G)
    occ = voxelize_points(pts, origin, pitch, G) > 0
    code = np.full((G, G, G), UNKNOWN, np.uint8)
    code[carve_free(depth, cam, origin, pitch, G)] = FREE
    code[occ] = OCCUPIED
    return code, bark


def resize_channels(img: np.ndarray, size: int) -> np.ndarray:
    """(H, W, C) float -> (C, size, size) float32 by area averaging (PIL box filter per channel)."""
    from PIL import Image

    chans = [np.asarray(Image.fromarray(img[..., c].astype(np.float32), "F").resize((size, size), Image.Resampling.BOX))
             for c in range(img.shape[2])]
    return np.stack(chans).astype(np.float32)


def d2d_image(render: dict, rgb: np.ndarray, mode: str, near: float, far: float, size: int) -> np.ndarray:
    """The M2D input (C, size, size): RGB in [0, 1], depth normalised as (d - near) / (far - near)
    clipped to [0, 1] with background 1, or both (RGB-D, 4 channels)."""
    depth = np.where(np.isfinite(render["depth"]), (render["depth"] - near) / (far - near), 1.0).clip(0, 1)
    if mode == "rgb":
        img = rgb
    elif mode == "depth":
        img = depth[..., None]
    else:
        img = np.concatenate([rgb, depth[..., None]], -1)
    return resize_channels(img, size)


# ----------------------------------------------------------------------------- laser scans (real and simulated)

def normalize_scan(pts: np.ndarray, scale: float) -> np.ndarray:
    """Place a scan like a synthetic tree: trunk base (mean x, y of the lowest 2% of points) on the
    z axis, largest extent (height or crown diameter) = `scale`, bounding cylinder centred on CUBE_CENTER."""
    z = pts[:, 2]
    base = pts[z <= np.quantile(z, 0.02)]
    p = pts - np.array([base[:, 0].mean(), base[:, 1].mean(), z.min()])
    height = p[:, 2].max()
    radius = np.hypot(p[:, 0], p[:, 1]).max()
    s = scale / max(height, 2 * radius)
    return p * s + np.array([0.0, 0.0, T.CUBE_CENTER[2] - 0.5 * height * s])


def splat_depth(points: np.ndarray, cam: Camera, radius_px: int) -> np.ndarray:
    """z-buffer of world `points` (M, 3) in `cam`, each a square splat of `radius_px` -> (H, W) depth, NaN empty."""
    pc = points @ cam.R.T + cam.t
    pc = pc[pc[:, 2] > 0]
    u = np.round(pc[:, 0] / pc[:, 2] * cam.fx + cam.cx).astype(np.int64)
    v = np.round(pc[:, 1] / pc[:, 2] * cam.fy + cam.cy).astype(np.int64)
    depth = np.full((cam.height, cam.width), np.inf)
    for du in range(-radius_px, radius_px + 1):
        for dv in range(-radius_px, radius_px + 1):
            uu, vv = u + du, v + dv
            ok = (uu >= 0) & (uu < cam.width) & (vv >= 0) & (vv < cam.height)
            np.minimum.at(depth, (vv[ok], uu[ok]), pc[ok, 2])
    return np.where(np.isfinite(depth), depth, np.nan).astype(np.float32)


def scan_view(pts_view: np.ndarray, cam: Camera, origin: np.ndarray, pitch: float, G: int, hpr_radius: float
              ) -> tuple[np.ndarray, np.ndarray, int]:
    """One view of a scan, as both the real and the simulated scans are turned into D3D samples.

    `pts_view` (M, 3): the normalised scan in the view-aligned frame; `cam` the reference depth camera.
    The points visible from the camera (open3d hidden-point removal, radius `hpr_radius`) are splatted
    into a depth image and carved with `partial_grid`. Returns code (G, G, G) uint8, target (G, G, G)
    uint8 (the voxelised full scan, itself incomplete) and the number of visible points.
    """
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts_view))
    _, vis = pcd.hidden_point_removal(cam.center, hpr_radius)
    seen = pts_view[np.asarray(vis, np.int64)]
    nn = np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(seen)).compute_nearest_neighbor_distance())
    distance = float(np.linalg.norm(cam.center - T.CUBE_CENTER))
    radius_px = int(min(4, math.ceil(cam.fx * float(np.median(nn)) / distance)))
    depth = splat_depth(seen, cam, radius_px)
    code, _ = partial_grid(depth, np.zeros(depth.shape, np.int8), cam, origin, pitch, G, points=seen)
    target = (voxelize_points(pts_view, origin, pitch, G) > 0).astype(np.uint8)
    return code, target, len(seen)


# ----------------------------------------------------------------------------- samples

def view_indices(n_views: int, per_tree: int, tree_index: int) -> list[int]:
    """`per_tree` views evenly spaced over the ring, offset per tree so all views get used."""
    per_tree = min(per_tree, n_views)
    step = n_views / per_tree
    offset = tree_index % max(1, int(step))
    return sorted({int(round(offset + k * step)) % n_views for k in range(per_tree)})


def split_of_trees(n_trees: int, shares: dict[str, float], seed: int) -> list[str]:
    """Split label per tree index: a seeded permutation cut by the shares (every split gets >= 1 tree
    when there are at least 3 trees and the share is positive)."""
    perm = np.random.default_rng([seed, 104729]).permutation(n_trees)
    n_val = int(round(shares["val"] * n_trees))
    n_test = int(round(shares["test"] * n_trees))
    if n_trees >= 3:
        n_val = max(n_val, 1 if shares["val"] > 0 else 0)
        n_test = max(n_test, 1 if shares["test"] > 0 else 0)
    labels = np.array(["train"] * n_trees, dtype=object)
    labels[perm[:n_test]] = "test"
    labels[perm[n_test:n_test + n_val]] = "val"
    return list(labels)


class TreeSampler:
    """Builds every sample of one tree (renders once per view for the leafy and the leafless tree)."""

    def __init__(self, tree: T.Tree, cams: list[Camera], cfg, seed: int, index: int = 0):
        self.tree, self.cfg, self.seed, self.index = tree, cfg, seed, index
        d, r = cfg.data, cfg.render
        self.G, self.extent = d.grid, d.grid_extent
        self.pitch = self.extent / self.G
        self.origin = grid_origin(self.extent)
        self.cams = cams
        ref = cams[0]
        self.depth_cam = T.window_camera(ref, self.extent, d.depth_size)
        self.image_cam = T.window_camera(ref, self.extent, 2 * d.image_size)   # 2x supersampled
        h = self.extent * math.sqrt(3) / 2
        self.near, self.far = r.distance - h, r.distance + h
        bark = (tree.bark_vertices, tree.bark_faces)
        leaves = (tree.leaf_vertices, tree.leaf_faces)
        self.leafy = T.TreeRenderer(bark, leaves)
        self.leafless = T.TreeRenderer(bark, None)
        spacing = self.pitch / 2
        self.bark_surface = sample_surface_dense(*bark, spacing)
        self.leaf_surface = sample_surface_dense(*leaves, spacing) if len(tree.leaf_faces) else np.zeros((0, 3))
        self.preset = T.PRESETS[tree.species]
        allv = np.concatenate([tree.bark_vertices, tree.leaf_vertices])
        self.box = (allv.min(0), allv.max(0))

    def _as_view(self, cam: Camera, ref: Camera) -> Camera:
        """`ref`'s window intrinsics with `cam`'s pose: renders the world tree as `ref` sees the rotated one."""
        return Camera(cam.view, ref.width, ref.height, ref.fx, ref.fy, ref.cx, ref.cy, cam.R, cam.t)

    def sample(self, view: int) -> dict[str, np.ndarray]:
        d = self.cfg.data
        cam = self.cams[view]
        angle = T.view_angle(cam)
        to_view = T.rot_z(-angle)                      # world -> view-aligned frame
        depth_cam = self._as_view(cam, self.depth_cam)
        r_src = (self.leafy if d.d3d_input == "leafy" else self.leafless).cast(depth_cam)
        if not np.isfinite(r_src["depth"]).any():
            raise DatasetError(f"{self.tree.name} view {view}: empty depth image (the camera sees nothing)")
        # depth is pose-invariant: back-project with the reference camera to land in the view frame
        code, bark_hits = partial_grid(r_src["depth"], r_src["label"], self.depth_cam, self.origin, self.pitch, self.G)
        surf = self.bark_surface if d.target == "skeleton" else np.concatenate([self.bark_surface, self.leaf_surface])
        target = (voxelize_points(surf @ to_view.T, self.origin, self.pitch, self.G) > 0).astype(np.uint8)
        rng = np.random.default_rng([self.seed, self.index, view])
        try:
            pts = sample_mesh_surface(self.tree.bark_vertices, self.tree.bark_faces, d.n_points, rng) @ to_view.T
        except ValueError as e:
            raise DatasetError(f"{self.tree.name} bark mesh: {e}") from e
        pts = ((pts - self.origin) / self.extent).astype(np.float32)
        images = {}
        light_view = np.asarray(self.cfg.render.light, float)  # light fixed to the camera rig, as in a studio
        img_cam = self._as_view(cam, self.image_cam)
        for name, rend in (("leafy", self.leafy), ("leafless", self.leafless)):
            r = rend.cast(img_cam)
            rgb = T.shade(r, self.preset.bark_rgb, self.preset.leaf_rgb, T.rot_z(angle) @ light_view)
            images[name] = d2d_image(r, rgb, d.d2d_input, self.near, self.far, d.image_size)
        occupied = code == OCCUPIED
        scan = self.scan_sample(view, to_view, rng) if d.scan.enabled else {}
        return {**scan,
            "code": code, "target": target, "points": pts,
            "image_leafy": images["leafy"], "image_leafless": images["leafless"],
            "n_target": int(target.sum()), "n_occupied": int(occupied.sum()),
            "n_seen": int((occupied & (target > 0)).sum()),
            "n_foliage": int((occupied & (bark_hits == 0)).sum()),
            "n_unknown": int((code == UNKNOWN).sum()),
            "n_target_free": int(((code == FREE) & (target > 0)).sum()),
            "n_target_unknown": int(((code == UNKNOWN) & (target > 0)).sum()),
            "view_angle": float(angle),
        }


    def scan_sample(self, view: int, to_view: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The scan-like D3D input of one view: a simulated laser scan of the leafy tree (data.scan), normalised
        and viewed exactly as a real scan is in evaluate (`scan_view`); its target is the voxelised full scan."""
        sc = self.cfg.data.scan
        try:
            pts = T.simulate_scan(self.leafy, self.leafless, *self.box, sc, rng)
        except T.TreeError as e:
            raise DatasetError(f"{self.tree.name} view {view}: {e}") from e
        pv = normalize_scan(pts, self.cfg.trees.scale) @ to_view.T
        code, target, n_vis = scan_view(pv, self.depth_cam, self.origin, self.pitch, self.G,
                                        sc.hpr_factor * self.cfg.render.distance)
        return {"code_scan": code, "target_scan": target, "n_scan_points": len(pts), "n_scan_visible": n_vis,
                "n_scan_occupied": int((code == OCCUPIED).sum()), "n_scan_target": int(target.sum())}


def write_binvox(path: Path, grid: np.ndarray, origin: np.ndarray, extent: float) -> None:
    """Write a boolean (G, G, G) [z, y, x] grid as .binvox (run-length encoded, x-z-y order, x slowest)."""
    G = grid.shape[0]
    data = np.transpose(grid.astype(bool), (2, 0, 1)).reshape(-1)   # binvox: index = x*G*G + z*G + y
    values, runs = [], []
    i = 0
    while i < len(data):
        j = i
        while j < len(data) and data[j] == data[i] and j - i < 255:
            j += 1
        values.append(int(data[i]))
        runs.append(j - i)
        i = j
    header = (f"#binvox 1\ndim {G} {G} {G}\ntranslate {origin[0]} {origin[1]} {origin[2]}\nscale {extent}\ndata\n")
    body = np.stack([values, runs], 1).astype(np.uint8).tobytes()
    path.write_bytes(header.encode() + body)


def tree_scenes(scenes_root: Path) -> list:
    scenes = only_benchmark(scenes_root, [s for s in list_scenes(scenes_root) if s.info.kind == "synthetic_trees"])
    if not scenes:
        raise DatasetError(f"{scenes_root}: no scenes of kind synthetic_trees; add a source "
                           f"{{name: trees, kind: synthetic_trees, options: {{trees: ..., render: ...}}}} to "
                           f"params ingest.sources and run the ingest stage")
    return scenes


def build(cfg, ctx) -> None:
    """Write ctx.dataset (see the module docstring) from the tree scenes under ctx.scenes."""
    scenes = tree_scenes(ctx.scenes)
    for s in scenes[:1]:
        made_with = {"trees": s.info.extra.get("trees"), "render": s.info.extra.get("render")}
        if made_with != {"trees": asdict(cfg.trees), "render": asdict(cfg.render)}:
            log.warning("scene %s was generated with trees/render params that differ from params "
                        "volumetric.trees / volumetric.render; the dataset uses the scenes as they are. "
                        "Keep ingest's synthetic_trees options equal to them.", s.name)
    splits = split_of_trees(len(scenes), cfg.data.splits, ctx.seed)
    G = cfg.data.grid
    rows: list[dict] = []
    buffers: dict[str, list[dict]] = {"train": [], "val": [], "test": []}
    shard_count = {"train": 0, "val": 0, "test": 0}
    skipped = []
    with atomic_dir(ctx.dataset) as out:
        (out / "shards").mkdir()
        if cfg.data.export_binvox:
            (out / "binvox").mkdir()

        def flush(split: str) -> None:
            buf = buffers[split]
            if not buf:
                return
            name = f"{split}_{shard_count[split]:03d}.npz"
            np.savez_compressed(out / "shards" / name,
                     code=np.stack([b["code"] for b in buf]), target=np.stack([b["target"] for b in buf]),
                     points=np.stack([b["points"] for b in buf]),
                     image_leafy=np.stack([b["image_leafy"] for b in buf]).astype(np.float16),
                     image_leafless=np.stack([b["image_leafless"] for b in buf]).astype(np.float16),
                     **({k: np.stack([b[k] for b in buf]) for k in ("code_scan", "target_scan")}
                        if cfg.data.scan.enabled else {}))
            shard_count[split] += 1
            buffers[split] = []

        for ti, scene in enumerate(tqdm(scenes, desc="dataset volumetric trees", mininterval=2.0)):
            split = splits[ti]
            try:
                tree = T.read_tree_geometry(scene.root)
            except T.TreeError as e:
                skipped.append(f"{scene.name}: {e}")
                log.warning("skipping tree %s: %s", scene.name, e)
                continue
            cams = scene.cameras()
            if not cams:
                raise DatasetError(f"{scene.root}/cameras.parquet missing; re-run ingest")
            sampler = TreeSampler(tree, cams, cfg, ctx.seed, ti)
            for view in view_indices(len(cams), cfg.data.views_per_tree, ti):
                try:
                    smp = sampler.sample(view)
                except DatasetError as e:
                    skipped.append(f"{scene.name} view {view}: {e}")
                    log.warning("skipping %s view %d: %s", scene.name, view, e)
                    continue
                sid = f"{scene.name}_v{view:02d}"
                rows.append({"sample": sid, "split": split, "shard": f"{split}_{shard_count[split]:03d}.npz",
                             "index": len(buffers[split]), "tree": scene.name, "tree_id": ti,
                             "species": tree.species, "flushes": tree.flushes, "view": view,
                             # relative to the repo root, so the manifest is the same in every clone
                             "mesh": Path(os.path.relpath(scene.root / "geometry" / "leafy.ply",
                                                          getattr(ctx, "root", Path.cwd()))).as_posix(),
                             **{k: smp[k] for k in ("view_angle", "n_target", "n_occupied", "n_seen", "n_foliage",
                                                    "n_unknown", "n_target_free", "n_target_unknown")},
                             **{k: smp[k] for k in ("n_scan_points", "n_scan_visible", "n_scan_occupied",
                                                    "n_scan_target") if k in smp}})
                if cfg.data.export_binvox:
                    write_binvox(out / "binvox" / f"{sid}_input.binvox", smp["code"] == OCCUPIED,
                                 sampler.origin, cfg.data.grid_extent)
                    write_binvox(out / "binvox" / f"{sid}_target.binvox", smp["target"] > 0,
                                 sampler.origin, cfg.data.grid_extent)
                buffers[split].append(smp)
                if len(buffers[split]) >= cfg.data.shard_size:
                    flush(split)
        for split in buffers:
            flush(split)
        if not rows:
            raise DatasetError("no sample could be built; see the skipped reasons logged above")
        manifest = pd.DataFrame(rows)
        manifest.to_parquet(out / "manifest.parquet", index=False)
        summary = difficulty(manifest, G)
        meta = {"grid": G, "origin": grid_origin(cfg.data.grid_extent).tolist(), "pitch": cfg.data.grid_extent / G,
                "extent": cfg.data.grid_extent, "index_order": "[z, y, x]",
                "frame": "view-aligned object frame: the tree rotated about z so the view's camera is view 0's "
                         "camera (on -y, looking +y); points are (xyz - origin) / extent in [0, 1]^3",
                "partial_encoding": {"free": 0.0, "unknown": 0.5, "occupied": 1.0},
                "d2d_input": cfg.data.d2d_input, "d3d_input": cfg.data.d3d_input, "target": cfg.data.target,
                "image_channels": cfg.data.image_channels, "n_samples": len(rows), "scan_like": cfg.data.scan.enabled,
                "splits": {s: int((manifest.split == s).sum()) for s in ("train", "val", "test")},
                "difficulty": summary, "skipped": skipped, "data_config": asdict(cfg.data)}
        (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    log.info("volumetric dataset: %d samples, difficulty %s", len(rows), summary)


def difficulty(manifest: pd.DataFrame, G: int) -> dict[str, float]:
    """How hard the task is, pooled over all samples (voxel counts summed, then divided).

    skeleton_seen_share:     share of ground-truth voxels the input shows as occupied
    foliage_share_of_input:  share of occupied input voxels hit only by leaf points
    unknown_share:           share of all voxels that are unknown in the input
    target_unknown_share:    share of ground-truth voxels that lie in the unknown region
    target_carved_share:     share of ground-truth voxels wrongly carved free (should be ~0)
    target_share:            share of all voxels that are ground truth (class balance)
    skeleton_seen_share_by_species: the first figure per species
    """
    m = manifest
    n_target = max(1, int(m.n_target.sum()))
    n_vox = len(m) * G ** 3
    scan = {}
    if "n_scan_target" in m:
        scan = {"scan_points_mean": float(m.n_scan_points.mean()), "scan_occupied_target_voxels_mean":
                float(m.n_scan_target.mean()), "scan_seen_share": float(m.n_scan_occupied.sum() / max(1, m.n_scan_target.sum()))}
    return {**scan, "skeleton_seen_share": float(m.n_seen.sum() / n_target),
            "foliage_share_of_input": float(m.n_foliage.sum() / max(1, m.n_occupied.sum())),
            "unknown_share": float(m.n_unknown.sum() / n_vox),
            "target_unknown_share": float(m.n_target_unknown.sum() / n_target),
            "target_carved_share": float(m.n_target_free.sum() / n_target),
            "target_share": float(m.n_target.sum() / n_vox),
            "skeleton_seen_share_by_species": {sp: float(g.n_seen.sum() / max(1, g.n_target.sum()))
                                               for sp, g in m.groupby("species")}}

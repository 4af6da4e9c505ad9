"""`reconstruct_source`: the products of one ingested capture, under data/reconstructions/<source>/.

Per scene of the source (a source usually yields one scene; several for RGB-D folders and point-cloud trees,
then each gets a sub-folder named after it):

- posed images (ground-truth cameras, or the poses stage's SfM cameras when the scene has none): depth per
  view from the plane sweep and from the best learned MVS model (lowest final validation AbsRel among the
  trained runs in data/models/mvs), each fused into a coloured cloud (families.mvs.fusion), and a mesh of the
  plane-sweep cloud (open3d screened Poisson, low-density vertices trimmed), 3D Gaussians of that cloud in the
  standard 3DGS PLY layout and novel views along a smooth path through the cameras (PNG frames and one MP4,
  rendered from the Gaussians; reconstruct.gaussians), and novel views along the same path from the splat
  family's best trained feed-forward model (reconstruct.splat_views);
- RGB-D frames: the measured depth fused by a TSDF (open3d) into a cloud and a mesh (and Gaussians and both kinds
  of novel views as above);
- point-cloud trees and views that failed SfM: recorded as missing products with the reason.

`manifest.json` lists every file with its format, units and whether the scale is metric (ground-truth cameras
or a depth sensor) or arbitrary (SfM of unposed photos); a product that could not be made is listed under
`missing` with the reason. Nothing here raises for bad input: the manifest says what is missing instead.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
import traceback
from typing import Any, NamedTuple
from pathlib import Path

import numpy as np

from reconbench import scene_views
from reconbench.atomic import atomic_dir, write_json
from reconbench.reconstruct.config import CAPTURE_KINDS, ReconstructConfig
from reconbench.reconstruct.mono import monocular_depth
from reconbench.reconstruct.splat_views import NO_SPLAT, SplatModels, family_views
from reconbench.reconstruct.trees import NO_VOLUMETRIC, VolumetricModels, complete_tree
from reconbench.scene import Camera, Scene, read_cameras, write_ply

log = logging.getLogger("reconbench.reconstruct")

MANIFEST = "manifest.json"
# reconbench.ingest.cache.MANIFEST, not imported: the stage would then depend on the whole ingest package
VERSION = 1
# the splat family's modules reconstruct.splat_views loads a trained run with (and its nets/ package)
SPLAT_MODULES = ("__init__", "config", "registry", "models", "data", "dataset")


# ----------------------------------------------------------------------------- helpers

def read_colored_ply(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(points (P, 3) float64, colours (P, 3) float in [0, 1]) of a PLY cloud; colours grey if it has none."""
    import open3d as o3d

    pc = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pc.points, np.float64).reshape(-1, 3)
    cols = np.asarray(pc.colors, np.float64).reshape(-1, 3) if pc.has_colors() else np.full_like(pts, 0.5)
    return pts, cols


class MonoModels(NamedTuple):
    """The mono_depth family's config and trained runs (data/models/mono_depth), for the monocular fallback."""

    cfg: Any = None
    models_root: Path = Path("data/models/mono_depth")


NO_MONO = MonoModels()


def source_scenes(scenes_root: Path, source: str) -> list[str] | None:
    """Scene names the ingest stage wrote for `source` (its digest view data/scenes/.source.<name>.json, the
    stage's DVC dep), None if it is not ingested in this profile."""
    p = Path(scenes_root) / scene_views.source_view(source)
    names = sorted(json.loads(p.read_text())) if p.is_file() else []
    return names or None


def final_val_scores(models_root: Path, names: list[str], key: str, need: tuple[str, ...] = ()) -> dict[str, float]:
    """{run: last finite `key` of its train.json `val_history`} for the runs in `names` that have a train.json
    (and every file in `need`) under `models_root`; runs without a score are left out."""
    scores = {}
    for name in names:
        d = Path(models_root) / name
        if not (d / "train.json").is_file() or not all((d / f).is_file() for f in need):
            continue
        vals = [r.get(key) for r in json.loads((d / "train.json").read_text()).get("val_history") or []]
        vals = [v for v in vals if v is not None and np.isfinite(v)]
        if vals:
            scores[name] = float(vals[-1])
    return scores


def best_learned_run(mvs_cfg, models_root: Path) -> tuple[str | None, dict]:
    """(name, info) of the trained learned MVS run with the lowest final validation AbsRel (train.json
    `val_history`, written by train@mvs); (None, reason) when none is trained."""
    scores = final_val_scores(models_root, [n for n, run in mvs_cfg.models.items() if run.learned], "abs_rel")
    if not scores:
        return None, {"reason": f"no learned MVS run has a train.json with validation AbsRel under {models_root}"}
    best = min(scores, key=scores.get)
    return best, {"val_abs_rel": scores[best], "candidates": scores,
                  "trained_on": "procedural tabletop scenes (mvs.tabletop), synthetic DTU-like"}


def mesh_distance(mesh, points: np.ndarray) -> dict:
    """Median distance from `points` to the mesh surface, absolute and as a share of the points' extent
    (diagonal of their 2-98 percentile box)."""
    import open3d as o3d

    if len(points) == 0 or len(mesh.triangles) == 0:
        return {}
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    d = scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
    lo, hi = np.percentile(points, [2, 98], axis=0)
    extent = float(np.linalg.norm(hi - lo))
    med = float(np.median(d))
    return {"median_sparse_to_mesh": med, "extent": extent, "median_over_extent": med / extent if extent else None,
            "points": int(len(points))}


def poisson_mesh(points: np.ndarray, colors: np.ndarray, centers: np.ndarray, view: np.ndarray,
                 cfg: ReconstructConfig):
    """open3d screened Poisson of a fused cloud, normals oriented towards the camera each point came from,
    vertices below the `density_quantile` of Poisson's density trimmed, cropped to the cloud's box."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.colors = o3d.utility.Vector3dVector(np.clip(colors, 0, 1))
    extent = np.linalg.norm(np.percentile(points, 98, 0) - np.percentile(points, 2, 0))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.02 * extent, max_nn=30))
    n = np.asarray(pc.normals)
    flip = ((centers[view] - points) * n).sum(1) < 0
    n[flip] *= -1
    pc.normals = o3d.utility.Vector3dVector(n)
    mesh, dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pc, depth=cfg.poisson_depth,
                                                                           n_threads=1)
    dens = np.asarray(dens)
    if len(dens):
        mesh.remove_vertices_by_mask(dens < np.quantile(dens, cfg.density_quantile))
    mesh = mesh.crop(pc.get_axis_aligned_bounding_box())
    mesh.remove_unreferenced_vertices()
    return mesh


def write_mesh(path: Path, mesh) -> None:
    import open3d as o3d

    if not o3d.io.write_triangle_mesh(str(path), mesh, write_ascii=False):
        raise OSError(f"{path}: open3d could not write the mesh")


# ----------------------------------------------------------------------------- products

class Products:
    """Collects files, missing products and notes of one scene for its manifest."""

    def __init__(self, root: Path, rel: str):
        self.root, self.rel = root, rel
        self.files: list[dict] = []
        self.missing: list[dict] = []
        self.info: dict = {}

    def path(self, name: str) -> Path:
        p = self.root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def add(self, name: str, what: str, fmt: str, units: str, **extra) -> None:
        self.files.append({"path": f"{self.rel}{name}", "what": what, "format": fmt, "units": units, **extra})

    def miss(self, product: str, reason: str) -> None:
        log.warning("reconstruct %s: no %s: %s", self.rel or "scene", product, reason)
        self.missing.append({"product": product, "reason": reason})


def _scene_cameras(scene: Scene, poses_root: Path) -> tuple[list[Camera], np.ndarray, np.ndarray, str, str]:
    """(cameras, sparse points, their colours, camera source "gt"|"sfm", scale "metric"|"arbitrary")."""
    from reconbench.geometry import apply_sim3
    from reconbench.metrics.poses import center_errors

    sfm_dir = Path(poses_root) / scene.name
    sfm = read_cameras(sfm_dir / "cameras.parquet") if (sfm_dir / "cameras.parquet").is_file() else []
    pts, cols = (read_colored_ply(sfm_dir / "sparse.ply") if (sfm_dir / "sparse.ply").is_file()
                 else (np.zeros((0, 3)), np.zeros((0, 3))))
    gt = scene.cameras() if scene.info.has_gt_cameras else []
    if gt:
        by_view = {c.view: c for c in sfm}
        both = [c for c in gt if c.view in by_view]      # Sim(3) of the SfM centres onto the GT centres
        sim = center_errors(np.stack([c.center for c in both]), np.stack([by_view[c.view].center for c in both])
                            )[1] if len(both) >= 3 else None
        pts = apply_sim3(*sim, pts) if sim is not None and len(pts) else np.zeros((0, 3))
        if not len(pts):
            cols = np.zeros((0, 3))
        return gt, pts, cols, "gt", "metric" if scene.info.units == "metres" else f"ground truth ({scene.info.units})"
    return sfm, pts, cols, "sfm", "arbitrary"


def _subsample(cams: list[Camera], n: int) -> list[Camera]:
    if len(cams) <= n:
        return cams
    idx = np.linspace(0, len(cams) - 1, n).round().astype(int)
    return [cams[i] for i in sorted(set(idx))]


def multi_view(scene: Scene, out: Products, cfg: ReconstructConfig, mvs_cfg, poses_root: Path,
               models_root: Path, mono: MonoModels = NO_MONO, splat: SplatModels = NO_SPLAT) -> None:
    """Depth per view (plane sweep, best learned model), fused clouds and a mesh of a posed image scene."""
    import torch

    from reconbench.families.base import model_for_eval
    from reconbench.families.mvs import fusion
    from reconbench.families.mvs.config import DataConfig
    from reconbench.families.mvs.dataset import fit_size, scene_samples, triangulate_gt_points
    from reconbench.families.mvs.predict import predict
    from reconbench.families.mvs.plane_sweep import PlaneSweep
    from reconbench.families.mvs.registry import PlaneSweepOptions

    cams, pts, pcols, cam_source, scale = _scene_cameras(scene, poses_root)
    cams = sorted(cams, key=lambda c: c.view)
    out.info.update({"cameras": cam_source, "scale": scale, "registered_views": len(cams),
                     "images": len(scene.image_paths())})
    if len(cams) < cfg.min_views:
        reason = (f"{len(cams)} registered view(s) ({cam_source}), fewer than {cfg.min_views}; "
                  f"{'SfM failed or was skipped' if cam_source == 'sfm' else 'too few cameras'}")
        for p in ("depth", "fused cloud", "mesh", "gaussians", "novel views", "splat-family novel views"):
            out.miss(p, reason)
        monocular_depth(scene, out, mono.cfg, mono.models_root, cfg.long_side)
        return
    if len(pts) > 0:
        write_ply(out.path("sparse.ply"), pts, pcols)
        out.add("sparse.ply", f"sparse points ({cam_source} frame)", "PLY binary, float32 xyz + uint8 rgb",
                "scene units" if scale != "arbitrary" else "arbitrary (SfM)")
    cams = _subsample(cams, cfg.max_views)
    images = [scene.load_image(c.view) for c in cams]
    if len(pts) < 20:
        log.info("reconstruct %s: sparse points missing; triangulating from the cameras", scene.name)
        pts = triangulate_gt_points(images, cams, 20000)
    # the MVS family's default sample settings (view selection, depth percentiles), not mvs.data: this stage
    # does not track the mvs params (a change of the models re-runs it through data/models/mvs)
    dc = DataConfig(n_src=min(cfg.n_src, len(cams) - 1), neighbors=6)
    W, H = fit_size(cams[0].width, cams[0].height, cfg.long_side, 32)
    arrays, rows, skips = scene_samples(scene.name, scene.info.kind, images, cams, None, pts, (W, H), dc)
    out.info["skipped_views"] = skips
    if arrays is None:
        for p in ("depth", "fused cloud", "mesh", "gaussians", "novel views"):
            out.miss(p, "no view has enough overlapping sources / sparse points: " + "; ".join(skips[:3]))
        return
    out.info["depth_size"] = [W, H]
    # cameras at the depth maps' resolution
    write_json(out.path("depth/cameras.json"), {
        "convention": "OpenCV (x right, y down, z forward); E = world-to-camera 4x4; K at the depth size",
        "views": [{"view": int(cams[r["ref_view"]].view), "image": cams[r["ref_view"]].image,
                   "K": arrays.intrinsics[i, 0].tolist(), "E": arrays.extrinsics[i, 0].tolist(),
                   "depth_min": r["depth_min"], "depth_max": r["depth_max"]} for i, r in enumerate(rows)]})
    out.add("depth/cameras.json", "per depth map: view, K, world-to-camera E, depth range", "JSON", "scene units")
    pos = {r["ref_view"]: i for i, r in enumerate(rows)}   # camera position -> sample index
    nbrs = np.array([[pos.get(j, -1) for j in (r["neighbors"] + [-1] * 6)[:6]] for r in rows], np.int64)
    units = "scene units (metres)" if scale == "metric" else ("arbitrary (SfM)" if scale == "arbitrary" else scale)
    methods: list[tuple[str, object, dict]] = [("plane_sweep", PlaneSweep(PlaneSweepOptions(
        num_depth=cfg.num_depth, window=cfg.window)), {"model": "plane_sweep (classical NCC, no learning)"})]
    if cfg.learned:
        best, info = best_learned_run(mvs_cfg, models_root)
        if best is None:
            out.miss("learned MVS depth", info["reason"])
        else:
            try:
                methods.append((best, model_for_eval(mvs_cfg.models[best], Path(models_root) / best),
                                {"model": best, **info}))
            except Exception as e:  # a corrupt or mismatched checkpoint: say so, keep the plane sweep
                out.miss("learned MVS depth", f"{best}: could not load ({e})")
    centers = np.stack([np.linalg.inv(E)[:3, 3] for E in arrays.extrinsics[:, 0].astype(np.float64)])
    primary = None
    for name, model, minfo in methods:
        t0 = time.perf_counter()
        with torch.no_grad():
            depth, conf = predict(model, arrays, batch_size=1, on_bad="skip")
        sec = (time.perf_counter() - t0) / len(arrays)
        print(f"reconstruct {scene.name}: {name} depth {W}x{H}, {sec:.2f} s per image ({len(arrays)} images)",
              flush=True)
        for i, r in enumerate(rows):
            np.savez_compressed(out.path(f"depth/{name}/{cams[r['ref_view']].view:04d}.npz"),
                                depth=depth[i].astype(np.float32), confidence=conf[i].astype(np.float32))
        out.add(f"depth/{name}/", f"depth per view ({minfo['model']}): npz with depth (H, W) float32 z-depth "
                f"and confidence (H, W) in [0, 1], one per view NNNN = scene view", "NPZ", units,
                seconds_per_image=sec, **{k: v for k, v in minfo.items() if k != "model"})
        if not np.isfinite(depth).any():
            out.miss(f"fused cloud ({name})", "every depth map is empty")
            continue
        tf = time.perf_counter()
        cloud = fusion.fuse(depth, conf, arrays.images[:, 0], arrays.intrinsics[:, 0].astype(np.float64),
                            arrays.extrinsics[:, 0].astype(np.float64), nbrs, cfg.min_consistent, cfg.reproj_px,
                            cfg.rel_depth, cfg.min_confidence, 6)
        print(f"reconstruct {scene.name}: {name} fused {len(cloud.points)} points "
              f"({time.perf_counter() - tf:.1f} s)", flush=True)
        if len(cloud.points) == 0:
            out.miss(f"fused cloud ({name})", "no pixel is consistent across views (empty fused cloud)")
            continue
        write_ply(out.path(f"fused_{name}.ply"), cloud.points, cloud.colors)
        out.add(f"fused_{name}.ply", f"fused coloured cloud ({minfo['model']})", "PLY binary, float32 xyz + uint8 rgb",
                units, points=int(len(cloud.points)))
        out.info.setdefault("fused_points", {})[name] = int(len(cloud.points))
        if primary is None:
            primary = (name, cloud)
    if primary is None:
        for p in ("mesh", "gaussians", "novel views"):
            out.miss(p, "no fused cloud")
        _family_views(out, scene.name, cams, images, cfg, splat, None)
        return
    name, cloud = primary
    g = _splats(out, scene.name, cams, cloud.points, cloud.colors, f"fused_{name}.ply", units, cfg)
    _family_views(out, scene.name, cams, images, cfg, splat, g)
    try:
        p, c, v = cloud.points, cloud.colors, cloud.view
        if len(p) > cfg.max_mesh_points:
            k = np.random.default_rng(0).choice(len(p), cfg.max_mesh_points, replace=False)
            p, c, v = p[k], c[k], v[k]
        if len(p) < 100:
            raise ValueError(f"{len(p)} fused points: too few for a mesh")
        tm = time.perf_counter()
        mesh = poisson_mesh(p, c, centers, v, cfg)
        print(f"reconstruct {scene.name}: mesh {len(mesh.triangles)} triangles ({time.perf_counter() - tm:.1f} s)",
              flush=True)
        if len(mesh.triangles) == 0:
            raise ValueError("Poisson gave no triangle after trimming (degenerate mesh)")
        write_mesh(out.path("mesh.ply"), mesh)
        out.add("mesh.ply", f"mesh of fused_{name}.ply (open3d screened Poisson depth {cfg.poisson_depth}, "
                f"density below the {cfg.density_quantile:.0%} quantile trimmed)", "PLY binary triangle mesh, "
                "vertex colours", units, vertices=len(mesh.vertices), triangles=len(mesh.triangles))
        sparse = read_colored_ply(out.root / "sparse.ply")[0] if (out.root / "sparse.ply").is_file() else pts
        out.info["mesh_quality"] = mesh_distance(mesh, sparse)
    except Exception as e:
        out.miss("mesh", f"{type(e).__name__}: {e}")


def _splats(out: Products, name: str, cams: list[Camera], points: np.ndarray, colors: np.ndarray, label: str,
            units: str, cfg: ReconstructConfig) -> dict | None:
    """Gaussians and novel views of a fused cloud (reconstruct.gaussians), returning the Gaussians; a failure is
    a missing product."""
    from reconbench.reconstruct.gaussians import splat_products

    try:
        return splat_products(out, name, cams, points, colors, label, units, cfg)
    except Exception as e:
        log.error("reconstruct %s: gaussians / novel views failed:\n%s", name, traceback.format_exc())
        have = {f["path"] for f in out.files}
        for prod, f in (("gaussians", "gaussians.ply"), ("novel views", "novel_views.mp4")):
            if f"{out.rel}{f}" not in have:
                out.miss(prod, f"{type(e).__name__}: {e}")
        return None


def _family_views(out: Products, name: str, cams: list[Camera], images: list[np.ndarray], cfg: ReconstructConfig,
                  splat: SplatModels, fused_gaussians: dict | None) -> None:
    """Novel views from the splat family's model (reconstruct.splat_views); a failure is a missing product."""
    if not cfg.splat_family:
        out.miss("splat-family novel views", "reconstruct.splat_family is off")
        return
    try:
        family_views(out, name, cams, images, cfg, splat, fused_gaussians)
    except Exception as e:
        log.error("reconstruct %s: splat-family novel views failed:\n%s", name, traceback.format_exc())
        if not any(f["path"] == f"{out.rel}splat_views.mp4" for f in out.files):
            out.miss("splat-family novel views", f"{type(e).__name__}: {e}")


def rgbd(scene: Scene, out: Products, cfg: ReconstructConfig, splat: SplatModels = NO_SPLAT) -> None:
    """TSDF fusion (open3d's VoxelBlockGrid) of the scene's measured depth maps into a cloud and a mesh."""
    import open3d as o3d
    import open3d.core as o3c

    cams = scene.cameras()
    out.info.update({"cameras": "gt" if cams else "none", "scale": "metric (depth sensor)", "views": len(cams)})
    dev = o3c.Device("CPU:0")
    vbg = o3d.t.geometry.VoxelBlockGrid(attr_names=("tsdf", "weight", "color"),
                                        attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
                                        attr_channels=((1), (1), (3)), voxel_size=cfg.tsdf_voxel,
                                        block_resolution=8, block_count=20000, device=dev)
    n = 0
    t0 = time.perf_counter()
    for c in cams:
        d = scene.load_depth(c.view)
        if d is None or not np.isfinite(d).any():
            out.miss(f"depth of view {c.view}", "no finite measured depth")
            continue
        img = scene.load_image(c.view)
        if d.shape != img.shape[:2]:
            out.miss(f"depth of view {c.view}", f"depth {d.shape} and image {img.shape[:2]} sizes differ")
            continue
        depth = o3d.t.geometry.Image(o3c.Tensor(np.where(np.isfinite(d), d, 0).astype(np.float32)))
        color = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(img.astype(np.float32) / 255)))
        K, E = o3c.Tensor(c.K, o3c.float64), o3c.Tensor(c.world_to_cam, o3c.float64)
        blocks = vbg.compute_unique_block_coordinates(depth, K, E, 1.0, cfg.tsdf_max_depth, cfg.tsdf_trunc / cfg.tsdf_voxel)
        vbg.integrate(blocks, depth, color, K, E, 1.0, cfg.tsdf_max_depth, cfg.tsdf_trunc / cfg.tsdf_voxel)
        n += 1
    if n == 0:
        for p in ("TSDF cloud", "mesh", "gaussians", "novel views", "splat-family novel views"):
            out.miss(p, "no view with measured depth")
        return
    w = min(3.0, float(n)) - 0.5      # open3d's default 3 would leave a single frame empty
    pc = vbg.extract_point_cloud(weight_threshold=w).to_legacy()
    mesh = vbg.extract_triangle_mesh(weight_threshold=w).to_legacy()
    if len(pc.points) == 0 and len(mesh.vertices):   # a surface exactly on voxel centres: the mesh vertices
        pc = o3d.geometry.PointCloud(mesh.vertices)
        pc.colors = mesh.vertex_colors
    print(f"reconstruct {scene.name}: TSDF of {n} frame(s): {len(pc.points)} points, "
          f"{len(mesh.triangles)} triangles ({time.perf_counter() - t0:.1f} s)", flush=True)
    if len(pc.points):
        write_ply(out.path("fused_tsdf.ply"), np.asarray(pc.points),
                  np.asarray(pc.colors) if pc.has_colors() else None)
        out.add("fused_tsdf.ply", "TSDF cloud of the measured depth", "PLY binary, float32 xyz + uint8 rgb",
                "metres", points=len(pc.points))
        out.info["fused_points"] = {"tsdf": len(pc.points)}
        g = _splats(out, scene.name, cams, np.asarray(pc.points),
                    np.asarray(pc.colors) if pc.has_colors() else np.full((len(pc.points), 3), 0.5), "fused_tsdf.ply",
                    "metres", cfg)
    else:
        g = None
        out.miss("TSDF cloud", "the TSDF has no surface")
        out.miss("gaussians", "the TSDF has no surface (no fused cloud)")
        out.miss("novel views", "no fused cloud")
    _family_views(out, scene.name, cams, [scene.load_image(c.view) for c in cams], cfg, splat, g)
    if len(mesh.triangles):
        write_mesh(out.path("mesh.ply"), mesh)
        out.add("mesh.ply", f"TSDF mesh (voxel {cfg.tsdf_voxel} m, truncation {cfg.tsdf_trunc} m)",
                "PLY binary triangle mesh, vertex colours", "metres", vertices=len(mesh.vertices),
                triangles=len(mesh.triangles))
    else:
        out.miss("mesh", "the TSDF has no surface (degenerate mesh)")


def reconstruct_scene(scene: Scene, out: Products, cfg: ReconstructConfig, mvs_cfg, poses_root: Path,
                      models_root: Path, mono: MonoModels = NO_MONO, vol: VolumetricModels = NO_VOLUMETRIC,
                      splat: SplatModels = NO_SPLAT) -> None:
    kind = scene.info.kind
    if kind == "pointcloud":
        out.info["scale"] = "metric" if scene.info.units == "metres" else scene.info.units
        complete_tree(scene, out, vol)
        out.miss("gaussians", "a point-cloud tree has no fused cloud of posed images")
        out.miss("novel views", "a point-cloud tree has no cameras")
        out.miss("splat-family novel views", "a point-cloud tree has no cameras")
        return
    if kind == "rgbd":
        rgbd(scene, out, cfg, splat)
        return
    multi_view(scene, out, cfg, mvs_cfg, poses_root, models_root, mono, splat)


def input_key(source: str, cfg: ReconstructConfig, mvs_cfg, scenes_root: Path, poses_root: Path,
              models_root: Path, mono: MonoModels = NO_MONO, vol: VolumetricModels = NO_VOLUMETRIC,
              splat: SplatModels = NO_SPLAT) -> str:
    """sha256 over what the products of `source` depend on: its scenes' digests (its digest view), their SfM
    files, the trained MVS runs (train.json, model.pt), the configs and the code. DVC re-runs the stage when
    any of its deps changes (a retrained MVS model that is not the best one, a reconstruct module edit that
    changes no product): this key lets it keep its previous output instead of recomputing."""
    import hashlib

    h = hashlib.sha256()
    names = source_scenes(scenes_root, source) or []
    view = Path(scenes_root) / scene_views.source_view(source)
    digests = json.loads(view.read_text()) if view.is_file() else {}
    files = [Path(poses_root) / n / f for n in names for f in ("cameras.parquet", "sparse.ply")]
    files += sorted(Path(models_root).glob("*/train.json")) + sorted(Path(models_root).glob("*/model.pt"))
    if mono.cfg is not None:    # the monocular fallback's runs
        files += sorted(Path(mono.models_root).glob("*/train.json")) + sorted(Path(mono.models_root).glob("*/model.pt"))
    if vol.cfg is not None:     # the tree completion's runs and their thresholds
        files += sorted(Path(vol.models_root).glob("*/model.pt")) + [Path(vol.metrics_file)]
    if splat.cfg is not None:   # the splat family's runs and the training views that set the scale
        runs = Path(splat.models_root)
        files += sorted(runs.glob("*/train.json")) + sorted(runs.glob("*/model.pt")) + [Path(splat.train_views)]
    code = Path(__file__).resolve().parent
    files += sorted(code.glob("*.py")) + [code.parent / "families" / "mvs" / f for f in
                                          ("plane_sweep.py", "fusion.py", "models.py", "modules.py", "dataset.py")]
    files += sorted((code.parent / "render").glob("*.py"))   # the novel views' rasterizer
    splat_code = code.parent / "families" / "splat"    # what splat_views imports of the family
    files += [splat_code / f"{m}.py" for m in SPLAT_MODULES] + sorted((splat_code / "nets").glob("*.py"))
    h.update(json.dumps({"v": VERSION, "source": source, "scenes": {n: digests.get(n) for n in names},
                         "cfg": dataclasses.asdict(cfg), "mvs_models": {k: repr(v) for k, v in mvs_cfg.models.items()},
                         "mono": None if mono.cfg is None else {"data": repr(mono.cfg.data),
                                                                "models": {k: repr(v) for k, v in mono.cfg.models.items()}},
                         "volumetric": None if vol.cfg is None else repr(vol.cfg),
                         "splat": None if splat.cfg is None else {k: repr(v) for k, v in splat.cfg.models.items()}},
                        sort_keys=True, default=str).encode())
    for f in files:
        h.update(str(f.name).encode())
        h.update(hashlib.sha256(f.read_bytes()).digest() if f.is_file() else b"-")
    return h.hexdigest()


def reconstruct_source(source: str, cfg: ReconstructConfig, mvs_cfg, scenes_root: Path, poses_root: Path,
                       models_root: Path, out_dir: Path, reuse: bool = True, mono: MonoModels = NO_MONO,
                       vol: VolumetricModels = NO_VOLUMETRIC, splat: SplatModels = NO_SPLAT) -> dict:
    """Write `out_dir` (= data/reconstructions/<source>) atomically; returns its manifest. With `reuse`, an
    output whose manifest holds the same `input_key` is kept as it is."""
    scenes_root, out_dir = Path(scenes_root), Path(out_dir)
    t0 = time.perf_counter()
    key = input_key(source, cfg, mvs_cfg, scenes_root, poses_root, models_root, mono, vol, splat)
    old = out_dir / MANIFEST
    if reuse and old.is_file():
        try:
            prev = json.loads(old.read_text())
        except json.JSONDecodeError:
            prev = {}
        if prev.get("input_key") == key:
            log.info("reconstruct %s: inputs unchanged, previous output kept", source)
            return prev
    manifest = {"version": VERSION, "source": source, "input_key": key, "scenes": {},
                "conventions": "cameras OpenCV (x right, y down, z forward), world-to-camera; depth is z-depth"}
    with atomic_dir(out_dir) as tmp:
        names = source_scenes(scenes_root, source)
        if names is None:
            manifest["missing"] = [{"product": "everything", "reason": f"source {source!r} is not ingested in this "
                                    f"profile (data/scenes/{scene_views.source_view(source)} is empty): its path is absent or "
                                    f"the profile's ingest.sources does not list it"}]
        for name in names or []:
            scene = Scene.open(scenes_root / name)
            single = len(names) == 1
            root = tmp if single else tmp / name
            root.mkdir(parents=True, exist_ok=True)
            out = Products(root, "" if single else f"{name}/")
            ts = time.perf_counter()
            if scene.info.kind not in CAPTURE_KINDS:
                out.miss("everything", f"kind {scene.info.kind!r} is not a capture (procedural benchmark data)")
            else:
                try:
                    reconstruct_scene(scene, out, cfg, mvs_cfg, poses_root, models_root, mono, vol, splat)
                except Exception as e:   # never fail the run: say what is missing and why
                    log.error("reconstruct %s failed:\n%s", name, traceback.format_exc())
                    out.miss("remaining products", f"{type(e).__name__}: {e}")
            manifest["scenes"][name] = {"kind": scene.info.kind, "folder": out.rel, **out.info, "files": out.files,
                                        "missing": out.missing, "seconds": round(time.perf_counter() - ts, 2)}
        manifest["seconds"] = round(time.perf_counter() - t0, 2)
        write_json(tmp / MANIFEST, manifest)
    return manifest


def summary_line(manifest: dict) -> str:
    """One line per source for the report: what it produced and what is missing."""
    parts = []
    for name, s in manifest.get("scenes", {}).items():
        fp = s.get("fused_points") or {}
        got = ", ".join(f"{k} {v:,} pts" for k, v in fp.items()) or "no fused cloud"
        mesh = "mesh" if any(f["path"].endswith("mesh.ply") for f in s.get("files", [])) else "no mesh"
        miss = "; ".join(f"no {m['product']}: {m['reason']}" for m in s.get("missing", []))
        parts.append(f"{name} ({s.get('scale', '?')} scale): {got}, {mesh}" + (f" [{miss}]" if miss else ""))
    for m in manifest.get("missing", []):
        parts.append(f"no {m['product']}: {m['reason']}")
    return f"{manifest.get('source')}: " + " | ".join(parts)

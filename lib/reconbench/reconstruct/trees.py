"""The volumetric completion of a point-cloud tree: the volumetric family's best sim-to-real run completes the
scan seen from one ring view, as the family's evaluation does on the real scans (evaluate@volumetric's
`real_trees` rows), written as a voxel grid and a marching-cubes mesh in the scan's own units.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np


class VolumetricModels(NamedTuple):
    """The volumetric family's config, trained runs and metrics (which run is best on real scans, its threshold)."""

    cfg: Any = None
    models_root: Path = Path("data/models/volumetric")
    metrics_file: Path = Path("reports/metrics/volumetric.json")


NO_VOLUMETRIC = VolumetricModels()


def best_real_run(metrics: dict) -> tuple[str | None, float | None, str]:
    """(run, its threshold calibrated on the synthetic validation split, reason when none) from volumetric.json."""
    rt = metrics.get("real_trees") or {}
    best = rt.get("best_run")
    if best is None:
        return None, None, "volumetric.json has no real_trees rows (eval.real_trees disabled or no scan ingested)"
    return best, float(metrics["runs"][best]["threshold_calibrated"]), ""


def view_frame(points: np.ndarray, framed: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) with framed = s * points @ R.T + t, from the same (N, 3) points before and after the family's
    normalisation and view rotation (a similarity: scale, rotation about z, translation)."""
    pc, fc = points - points.mean(0), framed - framed.mean(0)
    s = float(np.sqrt((fc ** 2).sum() / (pc ** 2).sum()))
    u, _, vt = np.linalg.svd(fc.T @ pc)
    R = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    return s, R, framed.mean(0) - s * points.mean(0) @ R.T


def complete_tree(scene, out, vol: VolumetricModels, view: int = 0) -> None:
    """Write `completion/voxels.npz` (`probability` float16 and `occupied` bool, (G, G, G) [z, y, x], with
    `origin`, `pitch` and `to_scan` in the family's frame) and `completion/mesh.ply` (marching cubes of the
    probability at the run's threshold, in the scan's units); say what is missing and why otherwise."""
    from skimage.measure import marching_cubes

    from reconbench.families.base import load_model
    from reconbench.families.volumetric import dataset as D
    from reconbench.families.volumetric.evaluate import read_scan, real_tree_samples
    from reconbench.families.volumetric.predict import predict
    from reconbench.synthetic import trees as T

    if vol.cfg is None:
        out.miss("volumetric completion", "the volumetric family is not in params `families`")
        return
    if not Path(vol.metrics_file).is_file():
        out.miss("volumetric completion", f"{vol.metrics_file} is missing: run evaluate@volumetric first")
        return
    metrics = json.loads(Path(vol.metrics_file).read_text())
    run_name, threshold, reason = best_real_run(metrics)
    if run_name is None:
        out.miss("volumetric completion", reason)
        return
    cfg = vol.cfg
    split, rows = real_tree_samples(cfg, [scene.root], views=(view,))
    model = load_model(Path(vol.models_root) / run_name, cfg.models[run_name])
    prob = predict(model, split, batch_size=1, run=cfg.models[run_name])[0]
    G, extent = cfg.data.grid, cfg.data.grid_extent
    pitch, origin = extent / G, D.grid_origin(extent)
    # the family's frame of this scan: normalised like a synthetic tree, rotated into the view
    pts = read_scan(scene.root)
    cams = T.ring_cameras(cfg.render.n_views, cfg.render.view_step_deg, cfg.render.distance, cfg.render.fov_deg,
                          cfg.render.image_size)
    framed = D.normalize_scan(pts, cfg.trees.scale) @ T.rot_z(-T.view_angle(cams[view % len(cams)])).T
    s, R, t = view_frame(pts, framed)
    to_scan = np.eye(4)
    to_scan[:3, :3], to_scan[:3, 3] = R.T / s, -(R.T @ t) / s
    occupied = prob >= threshold
    np.savez_compressed(out.path("completion/voxels.npz"), probability=prob.astype(np.float16), occupied=occupied,
                        origin=origin, pitch=pitch, to_scan=to_scan, threshold=threshold)
    out.add("completion/voxels.npz", f"volumetric completion of the scan seen from ring view {view} by {run_name} "
            f"(F1 {metrics['real_trees']['runs'][run_name]['f1@calibrated']:.3f} "
            f"on the real scans, trained on synthetic trees): occupancy probability and occupied voxels at the "
            f"threshold {threshold:g} calibrated on the synthetic validation split",
            f"NPZ ({G}^3 [z, y, x]; origin, pitch in the family's frame; to_scan: 4x4 to the scan's frame)",
            "the family's normalised frame (to_scan maps it to the scan's units)", voxels=int(occupied.sum()))
    out.info["volumetric_completion"] = {"run": run_name, "threshold": threshold, "view": view,
                                         "occupied_voxels": int(occupied.sum()), "input_points": rows[0]["n_visible"]}
    if occupied.sum() == 0 or occupied.all():
        out.miss("completion mesh", f"the completion is {'empty' if occupied.sum() == 0 else 'full'} at {threshold:g}")
        return
    import open3d as o3d

    verts, faces, _, _ = marching_cubes(np.pad(prob.astype(np.float32), 1), level=threshold, spacing=(pitch,) * 3)
    # padded index k is voxel k - 1, whose centre is origin + (k - 1 + 0.5) * pitch; [z, y, x] -> x, y, z
    xyz = verts[:, ::-1] - 0.5 * pitch + origin
    xyz = xyz @ to_scan[:3, :3].T + to_scan[:3, 3]
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(xyz), o3d.utility.Vector3iVector(faces[:, ::-1]))
    mesh.compute_vertex_normals()
    if not o3d.io.write_triangle_mesh(str(out.path("completion/mesh.ply")), mesh, write_ascii=False):
        raise OSError(f"{out.path('completion/mesh.ply')}: open3d could not write the mesh")
    out.add("completion/mesh.ply", "marching cubes of the completion at the calibrated threshold",
            "PLY binary triangle mesh", scene.info.units, vertices=len(xyz), triangles=len(faces))
    print(f"reconstruct {scene.name}: volumetric completion by {run_name}: {int(occupied.sum())} voxels, "
          f"{len(faces)} triangles", flush=True)

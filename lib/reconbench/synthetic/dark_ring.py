"""A hard sparse ring: a dark, weakly textured object on a black background, seen by 16 cameras.

Modelled on captures like Middlebury's dinoSparseRing that SfM fails on: a small (~0.1 m) object,
a dim albedo with low-contrast texture (so default SIFT finds only a few hundred keypoints per
640x480 view), nothing behind it (black), and 22.5 degrees between neighbouring views. The object
is a union of a few seeded ellipsoids (a body with lumps), so its silhouette changes around the ring.
Same config + seed -> same bytes.

    write_dark_ring(Path("data/scenes/dark_ring"), DarkRingConfig(), seed=0)   # canonical scene, GT cameras
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d

from reconbench.scene import Camera, SceneInfo, look_at, write_cameras, write_scene_info
from reconbench.synthetic.ring_scene import MeshRenderer, value_noise_texture


@dataclass
class DarkRingConfig:
    """Options of a `synthetic_dark_ring` source (ingest `options`)."""

    n_views: int = 16
    width: int = 640
    height: int = 480
    fov_deg: float = 26.0            # horizontal field of view
    radius: float = 0.35             # camera ring radius, metres
    elevation_deg: float = 20.0      # cameras above the object's equator
    size: float = 0.1                # object extent, metres
    n_lumps: int = 6
    albedo: float = 0.22             # mean brightness of the object's surface in [0, 1]
    contrast: float = 0.6            # texture amplitude relative to the albedo
    texture_freq: float = 250.0      # cycles per metre of the coarsest texture octave
    ambient: float = 0.25
    light_dir: list[float] = field(default_factory=lambda: [0.3, -0.5, 0.8])
    seed: int | None = None          # None: the run-wide seed

    def __post_init__(self) -> None:
        if self.n_views < 3:
            raise ValueError(f"n_views must be at least 3, got {self.n_views}")
        if not 0.0 < self.albedo <= 1.0 or not 0.0 <= self.contrast <= 1.0:
            raise ValueError("albedo must be in (0, 1] and contrast in [0, 1]")
        if self.radius <= self.size:
            raise ValueError(f"radius {self.radius} must exceed the object size {self.size}")


def dark_object(cfg: DarkRingConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3)) of a body ellipsoid and `n_lumps` smaller ones, centred at the origin."""
    s = cfg.size
    meshes = []
    body = o3d.geometry.TriangleMesh.create_sphere(1.0, resolution=40)
    body.vertices = o3d.utility.Vector3dVector(np.asarray(body.vertices) * np.array([0.5, 0.32, 0.3]) * s)
    meshes.append(body)
    for _ in range(cfg.n_lumps):
        lump = o3d.geometry.TriangleMesh.create_sphere(1.0, resolution=20)
        axes = rng.uniform(0.1, 0.22, 3) * s
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        centre = direction * np.array([0.45, 0.3, 0.28]) * s
        lump.vertices = o3d.utility.Vector3dVector(np.asarray(lump.vertices) * axes + centre)
        meshes.append(lump)
    verts, faces, n = [], [], 0
    for m in meshes:
        v, f = np.asarray(m.vertices), np.asarray(m.triangles)
        verts.append(v)
        faces.append(f + n)
        n += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def dark_ring_cameras(cfg: DarkRingConfig) -> list[Camera]:
    """`n_views` cameras evenly spaced on a circle at `elevation_deg`, looking at the object's centre."""
    fx = cfg.width / 2.0 / np.tan(np.radians(cfg.fov_deg) / 2.0)
    el = np.radians(cfg.elevation_deg)
    cams = []
    for i in range(cfg.n_views):
        a = 2.0 * np.pi * i / cfg.n_views
        eye = cfg.radius * np.array([np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), np.sin(el)])
        R, t = look_at(eye, np.zeros(3))
        cams.append(Camera(i, cfg.width, cfg.height, fx, fx, (cfg.width - 1) / 2.0, (cfg.height - 1) / 2.0, R, t,
                           image=f"images/{i:04d}.png", source="gt"))
    return cams


def write_dark_ring(dst: Path, cfg: DarkRingConfig, seed: int, png_compress_level: int = 3) -> Path:
    """Render the scene into the canonical folder `dst` (images, depth, GT cameras, mesh, scene.json)."""
    from reconbench.ingest.common import image_rel, save_depth, save_png
    from reconbench.synthetic.ring_scene import write_mesh_ply

    seed = seed if cfg.seed is None else cfg.seed
    rng = np.random.default_rng([seed, 14])
    vertices, faces = dark_object(cfg, rng)
    noise = value_noise_texture(int(rng.integers(2**31)), base_freq=cfg.texture_freq, octaves=4)

    def texture(points: np.ndarray, face_ids: np.ndarray) -> np.ndarray:
        grey = noise(points, face_ids).mean(axis=1, keepdims=True)  # ~0.5 +- contrast-stretched noise
        value = cfg.albedo * (1.0 + 2.0 * cfg.contrast * (grey - 0.5))
        return np.clip(value * np.array([1.0, 0.92, 0.8]), 0.0, 1.0)  # a dim brownish surface

    renderer = MeshRenderer(vertices, faces, texture, light_dir=tuple(cfg.light_dir), ambient=cfg.ambient,
                            background=(0, 0, 0))
    cameras = dark_ring_cameras(cfg)
    dst = Path(dst)
    for i, cam in enumerate(cameras):
        rgb, depth = renderer.render(cam)
        save_png(dst / image_rel(i), rgb, png_compress_level)
        save_depth(dst, i, depth)
    write_cameras(dst / "cameras.parquet", cameras)
    write_mesh_ply(dst / "geometry" / "mesh.ply", vertices, faces, None)
    write_scene_info(dst, SceneInfo(
        name=dst.name, kind="synthetic_dark_ring",
        provenance=f"procedural (reconbench.synthetic.dark_ring), seed {seed}",
        license="generated by reconbench; no third-party data", has_gt_cameras=True,
        extra={"seed": seed, "config": asdict(cfg), "run_sfm": True,
               "depth": "exact z-depth from ray casting; NaN = background"}))
    return dst


def ingest(src, scenes_root: Path, ctx) -> list[str]:
    """Reader for kind `synthetic_dark_ring`: renders the scene into `scenes_root/<src.name>/`."""
    from reconbench.ingest.common import new_scene_dir, parse_options

    cfg = parse_options(DarkRingConfig, src)
    write_dark_ring(new_scene_dir(scenes_root, src.name), cfg, ctx.seed, ctx.png_compress_level)
    return [src.name]

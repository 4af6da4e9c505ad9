"""A textured synthetic scene seen from a ring of cameras, and the reusable mesh renderer.

The renderer ray-casts a triangle mesh with open3d's RaycastingScene (headless, CPU): one ray per
pixel through the pixel centre, OpenCV camera axes. Each ray direction is scaled so that its
camera-z component is 1, which makes the hit distance `t` equal to the z-depth (not ray length).
Colour = procedural texture (or interpolated vertex colours) x (ambient + (1 - ambient) * Lambert).

The ring scene: a textured ground square with a few textured primitives (box, sphere, cylinder,
cone, torus) placed from the seed, and N cameras on a circle looking at the middle. Textures are
3D value noise evaluated at the hit point, rich enough for SIFT. Same config + seed -> same bytes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Union

import numpy as np
from tqdm import tqdm

from reconbench.scene import Camera, SceneInfo, look_at, write_cameras, write_scene_info

if TYPE_CHECKING:
    import open3d as o3d

# texture_fn(points (N, 3) float64 world coords, face_ids (N,) int64) -> (N, 3) float RGB in [0, 1]
TextureFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
ColorsOrTexture = Union[np.ndarray, TextureFn]


# ----------------------------------------------------------------------------------------------
# procedural texture


def value_noise_texture(seed: int, base_freq: float = 3.0, octaves: int = 4, palette: np.ndarray | None = None,
                        face_tint: np.ndarray | None = None) -> TextureFn:
    """A 3D colour value-noise texture: texture(points (N,3), face_ids (N,)) -> (N,3) RGB in [0, 1].

    Octave k has frequency base_freq * 2**k cycles per metre and amplitude 0.6**k. `face_tint`
    (F, 3), if given, multiplies the colour of each face (e.g. one base colour per object).
    Deterministic in `seed`.
    """
    rng = np.random.default_rng(seed)
    perm = rng.permutation(256).astype(np.int64)
    lattice = rng.random((256, 3)).astype(np.float32)
    offsets = rng.random((octaves, 3)) * 256.0  # decorrelate octaves
    tint = None if face_tint is None else np.asarray(face_tint, dtype=np.float64)

    def noise(p: np.ndarray) -> np.ndarray:
        """(N, 3) points in lattice units -> (N, 3) float32 smoothly interpolated random colours."""
        i0 = np.floor(p).astype(np.int64)
        f = (p - i0).astype(np.float32)
        s = f * f * (3.0 - 2.0 * f)  # smoothstep weights
        ix, iy, iz = i0[:, 0], i0[:, 1], i0[:, 2]
        sx, sy, sz = s[:, 0:1], s[:, 1:2], s[:, 2:3]
        planes = []
        for dx in (0, 1):  # trilinear interpolation as lerps along z, then y, then x
            px = np.take(perm, (ix + dx) & 255)
            rows = []
            for dy in (0, 1):  # np.take is several times faster than fancy indexing here
                pxy = np.take(perm, (px + iy + dy) & 255)
                c0 = np.take(lattice, np.take(perm, (pxy + iz) & 255), axis=0)
                c1 = np.take(lattice, np.take(perm, (pxy + iz + 1) & 255), axis=0)
                rows.append(c0 + sz * (c1 - c0))
            planes.append(rows[0] + sy * (rows[1] - rows[0]))
        return planes[0] + sx * (planes[1] - planes[0])

    amps = 0.6 ** np.arange(octaves)

    def texture(points: np.ndarray, face_ids: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        acc = np.zeros(points.shape, dtype=np.float32)
        for k in range(octaves):
            acc += amps[k] * noise(points * (base_freq * 2.0 ** k) + offsets[k])
        acc /= amps.sum()
        # stretch contrast around the mean (noise averages towards 0.5) so features stand out
        color = np.clip(0.5 + 2.2 * (acc - 0.5), 0.0, 1.0)
        if palette is not None:
            color = color @ np.asarray(palette, dtype=np.float64)
        if tint is not None:
            color = color * tint[np.asarray(face_ids, dtype=np.int64)]
        return np.clip(color, 0.0, 1.0)

    return texture


# ----------------------------------------------------------------------------------------------
# renderer


def camera_rays(camera: Camera) -> np.ndarray:
    """(H, W, 6) float32 rays [origin, direction] in world coordinates for every pixel centre.

    Directions have camera-z component 1 (not unit length), so hit distance = z-depth.
    """
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    d_cam = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], axis=-1)
    d_world = d_cam @ camera.R  # row-vector form of R^T d
    origin = np.broadcast_to(camera.center, d_world.shape)
    return np.concatenate([origin, d_world], axis=-1).astype(np.float32)


class MeshRenderer:
    """Ray-casting renderer for one triangle mesh; build once, render many cameras.

    vertices (V, 3) float, faces (F, 3) int, colors: (V, 3) vertex colours (float [0,1] or uint8)
    or a texture function texture(points (N,3), face_ids (N,)) -> (N,3) in [0,1].
    light_dir: (3,) direction *towards* the light (world); ambient in [0, 1]; background: RGB uint8.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, colors: ColorsOrTexture,
                 light_dir: tuple[float, float, float] = (0.3, 0.2, 1.0), ambient: float = 0.35,
                 background: tuple[int, int, int] = (135, 160, 190)) -> None:
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"vertices must be (V, 3), got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise ValueError(f"faces must be (F, 3) with F > 0, got {self.faces.shape}")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise ValueError("faces index vertices out of range")
        if callable(colors):
            self.texture, self.vertex_colors = colors, None
        else:
            c = np.asarray(colors)
            if c.shape != self.vertices.shape:
                raise ValueError(f"vertex colours must be (V, 3) = {self.vertices.shape}, got {c.shape}")
            self.texture, self.vertex_colors = None, c / 255.0 if c.dtype == np.uint8 else c.astype(np.float64)
        light = np.asarray(light_dir, dtype=np.float64)
        self.light = light / np.linalg.norm(light)
        self.ambient = float(ambient)
        self.background = np.asarray(background, dtype=np.uint8)
        import open3d as o3d  # here, not at the top: the import costs seconds (plotly, dash) in every stage process

        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(self.vertices.astype(np.float32)),
                                 o3d.core.Tensor(self.faces.astype(np.uint32)))

    def render(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """(rgb (H, W, 3) uint8, depth (H, W) float32 z-depth in metres, NaN where no surface)."""
        import open3d as o3d

        rays = camera_rays(camera)
        hit = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy()
        mask = np.isfinite(t)
        depth = np.where(mask, t, np.nan).astype(np.float32)
        rgb = np.empty((camera.height, camera.width, 3), dtype=np.uint8)
        rgb[:] = self.background
        if mask.any():
            face = hit["primitive_ids"].numpy()[mask].astype(np.int64)
            r = rays[mask].astype(np.float64)
            points = r[:, :3] + t[mask, None].astype(np.float64) * r[:, 3:]
            if self.texture is not None:
                color = np.asarray(self.texture(points, face), dtype=np.float64)
            else:
                uv = hit["primitive_uvs"].numpy()[mask].astype(np.float64)
                tri = self.vertex_colors[self.faces[face]]  # (N, 3 corners, 3)
                color = ((1.0 - uv[:, 0] - uv[:, 1])[:, None] * tri[:, 0] + uv[:, 0, None] * tri[:, 1]
                         + uv[:, 1, None] * tri[:, 2])
            normal = hit["primitive_normals"].numpy()[mask].astype(np.float64)
            lambert = np.abs(normal @ self.light)  # two-sided: back faces are lit like front faces
            shade = self.ambient + (1.0 - self.ambient) * lambert
            rgb[mask] = np.clip(np.rint(color * shade[:, None] * 255.0), 0, 255).astype(np.uint8)
        return rgb, depth


def render_mesh(vertices: np.ndarray, faces: np.ndarray, vertex_colors_or_texture_fn: ColorsOrTexture,
                camera: Camera, **shading) -> tuple[np.ndarray, np.ndarray]:
    """Render one view of a mesh: (rgb (H, W, 3) uint8, depth (H, W) float32 z-depth, NaN = miss).

    See `MeshRenderer` for the arguments (`shading`: light_dir, ambient, background). For many
    views of the same mesh build a `MeshRenderer` once instead.
    """
    return MeshRenderer(vertices, faces, vertex_colors_or_texture_fn, **shading).render(camera)


# ----------------------------------------------------------------------------------------------
# the ring scene


@dataclass
class RingSceneConfig:
    """Options of a `synthetic_ring` source (ingest `options`)."""

    n_views: int = 24
    width: int = 640
    height: int = 480
    fov_deg: float = 60.0           # horizontal field of view
    radius: float = 4.0             # camera ring radius, metres
    camera_height: float = 1.6      # camera height above the ground, metres
    target_height: float = 0.3      # all cameras look at (0, 0, target_height)
    n_objects: int = 5
    ground_size: float = 8.0        # side of the square ground, centred on the origin
    ambient: float = 0.35
    light_dir: list[float] = field(default_factory=lambda: [0.4, 0.25, 1.0])
    seed: int | None = None         # None: the run-wide seed

    def __post_init__(self) -> None:
        if self.n_views < 2:
            raise ValueError(f"n_views must be at least 2, got {self.n_views}")
        if self.width < 8 or self.height < 8:
            raise ValueError(f"image size {self.width}x{self.height} is too small")
        if not 1.0 < self.fov_deg < 170.0:
            raise ValueError(f"fov_deg must be in (1, 170), got {self.fov_deg}")
        if self.radius <= 0 or self.ground_size <= 0:
            raise ValueError("radius and ground_size must be positive")
        if len(self.light_dir) != 3:
            raise ValueError(f"light_dir must have 3 numbers, got {self.light_dir}")


@dataclass
class RingScene:
    """vertices (V,3), faces (F,3), face_object (F,) object index (0 = ground), cameras, texture."""

    vertices: np.ndarray
    faces: np.ndarray
    face_object: np.ndarray
    cameras: list[Camera]
    texture: TextureFn
    objects: list[dict]


def _primitive(kind: str, size: float) -> o3d.geometry.TriangleMesh:
    import open3d as o3d

    if kind == "box":
        m = o3d.geometry.TriangleMesh.create_box(size, size * 0.8, size * 0.9)
        return m.translate((-size / 2, -size * 0.4, 0.0))
    if kind == "sphere":
        return o3d.geometry.TriangleMesh.create_sphere(size / 2, resolution=24).translate((0, 0, size / 2))
    if kind == "cylinder":
        return o3d.geometry.TriangleMesh.create_cylinder(size * 0.3, size * 1.2, resolution=32).translate(
            (0, 0, size * 0.6))
    if kind == "cone":
        return o3d.geometry.TriangleMesh.create_cone(size * 0.4, size * 1.1, resolution=32)
    if kind == "torus":
        return o3d.geometry.TriangleMesh.create_torus(size * 0.4, size * 0.15, 32, 16).translate((0, 0, size * 0.15))
    raise ValueError(kind)


PRIMITIVES = ("box", "sphere", "cylinder", "cone", "torus")


def ring_cameras(cfg: RingSceneConfig) -> list[Camera]:
    """`n_views` cameras evenly spaced on a circle, all looking at (0, 0, target_height)."""
    fx = cfg.width / 2.0 / np.tan(np.radians(cfg.fov_deg) / 2.0)
    cams = []
    for i in range(cfg.n_views):
        a = 2.0 * np.pi * i / cfg.n_views
        eye = np.array([cfg.radius * np.cos(a), cfg.radius * np.sin(a), cfg.camera_height])
        R, t = look_at(eye, np.array([0.0, 0.0, cfg.target_height]))
        cams.append(Camera(i, cfg.width, cfg.height, fx, fx, (cfg.width - 1) / 2.0, (cfg.height - 1) / 2.0, R, t,
                           image=f"images/{i:04d}.png", source="gt"))
    return cams


def build_ring_scene(cfg: RingSceneConfig, seed: int) -> RingScene:
    """The mesh (ground + `n_objects` primitives placed without overlap) and the camera ring."""
    import open3d as o3d

    rng = np.random.default_rng(seed)
    g = cfg.ground_size / 2.0
    verts = [np.array([[-g, -g, 0.0], [g, -g, 0.0], [g, g, 0.0], [-g, g, 0.0]])]
    faces = [np.array([[0, 1, 2], [0, 2, 3]])]
    face_object = [np.zeros(2, dtype=np.int64)]
    placed: list[tuple[float, float, float]] = []
    objects = []
    max_r = min(cfg.radius * 0.45, g * 0.8)
    for k in range(cfg.n_objects):
        size = float(rng.uniform(0.35, 0.8))
        for _ in range(200):  # rejection sampling for non-overlapping footprints
            x, y = rng.uniform(-max_r, max_r, 2)
            if np.hypot(x, y) <= max_r and all(np.hypot(x - px, y - py) > (size + ps) * 0.75
                                               for px, py, ps in placed):
                break
        placed.append((x, y, size))
        kind = PRIMITIVES[k % len(PRIMITIVES)]
        mesh = _primitive(kind, size)
        yaw = float(rng.uniform(0.0, 2.0 * np.pi))
        mesh.rotate(o3d.geometry.get_rotation_matrix_from_xyz((0.0, 0.0, yaw)), center=(0.0, 0.0, 0.0))
        mesh.translate((x, y, 0.0))
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
        faces.append(f + sum(len(a) for a in verts))
        verts.append(v)
        face_object.append(np.full(len(f), k + 1, dtype=np.int64))
        objects.append({"kind": kind, "size": size, "x": float(x), "y": float(y), "yaw": yaw})
    # object 0 (ground) is a neutral stone colour; objects get saturated random base colours
    tints = np.vstack([[0.95, 0.9, 0.8], 0.35 + 0.65 * rng.random((cfg.n_objects, 3))])
    face_object_all = np.concatenate(face_object)
    texture = value_noise_texture(int(rng.integers(2**31)), base_freq=3.0, octaves=4,
                                  face_tint=tints[face_object_all])
    return RingScene(np.concatenate(verts), np.concatenate(faces), face_object_all, ring_cameras(cfg),
                     texture, objects)


def write_mesh_ply(path: Path, vertices: np.ndarray, faces: np.ndarray, vertex_colors: np.ndarray | None) -> None:
    """Binary PLY of a triangle mesh (vertex_colors (V, 3) in [0, 1], optional)."""
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))
    if vertex_colors is not None:
        mesh.vertex_colors = o3d.utility.Vector3dVector(vertex_colors)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not o3d.io.write_triangle_mesh(str(path), mesh, write_ascii=False):
        raise OSError(f"{path}: open3d failed to write the mesh")


def ingest(src, scenes_root: Path, ctx) -> list[str]:
    """Reader for kind `synthetic_ring`: renders the scene into `scenes_root/<src.name>/`."""
    from reconbench.ingest.common import fit_scale, image_rel, new_scene_dir, parse_options, save_depth, save_png

    cfg = parse_options(RingSceneConfig, src)
    seed = ctx.seed if cfg.seed is None else cfg.seed
    scene = build_ring_scene(cfg, seed)
    renderer = MeshRenderer(scene.vertices, scene.faces, scene.texture, light_dir=tuple(cfg.light_dir),
                            ambient=cfg.ambient)
    scene_dir = new_scene_dir(scenes_root, src.name)
    s = fit_scale(cfg.width, cfg.height, ctx.max_image_size)
    cameras = [c.scaled(s) if s != 1.0 else c for c in scene.cameras]
    for i, cam in enumerate(tqdm(cameras, desc=f"render {src.name}", unit="view", leave=False)):
        rgb, depth = renderer.render(cam)
        save_png(scene_dir / image_rel(i), rgb, ctx.png_compress_level)
        save_depth(scene_dir, i, depth)
    write_cameras(scene_dir / "cameras.parquet", cameras)
    # per-vertex colours only approximate the per-point texture; the PLY is for viewing and geometry
    vertex_face = np.zeros(len(scene.vertices), dtype=np.int64)
    vertex_face[scene.faces.ravel()] = np.repeat(np.arange(len(scene.faces)), 3)
    vcolors = scene.texture(scene.vertices, vertex_face)
    write_mesh_ply(scene_dir / "geometry" / "mesh.ply", scene.vertices, scene.faces, vcolors)
    write_scene_info(scene_dir, SceneInfo(
        name=src.name, kind="synthetic_ring", provenance=f"procedural (reconbench.synthetic.ring_scene), seed {seed}",
        license="generated by reconbench; no third-party data", has_gt_cameras=True,
        extra={"seed": seed, "config": asdict(cfg), "objects": scene.objects, "run_sfm": True,
               "depth": "exact z-depth from ray casting; NaN = background"}))
    return [src.name]

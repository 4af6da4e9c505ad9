"""Procedural DTU-like tabletop scenes: textured boxes, spheres and cylinders on a textured ground.

Ingest kind `synthetic_tabletop`. Each scene is about half a metre across and is rendered with
open3d's RaycastingScene (headless, CPU) from views on a hemisphere, with exact cameras, z-depth
and the ground-truth mesh:

    <name>_NN/images/NNNN.png, depth/NNNN.npy, cameras.parquet, scene.json, geometry/mesh.ply,
              masks/class/NNNN.png, masks/instance/NNNN.png, masks/classes.json

The masks are per-pixel labels at pixel centres (the rays of the depth map), 8-bit single-channel
PNGs: class 0 background (no hit), 1 table, 2 box, 3 sphere, 4 cylinder (`CLASSES`); instance 0
background, i + 1 entry i of scene.json `extra.objects` (entry 0 is the table, "ground").
Adding them left every other output byte-identical (the MVS family reads those).

Shading is Lambertian (view independent, so photo-consistency holds) with a directional light,
an ambient term and cast shadows. Textures are solid (a function of the 3D point), so no UV
mapping is needed. Some objects are given a plain albedo on purpose: weakly textured surfaces
are where stereo is hard. Everything is drawn from `numpy.random.default_rng([seed, scene])`,
so the same options give the same bytes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from reconbench.scene import Camera, SceneInfo, look_at, write_cameras, write_scene_info

log = logging.getLogger("reconbench.synthetic.tabletop")

BACKGROUND_RGB = np.array([0.08, 0.08, 0.09])
CLASSES = ("background", "table", "box", "sphere", "cylinder")
_KIND_CLASS = {"ground": 1, "box": 2, "sphere": 3, "cylinder": 4}


@dataclass
class TabletopConfig:
    """Options of a `synthetic_tabletop` source (one source yields `n_scenes` scenes)."""

    n_scenes: int = 10
    views: int = 30                       # views per scene, on 3 rings of a hemisphere
    width: int = 128
    height: int = 96
    fov_deg: float = 50.0                 # horizontal field of view
    radius: float = 0.75                  # camera distance from the table centre (m)
    elevation_deg: tuple[float, float] = (25.0, 60.0)  # range of camera elevations
    table_size: float = 1.2               # ground square edge (m); objects stay within ~0.5 m
    objects: tuple[int, int] = (4, 7)     # min, max objects per scene
    plain_share: float = 0.25             # share of objects with a plain (weak) texture
    supersample: int = 2                  # colour rays per pixel side (anti-aliasing)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_scenes < 1 or self.views < 2:
            raise ValueError(f"need n_scenes >= 1 and views >= 2, got {self.n_scenes}, {self.views}")
        if self.width < 8 or self.height < 8:
            raise ValueError(f"image size {self.width}x{self.height} is too small (>= 8 px per side)")
        if not 5.0 < self.fov_deg < 170.0:
            raise ValueError(f"fov_deg must be in (5, 170), got {self.fov_deg}")
        lo, hi = self.elevation_deg
        if not 0.0 < lo <= hi < 90.0:
            raise ValueError(f"elevation_deg must satisfy 0 < lo <= hi < 90, got {self.elevation_deg}")
        if not 1 <= self.objects[0] <= self.objects[1]:
            raise ValueError(f"objects must be (min, max) with 1 <= min <= max, got {self.objects}")
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample}")


@dataclass
class Texture:
    """A solid texture: albedo(p) = base * (1 - contrast + contrast * pattern(p)), pattern in [0, 1]."""

    kind: str                 # "noise" | "checker" | "stripes" | "plain"
    base: np.ndarray          # (3,) RGB albedo
    second: np.ndarray        # (3,) second colour for checker/stripes
    freqs: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (K, 3) noise wave vectors (1/m)
    phases: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scale: float = 0.03       # checker / stripe period (m)
    contrast: float = 0.6

    def albedo(self, p: np.ndarray) -> np.ndarray:
        """(N, 3) points -> (N, 3) RGB albedo in [0, 1]."""
        if self.kind == "plain":
            return np.broadcast_to(self.base, p.shape).copy()
        if self.kind == "noise":
            waves = np.sin(p @ self.freqs.T * 2 * np.pi + self.phases)  # (N, K)
            pat = 0.5 + 0.5 * waves.mean(axis=1) * np.sqrt(len(self.phases)) / 1.5
            pat = np.clip(pat, 0, 1)[:, None]
            return (1 - self.contrast + self.contrast * pat) * self.base
        if self.kind == "checker":
            # the lattice is shifted by the phases so no flat face (the ground at z = 0) lies on a cell
            # boundary, where rounding noise would flip the parity from pixel to pixel
            c = np.floor(p / self.scale + self.phases[:3] / (2 * np.pi)).astype(np.int64).sum(axis=1) % 2
        elif self.kind == "stripes":
            direction = self.freqs[0] / np.linalg.norm(self.freqs[0])
            c = np.floor((p @ direction) / self.scale).astype(np.int64) % 2
        else:
            raise ValueError(f"unknown texture kind {self.kind!r}")
        return np.where(c[:, None] == 1, self.base, self.second)


def random_texture(rng: np.random.Generator, plain: bool) -> Texture:
    base = rng.uniform(0.25, 0.95, 3)
    second = np.clip(base * rng.uniform(0.2, 0.6) + rng.uniform(0, 0.2, 3), 0, 1)
    if plain:
        return Texture("plain", base, base)
    kind = ["noise", "noise", "checker", "stripes"][rng.integers(4)]
    n_waves = 8
    dirs = rng.normal(size=(n_waves, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    freqs = dirs * np.exp(rng.uniform(np.log(8.0), np.log(80.0), (n_waves, 1)))  # periods of 1.25-12 cm
    return Texture(kind, base, second, freqs, rng.uniform(0, 2 * np.pi, n_waves),
                   scale=float(rng.uniform(0.015, 0.04)), contrast=float(rng.uniform(0.5, 0.9)))


def _o3d():
    import open3d as o3d

    return o3d


def build_objects(cfg: TabletopConfig, rng: np.random.Generator) -> tuple[list, list[Texture], list[str]]:
    """Random objects on the table -> (open3d legacy meshes, textures, kinds); index 0 is the ground."""
    o3d = _o3d()
    half = cfg.table_size / 2
    ground = o3d.geometry.TriangleMesh.create_box(cfg.table_size, cfg.table_size, 0.01)
    ground.translate((-half, -half, -0.01))  # top face at z = 0
    meshes, textures, kinds = [ground], [random_texture(rng, plain=False)], ["ground"]
    textures[0].kind = "checker" if rng.random() < 0.5 else "noise"
    # coarser than on objects: the far ground is seen at grazing angles, where fine patterns alias
    textures[0].scale = float(rng.uniform(0.03, 0.06))
    textures[0].freqs = textures[0].freqs * 0.5
    placed: list[tuple[float, float, float]] = []  # (x, y, footprint radius)
    n = int(rng.integers(cfg.objects[0], cfg.objects[1] + 1))
    for _ in range(n):
        kind = ["box", "sphere", "cylinder"][rng.integers(3)]
        size = float(rng.uniform(0.04, 0.09))  # characteristic half-size (m)
        for _try in range(50):
            x, y = rng.uniform(-0.22, 0.22, 2)
            if all(np.hypot(x - px, y - py) > size + pr + 0.01 for px, py, pr in placed):
                break
        else:
            continue  # the table is full
        if kind == "box":
            dims = rng.uniform(0.6, 1.4, 3) * size * np.array([1.4, 1.4, 1.6])
            m = o3d.geometry.TriangleMesh.create_box(*dims)
            m.translate((-dims[0] / 2, -dims[1] / 2, 0))
            m.rotate(o3d.geometry.get_rotation_matrix_from_xyz((0, 0, rng.uniform(0, np.pi))), center=(0, 0, 0))
        elif kind == "sphere":
            m = o3d.geometry.TriangleMesh.create_sphere(size, resolution=24)
            m.translate((0, 0, size))
        else:
            h = float(rng.uniform(1.0, 3.0) * size)
            m = o3d.geometry.TriangleMesh.create_cylinder(size * 0.8, h, resolution=32, split=1)
            m.translate((0, 0, h / 2))
        m.translate((x, y, 0))
        meshes.append(m)
        textures.append(random_texture(rng, plain=rng.random() < cfg.plain_share))
        kinds.append(kind)
        placed.append((x, y, size * 1.2))
    return meshes, textures, kinds


def merge_meshes(meshes: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Legacy open3d meshes -> (vertices (V, 3), faces (F, 3), object id per face (F,))."""
    verts, faces, ids, off = [], [], [], 0
    for i, m in enumerate(meshes):
        v, f = np.asarray(m.vertices), np.asarray(m.triangles)
        verts.append(v)
        faces.append(f + off)
        ids.append(np.full(len(f), i))
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces).astype(np.int64), np.concatenate(ids)


def hemisphere_cameras(cfg: TabletopConfig, rng: np.random.Generator) -> list[Camera]:
    """`cfg.views` cameras on 3 rings of the hemisphere, looking at a point near the table centre."""
    fx = cfg.width / 2 / np.tan(np.radians(cfg.fov_deg) / 2)
    rings = 3
    per_ring = np.full(rings, cfg.views // rings)
    per_ring[: cfg.views % rings] += 1
    elevations = np.linspace(*cfg.elevation_deg, rings)
    cams, az0 = [], rng.uniform(0, 2 * np.pi)
    for r, (n, el) in enumerate(zip(per_ring, elevations)):
        for k in range(n):
            az = az0 + 2 * np.pi * k / n + r * np.pi / n  # rings staggered
            el_r = np.radians(el + rng.uniform(-2, 2))
            rad = cfg.radius * rng.uniform(0.95, 1.05)
            eye = rad * np.array([np.cos(el_r) * np.cos(az), np.cos(el_r) * np.sin(az), np.sin(el_r)])
            target = np.array([*rng.uniform(-0.03, 0.03, 2), 0.04])
            R, t = look_at(eye, target)
            i = len(cams)
            cams.append(Camera(i, cfg.width, cfg.height, fx, fx, (cfg.width - 1) / 2, (cfg.height - 1) / 2, R, t,
                               image=f"images/{i:04d}.png", source="gt"))
    return cams


def pixel_rays(cam: Camera, sub: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Rays through `sub` x `sub` sub-pixel points of every pixel -> origins (3,), dirs (H*sub, W*sub, 3).

    Directions are R^T K^-1 [u, v, 1], i.e. scaled so that their camera-z component is 1: the ray
    parameter at a hit is then the z-depth directly. Pixel centres are at integer coordinates.
    """
    offs = (np.arange(sub) + 0.5) / sub - 0.5
    u = (np.arange(cam.width)[:, None] + offs[None]).reshape(-1)
    v = (np.arange(cam.height)[:, None] + offs[None]).reshape(-1)
    uu, vv = np.meshgrid(u, v)
    d_cam = np.stack([(uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy, np.ones_like(uu)], axis=-1)
    return cam.center, d_cam @ cam.R  # row vectors: d_world = R^T d_cam


class MeshRaycaster:
    """Ray-casting of one textured triangle mesh (open3d): z-depth at pixel centres, and the surface seen
    through each colour ray, which the scene renderers shade (TabletopRenderer, room.RoomRenderer)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, face_object: np.ndarray, textures: list[Texture]):
        o3d = _o3d()
        self.scene = o3d.t.geometry.RaycastingScene()
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(vertices.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(faces.astype(np.int32))
        self.scene.add_triangles(mesh)
        self.face_object, self.textures = face_object, textures

    def _cast(self, origins: np.ndarray, dirs: np.ndarray) -> dict[str, np.ndarray]:
        o3d = _o3d()
        rays = np.concatenate([np.broadcast_to(origins, dirs.shape), dirs], axis=-1).astype(np.float32)
        ans = self.scene.cast_rays(o3d.core.Tensor(rays.reshape(-1, 6)))
        return {"t": ans["t_hit"].numpy(), "prim": ans["primitive_ids"].numpy(),
                "normal": ans["primitive_normals"].numpy()}

    def depth(self, cam: Camera) -> np.ndarray:
        """(H, W) float32 z-depth at pixel centres (ray directions have camera z = 1); NaN on a miss."""
        o, d = pixel_rays(cam, 1)
        t = self._cast(o, d)["t"].reshape(cam.height, cam.width)
        return np.where(np.isfinite(t), t, np.nan).astype(np.float32)

    def _surface(self, cam: Camera, sub: int):
        """The `sub` x `sub` colour rays per pixel -> (d (R, 3), ok (R,) hit mask, p hit points, n normals
        facing the camera, albedo) for the hits."""
        o, d = pixel_rays(cam, sub)
        d = d.reshape(-1, 3)
        hit = self._cast(o, d)
        ok = np.isfinite(hit["t"])
        p = o + d[ok] * hit["t"][ok, None]
        n = hit["normal"][ok].astype(np.float64)
        n *= np.where((n * d[ok]).sum(1, keepdims=True) > 0, -1.0, 1.0)  # face the camera
        obj = self.face_object[hit["prim"][ok]]
        albedo = np.zeros((len(p), 3))
        for i, tex in enumerate(self.textures):
            sel = obj == i
            if sel.any():
                albedo[sel] = tex.albedo(p[sel])
        return d, ok, p, n, albedo


def pixel_average(rgb: np.ndarray, cam: Camera, sub: int) -> np.ndarray:
    """(H * sub * W * sub, 3) ray colours in [0, 1] -> (H, W, 3) uint8 image, each pixel's rays averaged."""
    img = rgb.reshape(cam.height, sub, cam.width, sub, 3).mean(axis=(1, 3))
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


class TabletopRenderer(MeshRaycaster):
    """Ray-casts one tabletop scene: colour with Lambert + shadows, z-depth at pixel centres."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, face_object: np.ndarray, textures: list[Texture],
                 light_dir: np.ndarray, light: float, ambient: float):
        super().__init__(vertices, faces, face_object, textures)
        self.light_dir = light_dir / np.linalg.norm(light_dir)
        self.light, self.ambient = light, ambient

    def labels(self, cam: Camera, kinds: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """(class, instance) uint8 maps (H, W) at pixel centres; `kinds` per object, index 0 the ground."""
        o, d = pixel_rays(cam, 1)
        hit = self._cast(o, d)
        ok = np.isfinite(hit["t"])
        inst = np.zeros(ok.shape, np.int64)
        inst[ok] = self.face_object[hit["prim"][ok]] + 1
        lut = np.array([0] + [_KIND_CLASS[k] for k in kinds])
        return lut[inst].reshape(cam.height, cam.width).astype(np.uint8), inst.reshape(cam.height, cam.width).astype(np.uint8)

    def color(self, cam: Camera, sub: int) -> np.ndarray:
        """(H, W, 3) uint8 image, `sub` x `sub` rays per pixel averaged."""
        d, ok, p, n, albedo = self._surface(cam, sub)
        rgb = np.tile(BACKGROUND_RGB, (len(d), 1))
        lambert = np.clip(n @ self.light_dir, 0, None)
        # shadow rays start slightly off the surface so they do not hit it again
        shadow_rays = np.concatenate([p + n * 1e-4, np.broadcast_to(self.light_dir, p.shape)], axis=1)
        o3d = _o3d()
        lit = ~np.isfinite(self.scene.cast_rays(o3d.core.Tensor(shadow_rays.astype(np.float32)))["t_hit"].numpy())
        shade = self.ambient + self.light * lambert * lit
        rgb[ok] = albedo * shade[:, None]
        return pixel_average(rgb, cam, sub)


def make_scene(cfg: TabletopConfig, index: int) -> dict:
    """Generate scene `index` in memory -> dict with vertices, faces, face_object, textures, cameras, renderer."""
    rng = np.random.default_rng([cfg.seed, index])
    meshes, textures, kinds = build_objects(cfg, rng)
    vertices, faces, face_object = merge_meshes(meshes)
    az, el = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(35, 70))
    light_dir = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    light, ambient = float(rng.uniform(0.6, 0.9)), float(rng.uniform(0.2, 0.4))
    cams = hemisphere_cameras(cfg, rng)
    renderer = TabletopRenderer(vertices, faces, face_object, textures, light_dir, light, ambient)
    return {"vertices": vertices, "faces": faces, "face_object": face_object, "textures": textures, "kinds": kinds,
            "cameras": cams, "renderer": renderer, "light_dir": light_dir, "light": light, "ambient": ambient}


def write_mesh_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary PLY triangle mesh (open3d writer)."""
    o3d = _o3d()
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces.astype(np.int32)))
    path.parent.mkdir(parents=True, exist_ok=True)
    if not o3d.io.write_triangle_mesh(str(path), m, write_ascii=False):
        raise OSError(f"{path}: open3d could not write the mesh")


def write_masks(scene_dir: Path, view: int, cls: np.ndarray, inst: np.ndarray, compress: int = 3) -> None:
    """masks/class/NNNN.png and masks/instance/NNNN.png (8-bit grey), written atomically."""
    from PIL import Image

    from reconbench.atomic import atomic_path

    for sub, arr in (("class", cls), ("instance", inst)):
        path = Path(scene_dir) / "masks" / sub / f"{view:04d}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            Image.fromarray(arr, "L").save(tmp, format="PNG", compress_level=compress)


def write_mask_legend(scene_dir: Path, kinds: list[str]) -> None:
    """masks/classes.json: class names by id and the class of each instance id."""
    import json

    from reconbench.atomic import atomic_path

    legend = {"classes": list(CLASSES), "instance_class": [0] + [_KIND_CLASS[k] for k in kinds],
              "ignore": "none: every pixel is labelled (0 = background)"}
    path = Path(scene_dir) / "masks" / "classes.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(legend, indent=2) + "\n")


def ingest(src, scenes_root: Path, ctx) -> list[str]:
    """Ingest reader for kind `synthetic_tabletop`: write `src.options.n_scenes` scenes `<name>_NN`.

    `src` is an ingest SourceConfig (its `options` are TabletopConfig fields); `ctx.seed` is mixed
    into the options' seed so the run-wide seed changes every scene.
    """
    from reconbench.config import from_dict
    from reconbench.ingest.common import new_scene_dir, save_depth, save_png

    cfg = from_dict(TabletopConfig, dict(src.options or {}), f"ingest source {src.name!r} (synthetic_tabletop) options")
    cfg.seed = int(cfg.seed) + 1000 * int(getattr(ctx, "seed", 0))
    compress = int(getattr(ctx, "png_compress_level", 3))
    names = []
    for s in tqdm(range(cfg.n_scenes), desc=f"ingest {src.name}", unit="scene", leave=False):
        name = f"{src.name}_{s:02d}"
        sc = make_scene(cfg, s)
        scene_dir = new_scene_dir(Path(scenes_root), name)
        for cam in sc["cameras"]:
            save_png(scene_dir / cam.image, sc["renderer"].color(cam, cfg.supersample), compress)
            save_depth(scene_dir, cam.view, sc["renderer"].depth(cam))
            write_masks(scene_dir, cam.view, *sc["renderer"].labels(cam, sc["kinds"]), compress)
        write_mask_legend(scene_dir, sc["kinds"])
        write_cameras(scene_dir / "cameras.parquet", sc["cameras"])
        write_mesh_ply(scene_dir / "geometry" / "mesh.ply", sc["vertices"], sc["faces"])
        write_scene_info(scene_dir, SceneInfo(
            name=name, kind="synthetic_tabletop", provenance=f"procedural tabletop, seed {cfg.seed}, scene {s}",
            license="generated by reconbench (no third-party content)", has_gt_cameras=True,
            extra={"objects": sc["kinds"], "textures": [t.kind for t in sc["textures"]],
                   "light_dir": sc["light_dir"].tolist(), "light": sc["light"], "ambient": sc["ambient"],
                   "table_size": cfg.table_size, "run_sfm": False}))
        names.append(name)
    return names

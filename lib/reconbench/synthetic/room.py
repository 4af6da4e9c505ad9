"""Procedural indoor rooms (NYU-like RGB-D): floor, walls, ceiling, furniture-like boxes and cylinders.

Ingest kind `synthetic_room`. A room is a closed box of 3-7 m by 3-7 m, 2.4-3.1 m high, with
textured floor (tiles, planks or noise), walls and ceiling, and box furniture (tables, cabinets,
beds, shelves against the walls) and cylinders (stools, columns, lamps). It is lit by 1-3 point
lights under the ceiling (inverse-square falloff, cast shadows) plus a random ambient term, so
brightness and shadows vary from room to room. Cameras stand at eye height (1.1-1.8 m) in free
floor space and look across the room slightly downwards, as a hand-held Kinect does. Rendering
is open3d's RaycastingScene (headless, CPU) as in `synthetic/tabletop.py`, with its solid
textures scaled to room size. Output is the canonical scene format:

    <name>_NN/images/NNNN.png, depth/NNNN.npy (z-depth, metres), cameras.parquet, scene.json,
    geometry/mesh.ply

Everything is drawn from `numpy.random.default_rng([seed, scene])`: the same options give the
same bytes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from reconbench.scene import Camera, SceneInfo, look_at, write_cameras, write_scene_info
from reconbench.synthetic.tabletop import (MeshRaycaster, Texture, _o3d, merge_meshes, pixel_average, random_texture,
                                          write_mesh_ply)

log = logging.getLogger("reconbench.synthetic.room")


@dataclass
class RoomConfig:
    """Options of a `synthetic_room` source (one source yields `n_scenes` rooms)."""

    n_scenes: int = 8
    views: int = 6                        # camera views per room
    width: int = 64
    height: int = 48
    fov_deg: float = 58.0                 # horizontal field of view (Kinect: ~58 degrees)
    room_size: tuple[float, float] = (3.0, 7.0)      # floor edge range (m)
    room_height: tuple[float, float] = (2.4, 3.1)
    # camera pitch below the horizon (deg; negative looks up). Real indoor frames (NYU) often show the
    # ceiling in their top rows; with pitches of 5-25 deg down the ceiling is almost never in view
    pitch_deg: tuple[float, float] = (5.0, 25.0)
    furniture: tuple[int, int] = (3, 8)   # min, max furniture pieces
    lights: tuple[int, int] = (1, 3)      # min, max point lights
    supersample: int = 2                  # colour rays per pixel side (anti-aliasing)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_scenes < 1 or self.views < 1:
            raise ValueError(f"need n_scenes >= 1 and views >= 1, got {self.n_scenes}, {self.views}")
        if self.width < 8 or self.height < 8:
            raise ValueError(f"image size {self.width}x{self.height} is too small (>= 8 px per side)")
        if not 5.0 < self.fov_deg < 170.0:
            raise ValueError(f"fov_deg must be in (5, 170), got {self.fov_deg}")
        for key in ("room_size", "room_height", "furniture", "lights"):
            lo, hi = getattr(self, key)
            if not 0 < lo <= hi:
                raise ValueError(f"{key} must be (min, max) with 0 < min <= max, got {getattr(self, key)}")
        if not -60.0 < self.pitch_deg[0] <= self.pitch_deg[1] < 60.0:
            raise ValueError(f"pitch_deg must be (min, max) with -60 < min <= max < 60, got {self.pitch_deg}")
        if self.room_size[0] < 2.0:
            raise ValueError(f"room_size must start at >= 2 m (cameras need free floor), got {self.room_size}")
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample}")


def room_texture(rng: np.random.Generator, plain: bool, scale: float) -> Texture:
    """A tabletop solid texture with its periods multiplied by `scale` (room surfaces are metres across)."""
    tex = random_texture(rng, plain)
    tex.freqs = tex.freqs / scale
    tex.scale = tex.scale * scale
    return tex


def _box(o3d, lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
    m.translate(lo)
    return m


def build_room(cfg: RoomConfig, rng: np.random.Generator) -> dict:
    """Random room -> dict(meshes, textures, kinds, size (lx, ly, lz), footprints [(x, y, r)])."""
    o3d = _o3d()
    lx, ly = rng.uniform(*cfg.room_size, 2)
    lz = float(rng.uniform(*cfg.room_height))
    t = 0.05  # shell thickness; the inner faces bound the room [0, lx] x [0, ly] x [0, lz]
    meshes = [_box(o3d, (-t, -t, -t), (lx + t, ly + t, 0)),            # floor
              _box(o3d, (-t, -t, lz), (lx + t, ly + t, lz + t)),        # ceiling
              _box(o3d, (-t, -t, 0), (0, ly + t, lz)), _box(o3d, (lx, -t, 0), (lx + t, ly + t, lz)),
              _box(o3d, (0, -t, 0), (lx, 0, lz)), _box(o3d, (0, ly, 0), (lx, ly + t, lz))]
    floor = room_texture(rng, plain=False, scale=float(rng.uniform(6, 12)))
    floor.kind = ["checker", "stripes", "noise"][rng.integers(3)]  # tiles, planks, carpet
    wall_tex = room_texture(rng, plain=rng.random() < 0.4, scale=float(rng.uniform(8, 20)))
    wall_tex.contrast = min(wall_tex.contrast, 0.35)
    if rng.random() < 0.5:   # painted plaster, or (as in basements and offices) beams, panels, tiles
        ceiling = Texture("plain", np.full(3, rng.uniform(0.75, 0.95)), np.zeros(3))
    else:
        ceiling = room_texture(rng, plain=False, scale=float(rng.uniform(6, 12)))
        ceiling.kind = ["checker", "stripes"][rng.integers(2)]
    textures = [floor, ceiling] + [wall_tex] * 4
    kinds = ["floor", "ceiling", "wall", "wall", "wall", "wall"]
    if rng.random() < 0.5:  # one accent wall
        textures[2 + int(rng.integers(4))] = room_texture(rng, plain=False, scale=float(rng.uniform(5, 12)))
    placed: list[tuple[float, float, float]] = []
    n = int(rng.integers(cfg.furniture[0], cfg.furniture[1] + 1))
    for _ in range(n):
        kind = ["table", "cabinet", "bed", "shelf", "stool", "column"][rng.integers(6)]
        if kind in ("stool", "column"):
            r = float(rng.uniform(0.15, 0.3) if kind == "stool" else rng.uniform(0.15, 0.25))
            h = float(rng.uniform(0.4, 0.8) if kind == "stool" else lz)
            dims, foot = None, r
        else:
            w, d, h = {"table": (rng.uniform(0.8, 1.6), rng.uniform(0.6, 1.0), rng.uniform(0.7, 0.8)),
                       "cabinet": (rng.uniform(0.5, 1.2), rng.uniform(0.4, 0.6), rng.uniform(0.8, 1.9)),
                       "bed": (rng.uniform(1.4, 2.0), rng.uniform(0.9, 1.8), rng.uniform(0.4, 0.6)),
                       "shelf": (rng.uniform(0.8, 1.8), rng.uniform(0.25, 0.4), rng.uniform(1.2, 2.2))}[kind]
            dims, foot = np.array([w, d, h]), float(np.hypot(w, d) / 2)
        for _try in range(60):
            if kind in ("cabinet", "shelf", "bed") and rng.random() < 0.8:
                side = int(rng.integers(4))  # against a wall
                along = rng.uniform(foot, (lx if side < 2 else ly) - foot)
                off = dims[1] / 2 + 0.02
                x, y = [(along, off), (along, ly - off), (off, along), (lx - off, along)][side]
                yaw = [0.0, 0.0, np.pi / 2, np.pi / 2][side]
            else:
                x, y = rng.uniform(foot + 0.1, lx - foot - 0.1), rng.uniform(foot + 0.1, ly - foot - 0.1)
                yaw = float(rng.uniform(0, np.pi))
            if all(np.hypot(x - px, y - py) > foot + pr + 0.05 for px, py, pr in placed):
                break
        else:
            continue  # the room is full
        if dims is None:
            m = o3d.geometry.TriangleMesh.create_cylinder(r, h, resolution=32, split=1)
            m.translate((x, y, h / 2))
        elif kind == "table":  # a top on four legs
            top = _box(o3d, (-dims[0] / 2, -dims[1] / 2, dims[2] - 0.05), (dims[0] / 2, dims[1] / 2, dims[2]))
            for sx in (-1, 1):
                for sy in (-1, 1):
                    cx, cy = sx * (dims[0] / 2 - 0.06), sy * (dims[1] / 2 - 0.06)
                    top += _box(o3d, (cx - 0.03, cy - 0.03, 0), (cx + 0.03, cy + 0.03, dims[2] - 0.05))
            m = top
        else:
            m = _box(o3d, (-dims[0] / 2, -dims[1] / 2, 0), (dims[0] / 2, dims[1] / 2, dims[2]))
        if dims is not None:
            m.rotate(o3d.geometry.get_rotation_matrix_from_xyz((0, 0, yaw)), center=(0, 0, 0))
            m.translate((x, y, 0))
        meshes.append(m)
        textures.append(room_texture(rng, plain=rng.random() < 0.3, scale=float(rng.uniform(2, 6))))
        kinds.append(kind)
        placed.append((x, y, foot))
    return {"meshes": meshes, "textures": textures, "kinds": kinds, "size": (float(lx), float(ly), lz),
            "footprints": placed}


def room_cameras(cfg: RoomConfig, size: tuple[float, float, float], footprints: list, rng: np.random.Generator
                 ) -> list[Camera]:
    """`cfg.views` cameras at eye height in free floor space, looking across the room (pitch `cfg.pitch_deg`)."""
    lx, ly, lz = size
    fx = cfg.width / 2 / np.tan(np.radians(cfg.fov_deg) / 2)
    cams: list[Camera] = []
    for i in range(cfg.views):
        for _try in range(200):
            eye_xy = rng.uniform([0.4, 0.4], [lx - 0.4, ly - 0.4])
            if all(np.hypot(*(eye_xy - (px, py))) > pr + 0.35 for px, py, pr in footprints):
                break
        eye = np.array([*eye_xy, rng.uniform(1.1, min(1.8, lz - 0.3))])
        # look towards a point on the far side of the room, pitched by `pitch_deg` (mostly down)
        centre = np.array([lx / 2, ly / 2])
        away = centre - eye_xy if np.linalg.norm(centre - eye_xy) > 0.3 else rng.normal(size=2)
        ang = np.arctan2(away[1], away[0]) + rng.uniform(-0.6, 0.6)
        dist = rng.uniform(2.0, 4.0)
        target = np.array([eye[0] + dist * np.cos(ang), eye[1] + dist * np.sin(ang),
                           eye[2] - dist * np.tan(np.radians(rng.uniform(*cfg.pitch_deg)))])
        R, t = look_at(eye, target)
        cams.append(Camera(i, cfg.width, cfg.height, fx, fx, (cfg.width - 1) / 2, (cfg.height - 1) / 2, R, t,
                           image=f"images/{i:04d}.png", source="gt"))
    return cams


class RoomRenderer(MeshRaycaster):
    """Ray-casts one room: Lambert shading from point lights with inverse-square falloff and shadows."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, face_object: np.ndarray, textures: list[Texture],
                 lights: np.ndarray, power: np.ndarray, ambient: float):
        super().__init__(vertices, faces, face_object, textures)
        self.lights, self.power, self.ambient = lights, power, ambient

    def color(self, cam: Camera, sub: int) -> np.ndarray:
        """(H, W, 3) uint8 image, `sub` x `sub` rays per pixel averaged."""
        d, ok, p, n, albedo = self._surface(cam, sub)
        rgb = np.zeros((len(d), 3))
        shade = np.full(len(p), self.ambient)
        for light, power in zip(self.lights, self.power):
            to_l = light - p
            dist = np.linalg.norm(to_l, axis=1)
            ldir = to_l / dist[:, None]
            lambert = np.clip((n * ldir).sum(1), 0, None)
            start = p + n * 1e-3  # off the surface, so the shadow ray does not hit it again
            t_hit = self._cast(start, ldir)["t"]
            lit = ~(t_hit < dist - 2e-3)
            shade += power * lambert * lit / (1.0 + dist**2)
        rgb[ok] = albedo * shade[:, None]
        return pixel_average(rgb, cam, sub)


def make_room(cfg: RoomConfig, index: int) -> dict:
    """Generate room `index` in memory -> dict with geometry, textures, lights, cameras and the renderer."""
    rng = np.random.default_rng([cfg.seed, index])
    room = build_room(cfg, rng)
    vertices, faces, face_object = merge_meshes(room["meshes"])
    lx, ly, lz = room["size"]
    k = int(rng.integers(cfg.lights[0], cfg.lights[1] + 1))
    lights = np.column_stack([rng.uniform(0.3, lx - 0.3, k), rng.uniform(0.3, ly - 0.3, k), np.full(k, lz - 0.15)])
    # total light power scaled to the room size, so small and large rooms are similarly exposed
    power = rng.dirichlet(np.ones(k)) * rng.uniform(2.0, 5.0) * (1 + (lx**2 + ly**2) / 16) ** 0.5
    ambient = float(rng.uniform(0.08, 0.25))
    cams = room_cameras(cfg, room["size"], room["footprints"], rng)
    renderer = RoomRenderer(vertices, faces, face_object, room["textures"], lights, power, ambient)
    return {**room, "vertices": vertices, "faces": faces, "face_object": face_object, "lights": lights,
            "power": power, "ambient": ambient, "cameras": cams, "renderer": renderer}


def write_room(cfg: RoomConfig, index: int, scene_dir: Path, name: str, compress: int = 3) -> None:
    """Render room `index` into the (new, empty) canonical scene folder `scene_dir`."""
    from PIL import Image

    from reconbench.atomic import atomic_path

    sc = make_room(cfg, index)
    for cam in sc["cameras"]:
        with atomic_path(scene_dir / cam.image) as tmp:
            Image.fromarray(sc["renderer"].color(cam, cfg.supersample), "RGB").save(tmp, format="PNG",
                                                                                    compress_level=compress)
        with atomic_path(scene_dir / "depth" / f"{cam.view:04d}.npy") as tmp:
            np.save(tmp, sc["renderer"].depth(cam))
    write_cameras(scene_dir / "cameras.parquet", sc["cameras"])
    write_mesh_ply(scene_dir / "geometry" / "mesh.ply", sc["vertices"], sc["faces"])
    write_scene_info(scene_dir, SceneInfo(
        name=name, kind="synthetic_room", provenance=f"procedural indoor room, seed {cfg.seed}, scene {index}",
        license="generated by reconbench (no third-party content)", has_gt_cameras=True,
        extra={"objects": sc["kinds"], "room_size": list(sc["size"]), "lights": sc["lights"].tolist(),
               "light_power": sc["power"].tolist(), "ambient": sc["ambient"], "run_sfm": False}))


def ingest(src, scenes_root: Path, ctx) -> list[str]:
    """Ingest reader for kind `synthetic_room`: write `src.options.n_scenes` rooms `<name>_NN`.

    `src` is an ingest SourceConfig (its `options` are RoomConfig fields); `ctx.seed` is mixed into
    the options' seed so the run-wide seed changes every room.
    """
    from reconbench.config import from_dict
    from reconbench.ingest.common import new_scene_dir

    cfg = from_dict(RoomConfig, dict(src.options or {}), f"ingest source {src.name!r} (synthetic_room) options")
    cfg.seed = int(cfg.seed) + 1000 * int(getattr(ctx, "seed", 0))
    compress = int(getattr(ctx, "png_compress_level", 3))
    names = []
    for s in tqdm(range(cfg.n_scenes), desc=f"ingest {src.name}", unit="scene", leave=False):
        name = f"{src.name}_{s:02d}"
        write_room(cfg, s, new_scene_dir(Path(scenes_root), name), name, compress)
        names.append(name)
    return names

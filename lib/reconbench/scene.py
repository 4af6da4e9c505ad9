"""The canonical scene format (`data/scenes/<name>/`), see docs/design.md.

```
scene.json          name, kind, units, up axis, provenance, license, extra metadata
images/NNNN.png     8-bit RGB
depth/NNNN.npy      optional, float32 z-depth in metres, NaN = unknown
masks/              optional per-pixel labels at pixel centres, 8-bit grey PNGs:
  class/NNNN.png      semantic class id (0 = background); names in masks/classes.json `classes`
  instance/NNNN.png   instance id (0 = background); `instance_class` maps it to its class
cameras.parquet     one row per view (see CAMERA_COLUMNS); OpenCV axes, world-to-camera R, t
geometry/           optional: mesh.ply, points.ply, skeleton.parquet, anything else
```
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from reconbench.atomic import atomic_path
from reconbench.geometry import scale_intrinsics

CAMERA_COLUMNS = ("view", "image", "width", "height", "fx", "fy", "cx", "cy", "dist", "R", "t", "source")


class SceneError(ValueError):
    """A scene on disk is missing or malformed; the message names the file and the fix."""


# A scene or source name becomes a folder name: no separators, no "." / "..", no leading "." or "-".
SCENE_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,199}$")


def check_scene_name(name: object, what: str = "scene name") -> str:
    """`name` if it is a valid scene/source name (letters, digits, `_ . -`; starts with a letter, digit or `_`;
    at most 200 characters), else SceneError naming it and the rule."""
    if not isinstance(name, str) or not SCENE_NAME_RE.match(name):
        raise SceneError(f"{what} {name!r} is not allowed: use letters, digits and _ . - (starting with a letter, "
                         f"digit or _, at most 200 characters), e.g. {_suggest(name)!r}")
    return name


def _suggest(name: object) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).lstrip(".-_")[:200] or "scene"


def scene_dir(scenes_root: str | Path, name: str) -> Path:
    """`scenes_root/<name>`: the one place a scene folder path is built (every reader and generator uses it).

    Validates `name` (see `check_scene_name`) and refuses a path that resolves outside `scenes_root`
    (e.g. through a symlink), so no source name can make ingest write anywhere else. Does not create it.
    """
    check_scene_name(name)
    root = Path(scenes_root)
    d = root / name
    real_root, real = root.resolve(), d.resolve()
    if real.parent != real_root:
        raise SceneError(f"scene folder {d} resolves to {real}, outside {real_root}; remove the link or rename "
                         f"the source")
    return d


@dataclass
class Camera:
    """One pinhole camera. `R` (3, 3) and `t` (3,) map world to camera: x_cam = R @ x_world + t.

    OpenCV axes: x right, y down, z forward. `dist` holds OpenCV distortion coefficients
    (empty = none). `source` is "gt" (ground truth) or "sfm" (estimated).
    """

    view: int
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    R: np.ndarray
    t: np.ndarray
    image: str = ""
    dist: tuple[float, ...] = ()
    source: str = "gt"

    def __post_init__(self) -> None:
        self.R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        self.t = np.asarray(self.t, dtype=np.float64).reshape(3)
        if not (self.fx > 0 and self.fy > 0):
            raise SceneError(f"camera {self.view}: focal length must be positive, got fx={self.fx}, fy={self.fy}")
        if not (np.all(np.isfinite(self.R)) and np.all(np.isfinite(self.t))):
            raise SceneError(f"camera {self.view}: R or t is not finite")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates, C = -R^T t."""
        return -self.R.T @ self.t

    @property
    def world_to_cam(self) -> np.ndarray:
        """(4, 4) homogeneous world-to-camera matrix."""
        m = np.eye(4)
        m[:3, :3] = self.R
        m[:3, 3] = self.t
        return m

    def scaled(self, s: float) -> "Camera":
        """The same camera for an image resized by factor `s` (pixel-centre convention)."""
        w, h = int(round(self.width * s)), int(round(self.height * s))
        K = scale_intrinsics(self.K, w / self.width, h / self.height)
        return Camera(self.view, w, h, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                      self.R, self.t, self.image, self.dist, self.source)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera (R (3,3), t (3,)) for an OpenCV camera at `eye` looking at `target`."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows are camera axes in world coordinates
    return R, -R @ eye


def write_cameras(path: str | Path, cameras: Iterable[Camera]) -> None:
    """Write cameras as Parquet (one row per view), atomically."""
    cams = list(cameras)
    table = pa.table({
        "view": pa.array([c.view for c in cams], pa.int32()),
        "image": pa.array([c.image for c in cams], pa.string()),
        "width": pa.array([c.width for c in cams], pa.int32()),
        "height": pa.array([c.height for c in cams], pa.int32()),
        "fx": [float(c.fx) for c in cams], "fy": [float(c.fy) for c in cams],
        "cx": [float(c.cx) for c in cams], "cy": [float(c.cy) for c in cams],
        "dist": pa.array([list(map(float, c.dist)) for c in cams], pa.list_(pa.float64())),
        "R": pa.array([c.R.reshape(-1).tolist() for c in cams], pa.list_(pa.float64(), 9)),
        "t": pa.array([c.t.tolist() for c in cams], pa.list_(pa.float64(), 3)),
        "source": pa.array([c.source for c in cams], pa.string()),
    })
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_cameras(path: str | Path) -> list[Camera]:
    """Read cameras written by `write_cameras`. Raises SceneError naming the file if malformed."""
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{path}: camera file missing; re-run the ingest (or poses) stage that writes it")
    try:
        rows = pq.read_table(path).to_pylist()
    except Exception as e:  # pyarrow raises several types for corrupt files
        raise SceneError(f"{path}: not a readable Parquet camera table ({e}); delete it and re-run ingest") from e
    missing = set(CAMERA_COLUMNS) - set(rows[0].keys() if rows else CAMERA_COLUMNS)
    if missing:
        raise SceneError(f"{path}: camera table lacks columns {sorted(missing)}")
    return [Camera(view=r["view"], width=r["width"], height=r["height"], fx=r["fx"], fy=r["fy"], cx=r["cx"],
                   cy=r["cy"], R=np.array(r["R"]), t=np.array(r["t"]), image=r["image"],
                   dist=tuple(r["dist"] or ()), source=r["source"]) for r in rows]


def write_ply(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> None:
    """Binary little-endian PLY point cloud (float32 x y z, optional uint8 red green blue), atomically.

    points (P, 3); colors (P, 3) either integers 0..255 (written as uint8) or floats in [0, 1] (scaled
    by 255, rounded and clipped).
    """
    points = np.asarray(points, dtype="<f4").reshape(-1, 3)
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(points)}",
              "property float x", "property float y", "property float z"]
    dtype = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        colors = np.asarray(colors).reshape(-1, 3)
        if len(colors) != len(points):
            raise ValueError(f"{path}: {len(points)} points but {len(colors)} colours")
        if np.issubdtype(colors.dtype, np.floating):
            colors = np.clip(np.round(colors * 255), 0, 255)
        colors = colors.astype(np.uint8)
        header += ["property uchar red", "property uchar green", "property uchar blue"]
        dtype += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    header.append("end_header")
    rec = np.empty(len(points), dtype=dtype)
    rec["x"], rec["y"], rec["z"] = points.T
    if colors is not None:
        rec["red"], rec["green"], rec["blue"] = colors.T
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(("\n".join(header) + "\n").encode("ascii") + rec.tobytes())


def read_ply_points(path: str | Path) -> np.ndarray:
    """(P, 3) float64 vertex positions of a PLY file (points or mesh), via open3d; (0, 3) when it has none."""
    import open3d as o3d

    return np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=np.float64).reshape(-1, 3)


@dataclass
class SceneInfo:
    """Contents of scene.json."""

    name: str
    kind: str
    units: str = "metres"
    up: str = "z"
    provenance: str = ""
    license: str = ""
    has_gt_cameras: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


def write_scene_info(scene_dir: str | Path, info: SceneInfo) -> None:
    with atomic_path(Path(scene_dir) / "scene.json") as tmp:
        tmp.write_text(json.dumps(asdict(info), indent=2, sort_keys=True) + "\n")


def read_scene_info(scene_dir: str | Path) -> SceneInfo:
    p = Path(scene_dir) / "scene.json"
    if not p.is_file():
        raise SceneError(f"{p}: missing; {scene_dir} is not a canonical scene (re-run ingest)")
    try:
        return SceneInfo(**json.loads(p.read_text()))
    except (json.JSONDecodeError, TypeError) as e:
        raise SceneError(f"{p}: malformed scene.json ({e})") from e


@dataclass
class Scene:
    """A canonical scene folder opened for reading."""

    root: Path
    info: SceneInfo

    @classmethod
    def open(cls, root: str | Path) -> "Scene":
        root = Path(root)
        return cls(root, read_scene_info(root))

    @property
    def name(self) -> str:
        return self.info.name

    def image_paths(self) -> list[Path]:
        return sorted((self.root / "images").glob("*.png"))

    def cameras(self) -> list[Camera]:
        """Ground-truth cameras if the scene has them (cameras.parquet), else []."""
        p = self.root / "cameras.parquet"
        return read_cameras(p) if p.exists() else []

    def load_image(self, i: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of view i."""
        from PIL import Image

        return np.asarray(Image.open(self.image_paths()[i]).convert("RGB"))

    def load_masks(self, i: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(class (H, W), instance (H, W)) uint8 label maps of view i, or None if the scene has none."""
        from PIL import Image

        c, n = (self.root / "masks" / sub / f"{i:04d}.png" for sub in ("class", "instance"))
        if not (c.exists() and n.exists()):
            return None
        return np.asarray(Image.open(c)), np.asarray(Image.open(n))

    def load_depth(self, i: int) -> np.ndarray | None:
        """(H, W) float32 z-depth of view i in metres (NaN unknown), or None."""
        p = self.root / "depth" / f"{i:04d}.npy"
        return np.load(p) if p.exists() else None


def list_scenes(scenes_root: str | Path) -> list[Scene]:
    root = Path(scenes_root)
    return [Scene.open(d) for d in sorted(root.iterdir()) if (d / "scene.json").exists()] if root.exists() else []

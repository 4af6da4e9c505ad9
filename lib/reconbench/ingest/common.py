"""Shared helpers for ingest readers: the reader context, errors, image loading and scene writing.

Every reader writes canonical scenes (see `reconbench.scene`) into a fresh folder under the
temporary scenes root that `run_ingest` swaps into place at the end, so helpers here write
files directly (the whole folder is atomic) instead of one temp file per output.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps

from reconbench.scene import SCENE_NAME_RE, scene_dir
from reconbench.geometry import resize_nearest  # noqa: F401 (the readers import it from here)

log = logging.getLogger("reconbench.ingest")

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp")
MIN_IMAGE_SIDE = 16   # px; smaller photos hold nothing SfM or a model can use (the ingest max_image_size floor)


class IngestError(ValueError):
    """A source cannot be ingested; the message names the file or source and the fix."""


@dataclass(frozen=True)
class IngestContext:
    """What every reader gets besides its source: the run-wide seed and image size limit.

    `repo_root` anchors relative source paths; `png_compress_level` trades PNG size for speed.
    """

    seed: int = 0
    max_image_size: int = 1600
    repo_root: Path = Path(".")
    png_compress_level: int = 3

    def resolve(self, path: str | Path) -> Path:
        """A source path relative to the repo root (absolute paths pass through)."""
        p = Path(path).expanduser()
        return p if p.is_absolute() else self.repo_root / p


def scene_name(*parts: str) -> str:
    """Join parts with '_' and replace characters unsafe in folder names: ("trees", "Lille 2") -> "trees_Lille_2"."""
    name = "_".join(p for p in parts if p)
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_.")
    if not SCENE_NAME_RE.match(name):
        raise IngestError(f"cannot build a valid scene name from {parts!r}")
    return name


def new_scene_dir(scenes_root: Path, name: str) -> Path:
    """Create the empty folder `scenes_root/<name>/` (path from `reconbench.scene.scene_dir`, which validates
    the name and refuses anything outside `scenes_root`); a second scene of the same name is an error."""
    d = scene_dir(scenes_root, name)
    if d.exists():
        raise IngestError(f"duplicate scene name {name!r}: two sources produce it; rename one source")
    d.mkdir(parents=True)
    return d


def list_images(folder: Path) -> list[Path]:
    """Image files directly in `folder`, sorted by name (hidden files ignored)."""
    return sorted(p for p in Path(folder).iterdir()
                  if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith("."))


def load_rgb(path: Path, exif_transpose: bool = True) -> Image.Image:
    """Open an image fully (so truncation is detected now), honour EXIF orientation, convert to RGB.

    Raises IngestError naming the file if it is unreadable, corrupt or truncated, or smaller than
    MIN_IMAGE_SIDE pixels on a side.
    """
    try:
        with Image.open(path) as im:
            im.load()  # decodes every byte: a truncated JPEG/PNG raises here, not later
            if exif_transpose:
                im = ImageOps.exif_transpose(im)
            rgb = im.convert("RGB")
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as e:
        raise IngestError(f"{path}: cannot read image ({e}); replace or remove the file "
                          f"(or set option skip_bad: true for an `images` source)") from e
    if min(rgb.size) < MIN_IMAGE_SIDE:
        err = IngestError(f"{path}: image is {rgb.width}x{rgb.height} pixels, smaller than {MIN_IMAGE_SIDE} on a "
                          f"side; replace or remove the file (or set option skip_bad: true for an `images` source)")
        err.__cause__ = ValueError(f"{rgb.width}x{rgb.height} pixels, below {MIN_IMAGE_SIDE} on a side")
        raise err
    return rgb


def fit_scale(width: int, height: int, max_size: int) -> float:
    """Scale factor that brings the long side to at most `max_size` (1.0 if already small enough)."""
    if max_size <= 0:
        raise IngestError(f"max_image_size must be positive, got {max_size}")
    long_side = max(width, height)
    return 1.0 if long_side <= max_size else max_size / long_side


def resize_to(img: Image.Image, width: int, height: int) -> Image.Image:
    """Resize to exactly (width, height) with an antialiasing filter; no-op if already that size."""
    if img.size == (width, height):
        return img
    return img.resize((width, height), Image.Resampling.LANCZOS)


def save_png(path: Path, rgb: Image.Image | np.ndarray, compress_level: int = 3) -> None:
    """Write an 8-bit RGB PNG. `rgb`: PIL image or (H, W, 3) uint8 array."""
    if isinstance(rgb, np.ndarray):
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"expected (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
        rgb = Image.fromarray(rgb, "RGB")
    path.parent.mkdir(parents=True, exist_ok=True)
    rgb.convert("RGB").save(path, format="PNG", compress_level=compress_level)


def image_rel(i: int) -> str:
    """Canonical image path of view i inside a scene: 'images/NNNN.png'."""
    return f"images/{i:04d}.png"


def save_depth(scene_dir: Path, i: int, depth: np.ndarray) -> None:
    """Write depth/NNNN.npy: (H, W) float32 z-depth in metres, NaN = unknown."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
    (scene_dir / "depth").mkdir(parents=True, exist_ok=True)
    np.save(scene_dir / "depth" / f"{i:04d}.npy", depth)


_LICENSE_FILE = re.compile(r"licen[cs]e|copying", re.IGNORECASE)
_LICENSE_LINE = re.compile(r"licen[cs]|copyright|terms of use|\(c\)|\bcc[- ]by", re.IGNORECASE)


def _meaningful_lines(text: str) -> list[str]:
    lines = [ln.strip(" #=-*\t") for ln in text.splitlines()]
    return [ln for ln in lines if ln and not ln.startswith(("<", "!["))]


def license_note(folder: Path, fallback: str = "") -> str:
    """A short license note for a dataset folder (or file), never its description.

    The first license file (name containing LICENSE/LICENCE/COPYING) in `folder` or its parent gives
    "<file name>: <first lines>"; else the lines of a SOURCE_*/README* file in `folder` itself that mention a
    license or copyright give "<file name>: <those lines>"; else `fallback`. At most ~400 characters of file text.
    """
    folder = Path(folder)
    if folder.is_file():
        folder = folder.parent
    dirs = (folder, folder.parent)
    for d in dirs:
        files = sorted(p for p in d.iterdir() if p.is_file() and _LICENSE_FILE.search(p.name)) if d.is_dir() else []
        if files:
            summary = " ".join(_meaningful_lines(files[0].read_text(errors="replace"))[:4])[:400]
            return f"{files[0].name}: {summary}" + (f" | {fallback}" if fallback else "")
    for pattern in ("SOURCE_*", "README*"):  # the folder's own notes only: a parent README describes others
        for f in sorted(p for p in folder.glob(pattern) if p.is_file()):
            lines = [ln for ln in _meaningful_lines(f.read_text(errors="replace")) if _LICENSE_LINE.search(ln)]
            if lines:
                return f"{f.name}: {' '.join(lines[:4])[:400]}" + (f" | {fallback}" if fallback else "")
    return fallback


def parse_options(cls, src) -> object:
    """Build the reader's typed options dataclass `cls` from `src.options` (unknown key -> ConfigError)."""
    from reconbench.config import from_dict

    return from_dict(cls, src.options, f"ingest source {src.name!r} ({src.kind}) options")


def up_from_cameras(cameras, min_agreement: float = 0.9) -> str | None:
    """The world axis ("x", "-x", "y", "-y", "z", "-z") that upright cameras agree is up, or None.

    Each camera's up is its -y axis (OpenCV y points down), i.e. minus the second row of R. If the
    mean up vector is long (cameras agree) and close to one signed world axis, return that axis.
    """
    ups = np.array([-c.R[1] for c in cameras])
    if len(ups) == 0:
        return None
    mean = ups.mean(axis=0)
    if np.linalg.norm(mean) < min_agreement:
        return None
    k = int(np.argmax(np.abs(mean)))
    if abs(mean[k]) / np.linalg.norm(mean) < min_agreement:
        return None
    return ("-" if mean[k] < 0 else "") + "xyz"[k]

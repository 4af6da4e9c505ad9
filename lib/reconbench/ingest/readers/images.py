"""`images` source: a plain folder of photos, unposed (no cameras.parquet; the poses stage runs SfM).

EXIF orientation is applied, large images are downscaled to `max_image_size` on the long side,
and the EXIF focal length (35 mm equivalent where present) is kept in scene.json `extra` as a
prior for SfM.

A user calibration (option `calibration: FILE`, an OpenCV calibration YAML or a COLMAP
cameras.txt, or options `K` + `dist`) is scaled to the ingested image size and stored as
scene.json extra["calibration"]; the poses stage holds it fixed, as it does ground-truth K.
Options `K: [fx, fy, cx, cy]` (or the 3x3 matrix) and `dist: [k1, k2, p1, p2, k3]` are in OpenCV
pixels (top-left pixel centre at 0, 0) at `calibration_size: [w, h]` (default: the photos' size).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from PIL import Image
from tqdm import tqdm

from reconbench.ingest.common import (IngestError, fit_scale, image_rel, license_note, list_images, load_rgb, log,
                                      new_scene_dir, parse_options, resize_to, save_png)
from reconbench.scene import SceneInfo, write_scene_info

MIN_IMAGES = 3
_EXIF_IFD = 0x8769
_FOCAL_LENGTH = 0x920A
_FOCAL_35MM = 0xA405


@dataclass
class ImagesOptions:
    skip_bad: bool = False      # skip unreadable images (each logged with its reason) instead of failing
    provenance: str = ""        # free text for scene.json (where the photos come from)
    calibration: str = ""       # OpenCV calibration YAML or COLMAP cameras.txt (relative to the repo root)
    K: list[float] = field(default_factory=list)         # [fx, fy, cx, cy] or the 3x3 matrix, row-major
    dist: list[float] = field(default_factory=list)      # OpenCV k1 k2 p1 p2 [k3 [k4 k5 k6]]
    calibration_size: list[int] = field(default_factory=list)  # [width, height] the calibration is for

    def __post_init__(self) -> None:
        if self.calibration and self.K:
            raise ValueError("give either `calibration` (a file) or `K` (+ `dist`), not both")
        if self.K and len(self.K) not in (4, 9):
            raise ValueError(f"K must be [fx, fy, cx, cy] or 9 numbers (3x3, row-major), got {len(self.K)} numbers")
        if self.dist and (not self.K or len(self.dist) not in (4, 5, 8)):
            raise ValueError("dist needs K and 4, 5 or 8 OpenCV coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]])")
        if self.calibration_size and len(self.calibration_size) != 2:
            raise ValueError("calibration_size must be [width, height]")


@dataclass(frozen=True)
class Calibration:
    """Pinhole intrinsics + OpenCV distortion in OpenCV pixels, for images of `size` (w, h) or any (None)."""

    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = ()
    size: tuple[int, int] | None = None

    def at(self, width: int, height: int, original: tuple[int, int]) -> dict:
        """The calibration for photos of size `original` (when `size` is None) resized to (width, height),
        as scene.json stores it."""
        w0, h0 = self.size or original
        sx, sy = width / w0, height / h0
        d = tuple(float(v) for v in self.dist)
        return {"fx": self.fx * sx, "fy": self.fy * sy, "cx": (self.cx + 0.5) * sx - 0.5,
                "cy": (self.cy + 0.5) * sy - 0.5, "dist": list(d) if any(d) else [], "width": width, "height": height}


class _MatrixError(ValueError):
    """An `!!opencv-matrix` node that is not a matrix; read_opencv_yaml names the file."""


def _opencv_matrix(loader, node):
    m = loader.construct_mapping(node, deep=True)
    line = node.start_mark.line + 1
    missing = [k for k in ("rows", "cols", "data") if k not in m]
    if missing:
        raise _MatrixError(f"the opencv-matrix at line {line} has no {' / '.join(f'`{k}:`' for k in missing)} "
                           f"key; it needs rows, cols and data")
    try:
        rows, cols = int(m["rows"]), int(m["cols"])
        data = np.asarray(m["data"], dtype=float).ravel()
    except (TypeError, ValueError):
        raise _MatrixError(f"the opencv-matrix at line {line} has a non-numeric entry (rows, cols or data)") from None
    if data.size != rows * cols:
        raise _MatrixError(f"the opencv-matrix at line {line} is {rows}x{cols} but holds {data.size} numbers")
    return data.reshape(rows, cols)


class _OpenCVLoader(yaml.SafeLoader):
    pass


_OpenCVLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _opencv_matrix)
_OpenCVLoader.add_constructor("!opencv-matrix", _opencv_matrix)


def _yaml_problem(e: yaml.YAMLError) -> str:
    """A YAML error as one short phrase with its line: 'line 3, column 5: mapping values are not allowed here'."""
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    what = getattr(e, "problem", None) or str(e).splitlines()[0]
    return f"line {mark.line + 1}, column {mark.column + 1}: {what}" if mark is not None else what


def _numbers(value, path: Path, key: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise IngestError(f"{path}: `{key}` has a non-numeric entry; write numbers only") from None
    return arr


def read_opencv_yaml(path: Path) -> Calibration:
    """An OpenCV calibration file (cv::FileStorage YAML: camera_matrix, distortion_coefficients,
    image_width, image_height; also K/D and cameraMatrix/distCoeffs spellings)."""
    text = path.read_text(errors="replace")
    if text.startswith("%YAML"):  # OpenCV's "%YAML:1.0" directive is not valid YAML 1.1
        text = "\n" + text.split("\n", 1)[1]   # (a blank line keeps the line numbers)
    try:
        data = yaml.load(text, Loader=_OpenCVLoader)  # noqa: S506 - a SafeLoader subclass
    except _MatrixError as e:
        raise IngestError(f"{path}: {e}; fix the calibration file") from None
    except yaml.YAMLError as e:
        raise IngestError(f"{path}: not valid YAML ({_yaml_problem(e)}); fix the calibration file") from None
    data = data if isinstance(data, dict) else {}
    key = next((k for k in ("camera_matrix", "K", "cameraMatrix", "intrinsics") if k in data), None)
    if key is None:
        raise IngestError(f"{path}: no camera_matrix (or K / cameraMatrix) in the calibration file")
    K = _numbers(data[key], path, key)
    if K.size != 9:
        raise IngestError(f"{path}: `{key}` must be the 3x3 camera matrix, got {K.size} number(s) "
                          f"(shape {list(K.shape)})")
    K = K.reshape(3, 3)
    dkey = next((k for k in ("distortion_coefficients", "D", "distCoeffs", "dist_coeffs") if k in data), None)
    D = _numbers(data[dkey], path, dkey).ravel() if dkey else np.zeros(0)
    size = None
    if "image_width" in data and "image_height" in data:
        w, h = data["image_width"], data["image_height"]
        if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (w, h)):
            raise IngestError(f"{path}: image_width / image_height must be positive integers, got {w!r} / {h!r}")
        size = (w, h)
    return Calibration(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), tuple(D.tolist()), size)


def read_colmap_cameras_txt(path: Path) -> Calibration:
    """The one camera of a COLMAP cameras.txt (`CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`)."""
    from reconbench.ingest.readers.colmap import colmap_intrinsics

    rows = [ln.split() for ln in path.read_text(errors="replace").splitlines() if ln.strip() and not ln.startswith("#")]
    if len(rows) != 1:
        raise IngestError(f"{path}: expected exactly one camera in the COLMAP cameras.txt, found {len(rows)}; "
                          f"keep the one these photos were taken with")
    if len(rows[0]) < 5:
        raise IngestError(f"{path}: a camera line is `CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`, got {' '.join(rows[0])!r}")
    _, model, w, h, *params = rows[0]
    try:
        width, height, values = int(w), int(h), np.asarray(params, dtype=float)
    except ValueError:
        raise IngestError(f"{path}: the camera line has a non-numeric width, height or parameter") from None
    try:
        fx, fy, cx, cy, dist = colmap_intrinsics(model, values)
    except (ValueError, IndexError, KeyError) as e:
        raise IngestError(f"{path}: camera model {model} with {values.size} parameter(s): {e}") from None
    return Calibration(fx, fy, cx, cy, tuple(dist), (width, height))


def check_calibration(calib: Calibration, where: str) -> Calibration:
    """`calib` if its focal lengths are finite and positive, the principal point and distortion finite and
    the size (if any) positive; IngestError naming `where` otherwise."""
    if not all(np.isfinite(v) and v > 0 for v in (calib.fx, calib.fy)):
        raise IngestError(f"{where}: focal lengths must be finite and positive, got fx={calib.fx:g}, fy={calib.fy:g}")
    if not all(np.isfinite(v) for v in (calib.cx, calib.cy, *calib.dist)):
        raise IngestError(f"{where}: the principal point and distortion must be finite numbers, got cx={calib.cx:g}, "
                          f"cy={calib.cy:g}, dist={list(calib.dist)}")
    if calib.size is not None and not all(isinstance(v, int) and v > 0 for v in calib.size):
        raise IngestError(f"{where}: the calibration size must be two positive integers, got {list(calib.size)}")
    return calib


def user_calibration(opts: ImagesOptions, ctx) -> Calibration | None:
    """The calibration an `images` source was given (file or K/dist options), or None."""
    if opts.calibration:
        path = ctx.resolve(opts.calibration)
        if not path.is_file():
            raise IngestError(f"calibration file {path} does not exist; fix option `calibration`")
        text = path.read_text(errors="replace")
        calib = read_colmap_cameras_txt(path) if path.suffix == ".txt" and "%YAML" not in text else read_opencv_yaml(path)
        where = str(path)
    elif opts.K:
        k = [float(v) for v in opts.K]
        fx, fy, cx, cy = (k[0], k[4], k[2], k[5]) if len(k) == 9 else k
        calib = Calibration(fx, fy, cx, cy, tuple(float(v) for v in opts.dist))
        where = f"option K {list(opts.K)}"
    else:
        return None
    if opts.calibration_size:
        calib = Calibration(calib.fx, calib.fy, calib.cx, calib.cy, calib.dist, tuple(opts.calibration_size))
    return check_calibration(calib, where)


def exif_focal(path: Path) -> dict:
    """EXIF focal lengths of an image file: {"focal_mm": float?, "focal_35mm": float?} (keys only if present)."""
    out: dict = {}
    try:
        with Image.open(path) as im:
            exif = im.getexif().get_ifd(_EXIF_IFD)
    except OSError:
        return out
    for key, tag in (("focal_mm", _FOCAL_LENGTH), ("focal_35mm", _FOCAL_35MM)):
        value = exif.get(tag)
        try:
            value = float(value)
        except (TypeError, ValueError, ZeroDivisionError):
            continue
        if value > 0:
            out[key] = value
    return out


def focal_px_from_35mm(focal_35mm: float, width: int, height: int) -> float:
    """Focal length in pixels from a 35 mm-equivalent focal: the long side maps to the 36 mm film width.

    >>> focal_px_from_35mm(36.0, 1000, 750)
    1000.0
    """
    return focal_35mm / 36.0 * max(width, height)


def read_images(src, scenes_root: Path, ctx) -> list[str]:
    opts = parse_options(ImagesOptions, src)
    folder = ctx.resolve(src.path)
    if not folder.is_dir():
        raise IngestError(f"source {src.name!r}: {folder} is not a folder of images")
    files = list_images(folder)
    if len(files) < MIN_IMAGES:
        raise IngestError(f"{folder}: found {len(files)} image(s), need at least {MIN_IMAGES} for an `images` source")
    calib = user_calibration(opts, ctx)
    scene_dir = new_scene_dir(scenes_root, src.name)
    records, skipped = [], []
    for path in tqdm(files, desc=f"ingest {src.name}", unit="img", leave=False):
        try:
            img = load_rgb(path)
        except IngestError as e:
            if not opts.skip_bad:
                raise
            log.warning("source %r: skipping %s: %s", src.name, path.name, e.__cause__ or e)
            skipped.append({"file": path.name, "reason": str(e.__cause__ or e)})
            continue
        s = fit_scale(img.width, img.height, ctx.max_image_size)
        w, h = int(round(img.width * s)), int(round(img.height * s))
        i = len(records)
        save_png(scene_dir / image_rel(i), resize_to(img, w, h), ctx.png_compress_level)
        rec = {"image": image_rel(i), "file": path.name, "original_size": [img.width, img.height],
               "size": [w, h], **exif_focal(path)}
        if "focal_35mm" in rec:
            rec["focal_px_prior"] = focal_px_from_35mm(rec["focal_35mm"], w, h)
        if calib is not None:
            if calib.size is not None and (img.width, img.height) != calib.size:
                raise IngestError(f"{path}: photo is {img.width}x{img.height} but the calibration is for "
                                  f"{calib.size[0]}x{calib.size[1]}; calibrate at this size or set calibration_size")
            rec["calibration"] = calib.at(w, h, (img.width, img.height))
        records.append(rec)
    if len(records) < MIN_IMAGES:
        raise IngestError(f"{folder}: only {len(records)} readable image(s) after skipping {len(skipped)}; "
                          f"need at least {MIN_IMAGES}")
    write_scene_info(scene_dir, SceneInfo(
        name=src.name, kind="images", up="unknown",
        provenance=opts.provenance or f"photo folder {src.path}",
        license=license_note(folder), has_gt_cameras=False,
        extra={"source_path": src.path, "views": records, "skipped": skipped, "run_sfm": True,
               "scale": "arbitrary: SfM of unposed photos fixes no metric scale (units are not metres)",
               **(calibration_extra(records, opts) if calib is not None else {})}))
    return [src.name]


def calibration_extra(records: list[dict], opts: ImagesOptions) -> dict:
    """scene.json extra["calibration"]: the one calibration of every ingested photo (they share a size)."""
    calibs = [r.pop("calibration") for r in records]
    if any(c != calibs[0] for c in calibs):
        sizes = sorted({(c["width"], c["height"]) for c in calibs})
        raise IngestError(f"photos of one calibrated source must share one size; found {sizes}")
    return {"calibration": dict(calibs[0], source=opts.calibration or "options K/dist")}

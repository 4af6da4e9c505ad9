"""`detect_format`: guess the source kind of a folder or file (for `reconbench ingest PATH`)."""

from __future__ import annotations

from pathlib import Path

from reconbench.ingest.common import IMAGE_EXTENSIONS, IngestError
from reconbench.ingest.readers.colmap import is_colmap_model

CLOUD_EXTENSIONS = (".xyz", ".ply")


def detect_format(path: str | Path) -> str:
    """The ingest kind of `path`: strecha, middlebury_mvs, middlebury_stereo, colmap, rgbd, pointcloud or images.

    Checked in that order (most specific layout first); raises IngestError if nothing matches.
    """
    p = Path(path)
    if not p.exists():
        raise IngestError(f"{p}: does not exist")
    if p.is_file():
        if p.suffix.lower() in CLOUD_EXTENSIONS:
            return "pointcloud"
        raise IngestError(f"{p}: a single file can only be a point cloud ({', '.join(CLOUD_EXTENSIONS)})")
    if (p / "gt_dense_cameras").is_dir() and (p / "images").is_dir():
        return "strecha"
    if any(p.glob("*_par.txt")):
        return "middlebury_mvs"
    if (p / "im2.png").is_file() and (p / "disp2.pgm").is_file():
        return "middlebury_stereo"
    if is_colmap_model(p) or is_colmap_model(p / "sparse") or is_colmap_model(p / "sparse" / "0"):
        return "colmap"
    files = [f for f in p.iterdir() if f.is_file()]
    if any(f.name.lower().rsplit(".", 1)[0].endswith("_depth") for f in files) and \
            any(f.name.lower().rsplit(".", 1)[0].endswith("_color") for f in files):
        return "rgbd"
    from reconbench.ingest.readers.rgbd import frame_layout

    if frame_layout(p) in ("subfolders", "nyu"):
        return "rgbd"
    suffixes = {f.suffix.lower() for f in files}
    if suffixes & set(CLOUD_EXTENSIONS) and not suffixes & set(IMAGE_EXTENSIONS):
        return "pointcloud"
    if suffixes & set(IMAGE_EXTENSIONS):
        return "images"
    raise IngestError(f"{p}: no known layout (Strecha images/+gt_dense_cameras/, Middlebury *_par.txt, "
                      f"COLMAP cameras/images .bin/.txt, RGB-D *_color/*_depth pairs, .xyz/.ply clouds, images)")

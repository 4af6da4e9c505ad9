"""`detect_format`: guess the source kind of a folder or file (for `reconbench ingest PATH`)."""

from __future__ import annotations

from pathlib import Path

from reconbench.ingest.common import IMAGE_EXTENSIONS, IngestError
from reconbench.ingest.readers.colmap import is_colmap_model
from reconbench.ingest.readers.video import VIDEO_EXTENSIONS

CLOUD_EXTENSIONS = (".xyz", ".ply")


def detect_format(path: str | Path) -> str:
    """The ingest kind of `path`: strecha, middlebury_mvs, middlebury_stereo, colmap, rgbd, pointcloud, video
    or images.

    Checked in that order (most specific layout first); a single file is a point cloud or a video clip, and a
    folder holding any clip is `video` (its photos are ingested with the frames). Raises IngestError if
    nothing matches.
    """
    p = Path(path)
    if not p.exists():
        raise IngestError(f"{p}: does not exist")
    if p.is_file():
        if p.suffix.lower() in CLOUD_EXTENSIONS:
            return "pointcloud"
        if p.suffix.lower() in VIDEO_EXTENSIONS:
            return "video"
        raise IngestError(f"{p}: a single file can only be a point cloud ({', '.join(CLOUD_EXTENSIONS)}) or a video "
                          f"clip ({', '.join(VIDEO_EXTENSIONS)}); convert other clips (ffmpeg -i {p.name} clip.mp4)")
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
    if any(f.suffix.lower() in VIDEO_EXTENSIONS and not f.name.startswith(".") for f in files):
        return "video"
    if suffixes & set(IMAGE_EXTENSIONS):
        return "images"
    raise IngestError(f"{p}: no known layout (Strecha images/+gt_dense_cameras/, Middlebury *_par.txt, "
                      f"COLMAP cameras/images .bin/.txt, RGB-D *_color/*_depth pairs, .xyz/.ply clouds, video "
                      f"clips, images)")

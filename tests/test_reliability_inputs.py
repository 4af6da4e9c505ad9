"""Issue 28, inputs not checked: params types, every params file validated before the first stage,
calibration files, RGB-D depth, tiny images, symlink loops, a full disk. Each refusal is one line, rc != 0,
and params.yaml / data/ unchanged."""

from __future__ import annotations

import errno
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from reconbench import cli
from reconbench.config import ConfigError, from_dict
from reconbench.ingest import IngestContext, IngestError, SourceConfig
from reconbench.ingest.readers.images import read_images
from reconbench.ingest.readers.rgbd import read_rgbd

REPO = Path(__file__).resolve().parents[1]


def assert_one_line(rc, err, *needles):
    lines = err.strip().splitlines()
    assert rc not in (0, None) and len(lines) == 1, (rc, err)
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err


# --------------------------------------------------------------------------- params types

@dataclass
class Train:
    lr: float = 1e-3
    steps: int = 10
    flip: bool = False
    name: str = "x"
    sizes: list[int] = field(default_factory=list)
    either: int | str = 0


@pytest.mark.parametrize("key, value, needle", [
    ("lr", "fast", "t.lr: expected float (a number), got 'fast' (a string)"),
    ("lr", True, "t.lr: expected float (a number), got True (a boolean)"),
    ("lr", "1e-3", "write it with a dot"),
    ("steps", True, "t.steps: expected int, got True (a boolean)"),
    ("steps", 2.5, "t.steps: expected int, got 2.5"),
    ("flip", 1, "t.flip: expected bool, got 1 (an integer)"),
    ("name", 3, "t.name: expected str"),
    ("sizes", [1, False], "t.sizes[1]: expected int, got False"),
    ("either", 1.5, "t.either: 1.5 is none of ['int', 'str']"),
])
def test_every_field_is_type_checked(key, value, needle):
    with pytest.raises(ConfigError) as e:
        from_dict(Train, {key: value}, "t")
    assert needle in str(e.value)


def test_valid_values_still_load():
    t = from_dict(Train, {"lr": 1, "steps": 3, "flip": True, "either": "a", "sizes": [1, 2]}, "t")
    assert t.lr == 1.0 and isinstance(t.lr, float) and t.either == "a"


def _repo_copy(tmp_path: Path) -> Path:
    """params.yaml, params/, profiles/ and dvc.yaml of this checkout (no data)."""
    root = tmp_path / "repo"
    root.mkdir()
    for f in ("params.yaml", "dvc.yaml"):
        shutil.copy(REPO / f, root / f)
    for d in ("params", "profiles"):
        shutil.copytree(REPO / d, root / d)
    return root


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("file, old, new, needle", [
    # the cases: a string in a float field and a bool in an int field, in a family's own file
    ("params/mvs.yaml", "lr: 0.001", 'lr: "fast"', "expected float (a number), got 'fast'"),
    ("profiles/tiny.yaml", "{steps: 2,", "{steps: true,", "expected int, got True (a boolean)"),
    ("params.yaml", "png_compress_level: 3", "png_compress_level: 3.5", "ingest.png_compress_level: expected int"),
    ("params/volumetric.yaml", "volumetric:", "volumetric:\n  nonsense_key: 1", "unknown key(s) ['nonsense_key']"),
])
def test_run_refuses_bad_params_before_the_first_stage(tmp_path, monkeypatch, capsys, file, old, new, needle):
    root = _repo_copy(tmp_path)
    text = (root / file).read_text()
    assert old in text, (file, old)
    (root / file).write_text(text.replace(old, new, 1))
    before = _snapshot(root)
    called = []
    import reconbench.procs

    monkeypatch.setattr(reconbench.procs, "run_group", lambda *a, **k: called.append(a) or 0)
    rc = cli.main(["--root", str(root), "run", "--profile", "tiny"])
    err = capsys.readouterr().err
    assert_one_line(rc, err, needle, f"{root / file} (profile 'tiny')")   # the file that sets the key
    assert not called, "a stage ran"
    assert _snapshot(root) == before, "params changed (the profile line?)"


def test_the_repo_params_validate_in_every_profile():
    from reconbench.config import validate_params

    for profile in ("tiny", "default", "large"):
        validate_params(REPO / "params.yaml", profile)


def test_reader_options_are_checked_before_ingest(tmp_path):
    from reconbench.config import validate_params

    root = _repo_copy(tmp_path)
    p = root / "params.yaml"
    p.write_text(p.read_text().replace("options: {n_views: 24,", "options: {n_views: 24.5,", 1))
    with pytest.raises(ConfigError, match=r"ingest source 'ring' \(synthetic_ring\) options.n_views: expected int"):
        validate_params(p, "default")


# --------------------------------------------------------------------------- calibration files

def _photos(folder: Path, n: int = 3, size=(32, 24)) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(folder / f"img{i}.png")
    return folder


GOOD = """%YAML:1.0
---
image_width: 32
image_height: 24
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 30., 0., 16., 0., 30., 12., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
"""


@pytest.mark.parametrize("text, needle", [
    (GOOD.replace("   data: [ 30., 0., 16.", "   values: [ 30., 0., 16."), "has no `data:` key"),
    (GOOD.replace("rows: 3\n   cols: 3\n   dt: d\n   data: [ 30., 0., 16., 0., 30., 12., 0., 0., 1. ]",
                  "rows: 2\n   cols: 2\n   dt: d\n   data: [ 30., 0., 0., 30. ]"), "must be the 3x3 camera matrix"),
    (GOOD.replace("data: [ 30., 0., 16.", "data: [ abc, 0., 16."), "non-numeric entry"),
    (GOOD.replace("data: [ 30., 0., 16.", "data: [ .inf, 0., 16."), "focal lengths must be finite and positive"),
    (GOOD.replace("data: [ 30., 0., 16.", "data: [ -30., 0., 16."), "focal lengths must be finite and positive"),
    (GOOD.replace("rows: 3\n   cols: 3", "rows: 3\n   cols: 4"), "is 3x4 but holds 9 numbers"),
    (GOOD.replace("image_width: 32", "image_width: [32"), "not valid YAML (line"),
    (GOOD.replace("image_width: 32", "image_width: wide"), "image_width / image_height must be positive integers"),
])
def test_bad_calibration_files_are_one_line(tmp_path, text, needle):
    _photos(tmp_path / "photos")
    (tmp_path / "calib.yaml").write_text(text)
    src = SourceConfig("p", "images", "photos", options={"calibration": "calib.yaml"})
    with pytest.raises(IngestError) as e:
        read_images(src, tmp_path / "scenes", IngestContext(repo_root=tmp_path))
    msg = str(e.value)
    assert needle in msg and "calib.yaml" in msg and "\n" not in msg, msg


def test_a_good_calibration_file_still_reads(tmp_path):
    _photos(tmp_path / "photos")
    (tmp_path / "calib.yaml").write_text(GOOD)
    src = SourceConfig("p", "images", "photos", options={"calibration": "calib.yaml"})
    assert read_images(src, tmp_path / "scenes", IngestContext(repo_root=tmp_path)) == ["p"]


@pytest.mark.parametrize("options, needle", [
    ({"K": ["abc", 30.0, 16.0, 12.0]}, "options.K[0]: expected float (a number), got 'abc'"),
    ({"K": [float("inf"), 30.0, 16.0, 12.0]}, "focal lengths must be finite and positive"),
    ({"K": [30.0, 30.0, float("nan"), 12.0]}, "must be finite numbers"),
])
def test_bad_calibration_options_are_refused(tmp_path, options, needle):
    _photos(tmp_path / "photos")
    src = SourceConfig("p", "images", "photos", options=options)
    with pytest.raises((IngestError, ConfigError), match=__import__("re").escape(needle)):
        read_images(src, tmp_path / "scenes", IngestContext(repo_root=tmp_path))


def test_colmap_cameras_txt_with_a_non_numeric_parameter(tmp_path):
    _photos(tmp_path / "photos")
    (tmp_path / "cameras.txt").write_text("1 PINHOLE 32 24 30 30 sixteen 12\n")
    src = SourceConfig("p", "images", "photos", options={"calibration": "cameras.txt"})
    with pytest.raises(IngestError, match="non-numeric"):
        read_images(src, tmp_path / "scenes", IngestContext(repo_root=tmp_path))


def test_the_ingest_stage_refuses_a_bad_calibration_in_one_line_and_keeps_data(tmp_path):
    """Through the ingest stage (as `dvc repro` runs it): one line, exit 2, data/scenes as it was."""
    root = tmp_path / "r"
    root.mkdir()
    _photos(root / "photos")
    (root / "calib.yaml").write_text(GOOD.replace("data: [ 30., 0., 16.", "data: [ .inf, 0., 16."))
    (root / "params.yaml").write_text(
        "profile: default\nseed: 0\nfamilies: []\ningest:\n  sources:\n"
        "    - {name: p, kind: images, path: photos, options: {calibration: calib.yaml}}\n"
        "profiles: {default: {}}\n")
    (root / "data" / "scenes" / "old").mkdir(parents=True)
    (root / "data" / "scenes" / "old" / "scene.json").write_text("{}")
    env = {**__import__("os").environ, "RECONBENCH_TRACKING": "0", "PYTHONPATH": str(REPO / "lib")}
    proc = subprocess.run([sys.executable, str(REPO / "stages" / "ingest.py")], cwd=root, capture_output=True,
                          text=True, timeout=300, env=env)
    errors = [ln for ln in proc.stderr.splitlines() if "error" in ln]
    assert proc.returncode == 2 and len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "calib.yaml: focal lengths must be finite and positive" in errors[0]
    assert sorted(p.name for p in (root / "data").rglob("*")) == ["old", "scene.json", "scenes"]


# --------------------------------------------------------------------------- RGB-D depth and image sizes

def _rgbd(folder: Path, depth: np.ndarray, ext: str = ".png", color_size=None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    h, w = depth.shape
    cw, ch = color_size or (w, h)
    Image.fromarray(np.full((ch, cw, 3), 128, np.uint8)).save(folder / f"f_color.png")
    if ext == ".npy":
        np.save(folder / "f_depth.npy", depth)
    else:
        Image.fromarray(depth).save(folder / f"f_depth{ext}")
    return folder


def _read(tmp_path: Path, folder: Path, **options):
    return read_rgbd(SourceConfig("r", "rgbd", str(folder), options=options), tmp_path / "scenes",
                     IngestContext(repo_root=tmp_path))


def test_rgbd_8bit_depth_is_refused(tmp_path):
    """The issue's case: 8-bit depth PNGs were accepted as 16-bit millimetres (median 0.127 m)."""
    d = np.full((24, 32), 127, np.uint8)
    folder = _rgbd(tmp_path / "cap", d)
    with pytest.raises(IngestError, match="f_depth.png: 8-bit depth"):
        _read(tmp_path, folder)
    with pytest.raises(IngestError, match="8-bit depth"):   # even with the format forced
        _read(tmp_path, folder, depth_format="mm")


@pytest.mark.parametrize("depth, needle", [
    (np.zeros((24, 32), np.uint16), "only 0% of pixels have a valid depth"),             # all-zero
    (np.full((24, 32), 1500.0, np.float32), "median depth 1.5e+03 m is outside"),       # float millimetres
])
def test_rgbd_depth_in_implausible_units_is_refused(tmp_path, depth, needle):
    folder = _rgbd(tmp_path / "cap", depth, ".npy" if depth.dtype == np.float32 else ".png")
    with pytest.raises(IngestError) as e:
        _read(tmp_path, folder)
    assert needle in str(e.value) and "f_depth" in str(e.value) and "\n" not in str(e.value)


def test_rgbd_all_zero_depth_is_refused_even_with_a_format(tmp_path):
    folder = _rgbd(tmp_path / "cap", np.zeros((24, 32), np.uint16))
    with pytest.raises(IngestError, match="valid depth"):
        _read(tmp_path, folder, depth_format="mm")


def test_rgbd_good_16bit_and_float_depth_read(tmp_path):
    _rgbd(tmp_path / "a", np.full((24, 32), 1500, np.uint16))
    assert _read(tmp_path, tmp_path / "a") == ["r_f"]
    _rgbd(tmp_path / "b", np.full((24, 32), 1.5, np.float32), ".npy")
    assert read_rgbd(SourceConfig("q", "rgbd", str(tmp_path / "b")), tmp_path / "s2",
                     IngestContext(repo_root=tmp_path)) == ["q_f"]


def test_rgbd_colour_and_depth_sizes_must_match(tmp_path):
    folder = _rgbd(tmp_path / "cap", np.full((24, 32), 1500, np.uint16), color_size=(64, 48))
    with pytest.raises(IngestError, match="depth is 32x24, colour f_color.png is 64x48"):
        _read(tmp_path, folder)


def test_1x1_images_are_refused(tmp_path, capsys):
    from test_cli import make_repo

    root = make_repo(tmp_path)
    photos = _photos(tmp_path / "tiny_photos", size=(1, 1))
    before = (root / "params.yaml").read_bytes()
    rc = cli.main(["--root", str(root), "ingest", str(photos), "--no-run"])
    assert_one_line(rc, capsys.readouterr().err, "img0.png: image is 1x1 pixels, smaller than 16")
    assert (root / "params.yaml").read_bytes() == before
    src = SourceConfig("p", "images", str(photos), options={"skip_bad": True})
    with pytest.raises(IngestError, match="only 0 readable image"):
        read_images(src, tmp_path / "scenes", IngestContext(repo_root=tmp_path))


def test_a_symlink_loop_is_one_line(tmp_path, capsys):
    from test_cli import make_repo

    root = make_repo(tmp_path)
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    before = (root / "params.yaml").read_bytes()
    rc = cli.main(["--root", str(root), "ingest", str(tmp_path / "a"), "--no-run"])
    assert_one_line(rc, capsys.readouterr().err, "symlink loop")
    assert (root / "params.yaml").read_bytes() == before


# --------------------------------------------------------------------------- a full disk

def test_a_full_disk_in_a_stage_is_one_line_naming_the_path(tmp_path):
    """The issue's case: a full disk gave a raw OSError traceback."""
    root = tmp_path / "r"
    root.mkdir()
    (root / "params.yaml").write_text("profile: default\nseed: 0\nprofiles: {default: {}}\n")
    out = root / "data" / "thing.json"
    code = (
        "import errno, sys\n"
        "from reconbench.atomic import atomic_path\n"
        "from reconbench.pipeline import stage\n"
        "with stage('demo', root=sys.argv[1]) as s:\n"
        "    with atomic_path(sys.argv[2]) as tmp:\n"
        "        raise OSError(errno.ENOSPC, 'No space left on device')\n")
    proc = subprocess.run([sys.executable, "-c", code, str(root), str(out)], capture_output=True, text=True,
                          timeout=120, env={**__import__("os").environ, "RECONBENCH_TRACKING": "0",
                                            "PYTHONPATH": str(REPO / "lib")})
    err = [ln for ln in proc.stderr.splitlines() if "error" in ln.lower() or "Traceback" in ln]
    assert proc.returncode == 2 and len(err) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"{out}: no space left on the device" in err[0] and "free space" in err[0]
    assert not out.exists() and list(out.parent.iterdir()) == []


def test_a_full_disk_in_a_command_is_one_line(tmp_path, monkeypatch, capsys):
    from test_cli import make_repo

    root = make_repo(tmp_path)

    def full(args):
        raise OSError(errno.ENOSPC, "No space left on device", str(root / "params.yaml"))

    monkeypatch.setattr(cli, "cmd_stages", full)
    rc = cli.main(["--root", str(root), "stages"])
    assert_one_line(rc, capsys.readouterr().err, f"{root / 'params.yaml'}: no space left on the device")

"""Poses benchmark: plain default pycolmap vs the poses stage on Strecha fountain-P11 and Herz-Jesus-P8.

Both get the same canonical scenes (images downscaled to 1600 px, Strecha camera convention of
../shared/data/README.md) and are scored with the same metrics (reconbench.poses.score).

    .venv/bin/python benchmarks/bench_poses.py                       # fountain-P11, Herz-Jesus-P8
    .venv/bin/python benchmarks/bench_poses.py --extra               # + templeSparseRing (and darkened), synthetic ring
    .venv/bin/python benchmarks/bench_poses.py --set intrinsics_prior=none --skip-plain

Prints per scene: registered, AUC@5/10/20, camera-centre error median / max in mm, seconds per
image, the stage's overhead (wall time of run_poses minus the pycolmap calls inside it), its
uncalibrated run (ground-truth K not seen), the split of each run's time into extraction, matching and
mapping (+ the final BA of a self-calibrated model), and the stage's time as a ratio of bare pycolmap's in
the same run: `calibrated` = the stage's own SfM, `uncalibrated` = its second run, `stage` = the
whole run_poses wall time (both runs). Timings are wall-clock on a shared machine: compare runs
made back to back (`--scenes fountain-P11` runs one scene).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import pycolmap
import yaml

from reconbench.config import REPO_ROOT, deep_merge, from_dict, load_raw, resolve
from reconbench.poses import PosesConfig, run_poses
from reconbench.poses.fixtures import darken_scene, middlebury_scene, strecha_scene
from reconbench.poses.score import score_cameras
from reconbench.poses.sfm import glog_level, to_camera
from reconbench.scene import Scene

DATA = REPO_ROOT.parent / "shared" / "data"


def prepare(cache: Path, extra: bool, max_size: int) -> list[Path]:
    """Canonical scenes under `cache` (written once, reused by later runs)."""
    jobs = [("fountain-P11", lambda d: strecha_scene(DATA / "strecha_fountain-P11", d, max_size)),
            ("Herz-Jesus-P8", lambda d: strecha_scene(DATA / "strecha_Herz-Jesus-P8", d, max_size))]
    if extra:
        jobs += [("templeSparseRing", lambda d: middlebury_scene(DATA / "middlebury_mvs" / "templeSparseRing", d)),
                 ("templeSparseRing_dark",  # issue 29: darker, lower contrast, noisier (fixtures.darken_scene)
                  lambda d: darken_scene(middlebury_scene(DATA / "middlebury_mvs" / "templeSparseRing", d), seed=0)),
                 ("synthetic_ring", lambda d: synthetic_ring(d))]
    out = []
    for name, make in jobs:
        d = cache / f"{max_size}px" / name
        if not (d / "scene.json").exists():
            print(f"preparing {d}", flush=True)
            make(d)
        out.append(d)
    return out


def synthetic_ring(dst: Path) -> Path:
    """The project's synthetic ring scene (24 views, 640x480) as written by its ingest reader."""
    from types import SimpleNamespace

    from reconbench.ingest.common import IngestContext
    from reconbench.synthetic.ring_scene import ingest

    ingest(SimpleNamespace(name=dst.name, options={}, kind="synthetic_ring"), dst.parent, IngestContext(seed=0))
    return dst


def plain_pycolmap(scene: Scene, num_threads: int = -1) -> tuple[dict, float]:
    """Default pycolmap (extract_features, match_exhaustive, incremental_mapping), scored like the stage;
    only the thread count is set (the same as the stage's, for a fair time ratio)."""
    names = [p.name for p in scene.image_paths()]
    with tempfile.TemporaryDirectory() as work, glog_level(1):
        work = Path(work)
        t0 = time.perf_counter()
        ex, ma, mp = pycolmap.FeatureExtractionOptions(), pycolmap.FeatureMatchingOptions(), \
            pycolmap.IncrementalPipelineOptions()
        ex.num_threads = ma.num_threads = mp.num_threads = num_threads
        pycolmap.extract_features(work / "db.db", scene.root / "images", extraction_options=ex,
                                  device=pycolmap.Device.cpu)
        t1 = time.perf_counter()
        pycolmap.match_exhaustive(work / "db.db", matching_options=ma, device=pycolmap.Device.cpu)
        t2 = time.perf_counter()
        models = pycolmap.incremental_mapping(work / "db.db", scene.root / "images", work, mp)
        seconds = time.perf_counter() - t0
        split = {"extract": t1 - t0, "match": t2 - t1, "map": t0 + seconds - t2}
    est = [None] * len(names)
    if models:
        best = max(models.values(), key=lambda r: r.num_reg_images())
        for im in best.images.values():
            if im.has_pose:
                k = names.index(im.name)
                est[k] = to_camera(k, im.name, im.camera, im.cam_from_world())
    m, _ = score_cameras(scene.cameras(), est)
    m["num_registered"], m["num_images"] = sum(e is not None for e in est), len(names)
    m["sec_per_image"] = seconds / len(names)
    m["seconds"] = dict(split, total=seconds)
    return m, seconds


def split_line(label: str, sec: dict | None) -> str:
    """`label: extraction a s, matching b s, mapping c s (+ final BA d s)` from a seconds dict."""
    if not sec:
        return f"    {label}: split n/a"
    ba = f", final BA {sec['final_ba']:.1f} s" if sec.get("final_ba") else ""
    return (f"    {label}: extraction {sec.get('extract', 0):.1f} s, matching {sec.get('match', 0):.1f} s, "
            f"mapping {sec.get('map', 0):.1f} s{ba}, total {sec.get('total', 0):.1f} s")


def row(label: str, m: dict, overhead: float | None = None) -> str:
    def mm(v):
        return "  n/a" if v is None or v != v else f"{v * 1000:5.1f}"

    reg = f"{m.get('num_registered', 0)}/{m.get('num_images', 0)}"
    auc = "/".join("n/a" if m.get(k) is None else f"{m[k]:.3f}" for k in ("auc@5", "auc@10", "auc@20"))
    oh = "" if overhead is None else f"  overhead {overhead:5.2f} s"
    return (f"  {label:<22} registered {reg:>5}  AUC@5/10/20 {auc}  centre err median {mm(m.get('center_err_median_m'))}"
            f" mm, max {mm(m.get('center_err_max_m'))} mm  {m.get('sec_per_image', float('nan')):5.2f} s/img{oh}")


def parse_set(items: list[str]) -> dict:
    """--set a=b c.d=e -> nested dict with YAML-parsed values."""
    out: dict = {}
    for it in items:
        key, _, value = it.partition("=")
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = yaml.safe_load(value)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "reconbench_bench_poses")
    ap.add_argument("--max-size", type=int, default=1600)
    ap.add_argument("--extra", action="store_true", help="also templeSparseRing, its darkened copy and the synthetic ring")
    ap.add_argument("--skip-plain", action="store_true")
    ap.add_argument("--profile", default="default", help="params.yaml profile whose `poses` section is ours")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides, e.g. intrinsics_prior=none sift.max_num_features=4096")
    ap.add_argument("--json", type=Path, help="also write the results as JSON to this file")
    ap.add_argument("--scenes", nargs="*", default=None, help="only these scenes (e.g. fountain-P11)")
    ap.add_argument("--threads", type=int, default=None, help="num_threads for both (default: the config's)")
    args = ap.parse_args()

    raw = resolve(load_raw(REPO_ROOT / "params.yaml"), args.profile)["poses"]
    cfg = from_dict(PosesConfig, deep_merge(raw, parse_set(args.set)), "poses")
    print(f"pycolmap {pycolmap.__version__}; ours: {json.dumps(parse_set(args.set) or args.profile)}", flush=True)
    results = {}
    if args.threads is not None:
        cfg.num_threads = args.threads
    for scene_dir in prepare(args.cache, args.extra, args.max_size):
        if args.scenes and scene_dir.name not in args.scenes:
            continue
        scene = Scene.open(scene_dir)
        print(f"{scene.name}: {len(scene.image_paths())} images", flush=True)
        res = {}
        if not args.skip_plain:
            res["plain"], plain_s = plain_pycolmap(scene, cfg.num_threads)
            print(row("plain pycolmap", res["plain"]), flush=True)
            print(split_line("bare split", res["plain"]["seconds"]), flush=True)
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            m = run_poses(cfg, scene_dir.parent, out, only=[scene.name])["scenes"][scene.name]
            wall = time.perf_counter() - t0
        res["ours"] = dict(m, wall_s=wall)
        print(row("poses stage", m, wall - m.get("sfm_s", 0.0)), flush=True)
        print(split_line("stage split (calibrated run)", m.get("seconds")), flush=True)
        if m.get("reason"):
            print(f"    reason: {m['reason']}", flush=True)
        u = m.get("uncalibrated")
        if u and u is not m:
            print(row("  uncalibrated run", dict(u, num_registered=round(u["registered_ratio"] * m["num_images"]),
                                                  num_images=m["num_images"])), flush=True)
            print(split_line("uncalibrated run split", u.get("seconds")), flush=True)
        if not args.skip_plain:
            n = m["num_images"]
            ratios = {"calibrated": m["sfm_s"] / plain_s, "stage": wall / plain_s}
            if u and u.get("sec_per_image"):
                ratios["uncalibrated"] = u["sec_per_image"] * n / plain_s
            res["time_ratio"] = ratios
            print("  time / bare pycolmap's: " + ", ".join(f"{k} {v:.2f}x" for k, v in ratios.items())
                  + f"  (bare {plain_s:.1f} s)", flush=True)
        results[scene.name] = res
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=str))


if __name__ == "__main__":
    main()

"""Time per image of a capture through ingest -> poses (SfM) -> reconstruct, on this machine.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_reconstruct.py [--images DIR] [--n 10] [--size 800]

Takes the first `n` photos of DIR (default: fountain-P11's images, no camera files), resized to `size` px on the
long side, as a user's unposed capture: the `images` reader ingests them, pycolmap SfM poses them (the poses
stage's code), and `reconstruct_source` writes depth (plane sweep), the fused cloud and the mesh with the default
`reconstruct` params (one thread). Prints seconds per image of each step and writes
benchmarks/results/reconstruct.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "lib"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", default=str(REPO / "../shared/data/strecha_fountain-P11/images"))
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--size", type=int, default=800)
    ap.add_argument("--models", default=str(REPO / "data/models/mvs"),
                    help="trained MVS runs (train@mvs of the default profile); absent: plane sweep only")
    ap.add_argument("--out", default=str(REPO / "benchmarks/results/reconstruct.json"))
    args = ap.parse_args()

    import torch
    from PIL import Image

    from reconbench.config import from_dict, load_raw, resolve
    from reconbench.families.runner import family_config
    from reconbench.ingest import IngestConfig, SourceConfig
    from reconbench.ingest.run import run_ingest
    from reconbench.poses import PosesConfig, run_poses
    from reconbench.reconstruct import ReconstructConfig
    from reconbench.reconstruct.run import reconstruct_source

    torch.set_num_threads(1)
    params = resolve(load_raw(REPO / "params.yaml"), "default")
    src = sorted(p for p in Path(args.images).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))[: args.n]
    if len(src) < args.n:
        raise SystemExit(f"{args.images}: {len(src)} images, need {args.n}")
    with tempfile.TemporaryDirectory(prefix="bench-reconstruct-") as tmp:
        tmp = Path(tmp)
        (tmp / "photos").mkdir()
        for p in src:
            im = Image.open(p).convert("RGB")
            s = args.size / max(im.size)
            im.resize((round(im.width * s), round(im.height * s)), Image.Resampling.LANCZOS).save(
                tmp / "photos" / f"{p.stem}.jpg", quality=95)
        data = tmp / "data"
        t0 = time.perf_counter()
        run_ingest(IngestConfig(sources=[SourceConfig(name="capture", kind="images", path=str(tmp / "photos"))]),
                   data / "scenes", 0)
        t_ingest = time.perf_counter() - t0
        pc = from_dict(PosesConfig, {**params.get("poses", {}), "num_threads": 1, "uncalibrated": False}, "poses")
        t0 = time.perf_counter()
        poses = run_poses(pc, data / "scenes", data / "poses")["scenes"]["capture"]
        t_poses = time.perf_counter() - t0
        cfg = from_dict(ReconstructConfig, params.get("reconstruct", {}), "reconstruct")
        t0 = time.perf_counter()
        m = reconstruct_source("capture", cfg, family_config("mvs", params), data / "scenes", data / "poses",
                               Path(args.models), data / "reconstructions" / "capture")
        t_rec = time.perf_counter() - t0
    s = m["scenes"]["capture"]
    depth = next((f for f in s["files"] if f["path"] == "depth/plane_sweep/"), {})
    res = {"images": args.n, "long_side_px": args.size, "threads": 1, "registered": poses.get("num_registered"),
           "ingest_s_per_image": t_ingest / args.n, "sfm_s_per_image": t_poses / args.n,
           "reconstruct_s_per_image": t_rec / args.n,
           "plane_sweep_s_per_depth_map": depth.get("seconds_per_image"), "depth_size": s.get("depth_size"),
           "fused_points": s.get("fused_points"), "mesh_quality": s.get("mesh_quality"),
           "missing": s.get("missing"), "params": dict(params.get("reconstruct", {}))}
    learned = [f for f in s["files"] if f["path"].startswith("depth/") and f["path"] not in
               ("depth/plane_sweep/", "depth/cameras.json")]
    res["learned_s_per_depth_map"] = {f["path"][6:-1]: f.get("seconds_per_image") for f in learned}
    print(f"{args.n} photos at {args.size} px, 1 thread: ingest {res['ingest_s_per_image']:.2f} s/image, "
          f"SfM {res['sfm_s_per_image']:.2f} s/image ({res['registered']} registered), reconstruct "
          f"{res['reconstruct_s_per_image']:.2f} s/image (plane sweep {res['plane_sweep_s_per_depth_map'] or 0:.2f} "
          f"s per depth map at {res['depth_size']}); fused points {res['fused_points']}; "
          f"median SfM point to mesh {((res['mesh_quality'] or {}).get('median_over_extent') or 0):.3%} of the extent")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()

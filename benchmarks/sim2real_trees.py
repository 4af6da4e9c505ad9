"""Sim-to-real for trees, measured in-process on a reduced but honest setting; prints figures, asserts nothing.

Runs the pipeline's own functions (trees.ingest -> dataset.build -> train_run -> evaluate's real-tree
scoring) on fewer trees than the default profile, at the default grid (32^3), model and equal budget
(`--steps` of batch 8 for both runs), and scores each run on the 6 AdTree scans at its threshold
calibrated on the synthetic validation split, beside the copy baselines:

    m3d_s_wbce:      M3D-S + WBCE on today's inputs (carved from the rendered depth image, target = bark)
    m3d_s_scan_wbce: the same model and budget on the scan-like inputs (data.scan; target = full scan)

    PYTHONPATH=lib .venv/bin/python benchmarks/sim2real_trees.py [--trees 40] [--steps 100] [--out DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from reconbench import config
from reconbench.families import StageContext
from reconbench.families.base import load_model
from reconbench.families.volumetric import dataset as D
from reconbench.families.volumetric import evaluate as E
from reconbench.families.volumetric.config import VolumetricConfig
from reconbench.families.volumetric.data import load_split
from reconbench.families.volumetric.predict import predict
from reconbench.families.volumetric.train import train_run
from reconbench.metrics import voxels as V
from reconbench.synthetic import trees as T

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "tree_pointclouds_real"
RUNS = ("m3d_s_wbce", "m3d_s_scan_wbce")


def real_scenes(root: Path) -> list[Path]:
    """The AdTree scans as pointcloud scenes (geometry/points.ply), the layout evaluate's scan_scenes reads."""
    import open3d as o3d

    out = []
    for f in sorted(REAL.glob("*.xyz")):
        d = root / f"trees_real_{f.stem}"
        (d / "geometry").mkdir(parents=True, exist_ok=True)
        if not (d / "geometry" / "points.ply").is_file():
            pts = np.loadtxt(f)[:, :3]
            o3d.io.write_point_cloud(str(d / "geometry" / "points.ply"),
                                     o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)))
        out.append(d)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trees", type=int, default=40)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    params = config.resolve(config.load_raw(REPO / "params.yaml"), "default")["volumetric"]
    params["trees"] = {**params["trees"], "n_trees": args.trees}
    params["models"] = {n: {**params["models"][n], "train": {**params["models"][n]["train"], "steps": args.steps}}
                        for n in RUNS}
    params["eval"]["real_trees"]["runs"] = list(RUNS)
    cfg = config.from_dict(VolumetricConfig, params, "volumetric")
    root = Path(args.out or tempfile.mkdtemp(prefix="sim2real_"))
    scenes = root / "data" / "scenes"
    scenes.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    if not any(scenes.glob("trees_0*")):
        src = SimpleNamespace(name="trees", options={"trees": dataclasses.asdict(cfg.trees),
                                                     "render": dataclasses.asdict(cfg.render)})
        T.ingest(src, scenes, SimpleNamespace(seed=args.seed, max_image_size=1600))
    ctx = StageContext(root=root, family="volumetric", seed=args.seed)
    if not (ctx.dataset / "meta.json").is_file():
        D.build(cfg, ctx)
    t_data = time.time() - t0
    train, val = load_split(ctx.dataset, "train"), load_split(ctx.dataset, "val")
    split, rows = E.real_tree_samples(cfg, real_scenes(root / "real"))
    ts, sweep = list(cfg.eval.thresholds), E.sweep_grid(cfg)
    out = {"trees": args.trees, "steps": args.steps, "batch_size": 8, "n_train": len(train), "n_val": len(val),
           "dataset_seconds": round(t_data, 1), "real_samples": len(split), "runs": {},
           "baselines": {n: round(E.score_binary(p, split, ts, sweep)[0]["f1@calibrated"], 4)
                         for n, p in E.baselines(split).items()}}
    print("real-scan baselines (F1)", out["baselines"], flush=True)
    for name in RUNS:
        run = cfg.models[name]
        t1 = time.time()
        torch.manual_seed(args.seed)
        train_run(name, run, train, val, root / "models" / name, progress=False)
        model = load_model(root / "models" / name, run)
        v = val.for_input(run.input)
        t_cal, _ = V.calibrate_threshold(predict(model, v, batch_size=16, run=run), v.target > 0, sweep)
        m, _, _ = E.score_voxels(predict(model, split, batch_size=16, run=run), split, ts, sweep, t_cal)
        out["runs"][name] = {"input": run.input, "threshold_calibrated": round(t_cal, 3),
                             "train_seconds": round(time.time() - t1, 1),
                             **{k: round(m[k], 4) for k in ("f1@calibrated", "f1@0.3", "f1@0.4", "f1@0.5", "f1@0.55",
                                                            "f1_unknown@calibrated", "precision@calibrated",
                                                            "recall@calibrated")}}
        print(name, json.dumps(out["runs"][name]), flush=True)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

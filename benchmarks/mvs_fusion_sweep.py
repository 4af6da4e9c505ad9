"""Fusion thresholds against the fused cloud's error, from the depth maps evaluate@mvs saved (no inference).

For each run named, the test split's saved predictions (`data/eval/mvs/predictions/<run>/test.npz`)
are fused with every combination of `--confidence` x `--consistent` x `--rel-depth` x `--reproj` (each
defaults to the params' value but the first two; the other fusion settings as params give them) and scored as evaluate@mvs scores them (the default profile's cut, spacing and
thinning). Prints acc / comp / overall in mm per setting. It answers whether a run loses to the plane
sweep because of its filtering (a setting would rescue it) or because of its depth maps (none does).

    PYTHONPATH=lib .venv/bin/python benchmarks/mvs_fusion_sweep.py --runs plane_sweep,rmvsnet,rmvsnet_paper
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from pathlib import Path

import numpy as np

from reconbench import config
from reconbench.families.mvs.config import MVSConfig
from reconbench.families.mvs.evaluate import fuse_scene, load_samples, scene_views, score_cloud, visible_mesh_points


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", default="plane_sweep,rmvsnet,rmvsnet_paper")
    ap.add_argument("--confidence", default="0,0.1,0.3,0.5", help="fusion.min_confidence values")
    ap.add_argument("--consistent", default="1,2,3", help="fusion.min_consistent values")
    ap.add_argument("--rel-depth", default=None, help="fusion.rel_depth values (default: the params' value)")
    ap.add_argument("--reproj", default=None, help="fusion.reproj_px values (default: the params' value)")
    ap.add_argument("--root", default=str(config.REPO_ROOT))
    ap.add_argument("--profile", default=None, help="params profile (default: the active one)")
    a = ap.parse_args(argv)
    root = Path(a.root)
    cfg = config.from_dict(MVSConfig, config.resolve(config.load_raw(root / "params.yaml"), a.profile)["mvs"], "mvs")
    ec = cfg.eval
    test = load_samples(root / "data" / "datasets" / "mvs", "test")
    gt = {sc: visible_mesh_points(root / "data" / "scenes" / sc / "geometry" / "mesh.ply", scene_views(test, sc),
                                  ec.gt_points, ec.gt_visibility_tol, seed=0) for sc in test.scenes()}
    print(f"cut {ec.outlier_cut * 1000:g} mm, spacing {ec.spacing * 1000:g} mm, thinning {ec.thinning}; "
          f"other fusion settings: {dataclasses.asdict(cfg.fusion)}")
    for run in a.runs.split(","):
        saved = root / "data" / "eval" / "mvs" / "predictions" / run / "test.npz"
        if not saved.is_file():
            raise SystemExit(f"{saved}: no saved predictions; run `dvc repro evaluate@mvs` first")
        p = np.load(saved)
        rels = [float(x) for x in a.rel_depth.split(",")] if a.rel_depth else [cfg.fusion.rel_depth]
        reps = [float(x) for x in a.reproj.split(",")] if a.reproj else [cfg.fusion.reproj_px]
        for c, k, rd, rp in itertools.product([float(x) for x in a.confidence.split(",")],
                                              [int(x) for x in a.consistent.split(",")], rels, reps):
            fc = dataclasses.replace(cfg.fusion, min_confidence=c, min_consistent=k, rel_depth=rd, reproj_px=rp)
            scores = []
            for sc in test.scenes():
                views = scene_views(test, sc)
                idx = views["index"]
                cloud = fuse_scene(views, p["depth"][idx], p["confidence"][idx], fc)
                s = score_cloud(cloud.points, gt[sc], ec.spacing, ec.outlier_cut, ec.fscore_tau, ec.thinning, ())
                scores.append((s["acc"], s["comp"], s["overall"]))
            acc, comp, overall = 1000 * np.mean(scores, axis=0)
            print(f"{run:14s} min_confidence {c:.2f} min_consistent {k} rel_depth {rd:g} reproj_px {rp:g}: "
                  f"acc {acc:.2f} comp {comp:.2f} overall {overall:.2f} mm", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

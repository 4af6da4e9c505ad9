"""Flip averaging on and off for the pipeline's trained mono_depth depth runs: median-scaled AbsRel.

Loads the runs that train@mono_depth wrote (data/models/mono_depth/<run>) and the splits of
dataset@mono_depth, predicts every frame with `predict(flip_average=False)` and `=True` and prints one
JSON line: per run, per split (room `test` frames, `tabletop` views) and per real frame, [off, on],
beside the constant baseline and the layout prior (which flipping does not change: the prior is
mirror-symmetric). Per replicate group (the same model at several training seeds) the mean too.
Prints figures, asserts nothing; needs `dvc repro train@mono_depth` first.

    .venv/bin/python benchmarks/mono_flip_average.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    from reconbench.config import section
    from reconbench.families.base import load_model
    from reconbench.families.mono_depth.config import MonoDepthConfig
    from reconbench.families.mono_depth.data import load_split
    from reconbench.families.mono_depth.evaluate import frame_metrics, layout_prior, mean_metrics
    from reconbench.families.mono_depth.predict import predict

    torch.set_num_threads(1)
    cfg = section(MonoDepthConfig, "mono_depth", ROOT / "params.yaml")
    dataset, models = ROOT / "data" / "datasets" / "mono_depth", ROOT / "data" / "models" / "mono_depth"
    runs = [n for n, r in cfg.models.items() if r.task == "rgb" and (models / n).is_dir()]
    if not runs:
        print(f"{models}: no trained depth runs; run `dvc repro train@mono_depth` first", file=sys.stderr)
        return 2
    train = load_split(dataset, "train")
    median, prior = float(np.nanmedian(train.depth)), layout_prior(train.depth)
    ec = cfg.eval

    def scores(pred: np.ndarray, arr, sp: str) -> dict[str, float]:
        rows = [frame_metrics(p, g, ec.min_depth, ec.max_depth) for p, g in zip(pred, arr.depth)]
        out = {"mean": mean_metrics(rows)["median_scaled"]["abs_rel"]}
        out.update({f: r["median_scaled"]["abs_rel"] for f, r in zip(arr.names(), rows)} if sp == "real" else {})
        return out

    out: dict[str, dict] = {}
    splits = {sp: load_split(dataset, sp) for sp in ("test", "tabletop", "real")}
    for sp, arr in splits.items():
        for name, pred in (("constant", np.full(arr.depth.shape, median, np.float32)),
                           ("layout_prior", np.broadcast_to(prior, arr.depth.shape))):
            for k, v in scores(pred, arr, sp).items():
                out.setdefault(name, {})[f"{sp}/{k}"] = round(v, 4)
    for name in runs:
        model = load_model(models / name)
        for sp, arr in splits.items():
            off, on = (scores(predict(model, arr.rgb, flip_average=f), arr, sp) for f in (False, True))
            for k in off:
                out.setdefault(name, {})[f"{sp}/{k}"] = [round(off[k], 4), round(on[k], 4)]
    groups: dict[str, list[str]] = {}
    for name in runs:
        r = cfg.models[name]
        groups.setdefault(json.dumps([r.model, r.loss, str(r.options)]), []).append(name)
    for members in groups.values():
        if len(members) > 1:
            keys = out[members[0]].keys()
            out[f"mean of {','.join(members)}"] = {
                k: [round(float(np.mean([out[m][k][i] for m in members])), 4) for i in (0, 1)] for k in keys}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

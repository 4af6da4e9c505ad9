"""Does a mono_depth setting learn depth? Median-scaled AbsRel of the depth runs vs the constant baseline.

In-process, one thread, the family's own code (dataset.build, train_all, predict, frame_metrics):

1. `--root R`: ingest the default profile's tabletop and ring sources and the real NYU / SUN frames
   (../shared/data/rgbd_real) into R/data/scenes (once), then build dataset@mono_depth there with
   `--rooms N --room-test T` rooms.
2. Train the depth runs `--runs` of params.yaml (default profile), with `--set` overrides as JSON
   ({"data": {...}, "train": {...}, "options": {"<model>": {...}}, "loss": "l1"}), into R/<tag>/.
3. Print one JSON line: per split of `--eval-root` (default R: its `test` rooms, `real` frames and
   `tabletop` views) and per run, [median-scaled AbsRel, raw AbsRel], beside the constant baseline
   (the training split's median depth) and the layout prior (evaluate.layout_prior); `<run>+flip` is the
   same run with flip averaging (`predict(flip_average=True)`, eval.flip_average). `--runs none`
   trains nothing and prints the two baselines only. Prints figures, asserts nothing.

Before / after on the same test frames: build a dataset with many rooms once (e.g. 64, 8 test) and
pass it as --eval-root to runs trained on another root (the test rooms are the last ones, unseen by
a root with fewer rooms).

    PYTHONPATH=lib .venv/bin/python benchmarks/mono_depth_learning.py --root /tmp/md64 --rooms 64 --room-test 8
    PYTHONPATH=lib .venv/bin/python benchmarks/mono_depth_learning.py --root /tmp/md8 --rooms 8 --room-test 2 \\
        --set '{"data": {"color_jitter": 0.0}, "train": {"lr": 0.001}}' --eval-root /tmp/md64 --tag before
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", required=True, type=Path)
    ap.add_argument("--rooms", type=int, default=64)
    ap.add_argument("--room-test", type=int, default=8)
    ap.add_argument("--runs", default="eigen,grid_lstm_depth")
    ap.add_argument("--set", default="{}", help='overrides as JSON: {"data": {...}, "train": {...}, "options": {"<model>": {...}}}')
    ap.add_argument("--eval-root", type=Path, default=None)
    ap.add_argument("--tag", default="run")
    a = ap.parse_args()
    torch.set_num_threads(1)

    from reconbench import config
    from reconbench.families import StageContext
    from reconbench.families.base import load_model, train_all
    from reconbench.families.mono_depth import dataset
    from reconbench.families.mono_depth.config import MonoDepthConfig
    from reconbench.families.mono_depth.data import load_split
    from reconbench.families.mono_depth.evaluate import frame_metrics, layout_prior, mean_metrics
    from reconbench.families.mono_depth.predict import predict
    from reconbench.families.mono_depth.train import TRAINING
    from reconbench.ingest.config import SourceConfig
    from reconbench.ingest.readers.rgbd import read_rgbd
    from reconbench.ingest.registry import get_reader

    over = json.loads(a.set)
    eff = config.resolve(config.load_raw(config.REPO_ROOT / "params.yaml"), "default")
    md = copy.deepcopy(eff["mono_depth"])
    md["rooms"]["n_scenes"], md["data"]["room_test"] = a.rooms, a.room_test
    md["data"].update(over.get("data", {}))
    md["models"] = {k: v for k, v in md["models"].items() if k in a.runs.split(",")}
    for run in md["models"].values():
        run["train"].update(over.get("train", {}))
        run["options"] = config.deep_merge(run.get("options") or {}, over.get("options", {}).get(run["model"], {}))
        run["loss"] = over.get("loss", run.get("loss"))
    cfg = config.from_dict(MonoDepthConfig, md, "mono_depth")

    scenes = a.root / "data" / "scenes"
    if not scenes.is_dir():
        scenes.mkdir(parents=True)
        ctx_i = SimpleNamespace(seed=0, png_compress_level=1, max_image_size=eff["ingest"]["max_image_size"],
                                resolve=lambda p: Path(p))
        for src in eff["ingest"]["sources"]:
            if src["kind"] in ("synthetic_tabletop", "synthetic_ring"):
                get_reader(src["kind"])(SourceConfig(**src), scenes, ctx_i)
        real = config.REPO_ROOT.parent / "shared" / "data" / "rgbd_real"
        read_rgbd(SourceConfig(name="rgbd_real", kind="rgbd", path=str(real)), scenes, ctx_i)
    base = StageContext(root=a.root, family="mono_depth", seed=0)
    if not (base.dataset / "train.npz").is_file():
        dataset.build(cfg, base)
    work = a.root / a.tag
    (work / "data" / "datasets").mkdir(parents=True, exist_ok=True)
    link = work / "data" / "datasets" / "mono_depth"
    if not link.exists():
        link.symlink_to(base.dataset.resolve())
    ctx = StageContext(root=work, family="mono_depth", seed=0)
    t0 = time.process_time()
    train_all(TRAINING, cfg, ctx, tracker=None, progress=False)
    out = {"tag": a.tag, "set": over, "rooms": a.rooms, "train_cpu_s": round(time.process_time() - t0, 1)}
    ev = StageContext(root=a.eval_root or a.root, family="mono_depth", seed=0).dataset
    train = load_split(ctx.dataset, "train")
    median = float(np.nanmedian(train.depth))
    prior = layout_prior(train.depth)
    models = {name: load_model(ctx.models / name) for name in cfg.models}
    for split in ("test", "real", "tabletop"):
        arr = load_split(ev, split)
        preds = {"constant": np.full(arr.depth.shape, median, np.float32),
                 "layout_prior": np.broadcast_to(prior, arr.depth.shape)}
        preds.update({n: predict(m, arr.rgb) for n, m in models.items()})
        preds.update({f"{n}+flip": predict(m, arr.rgb, flip_average=True) for n, m in models.items()})
        for n, p in preds.items():
            rows = [frame_metrics(pi, gi, cfg.eval.min_depth, cfg.eval.max_depth) for pi, gi in zip(p, arr.depth)]
            mm = mean_metrics(rows)
            out[f"{split}/{n}"] = [round(mm["median_scaled"]["abs_rel"], 4), round(mm["abs_rel"], 4)]
            if split == "real":     # one frame per real scene: each on its own too
                for frame, r in zip(arr.names(), rows):
                    out[f"real:{frame}/{n}"] = [round(r["median_scaled"]["abs_rel"], 4), round(r["abs_rel"], 4)]
    print(json.dumps(out))


if __name__ == "__main__":
    main()

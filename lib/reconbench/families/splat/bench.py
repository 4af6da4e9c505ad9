"""Cost of the splat family's pieces on the CPU (prints figures; no assertions on time).

    python -m reconbench.families.splat.bench [--threads 1] [--steps 3] [--views 2 4 8] [--per-scene]

Ingests two tabletop scenes (30 views, the default profile's camera ring) into a temporary folder, builds the
splat dataset at the default image size, and times one training step (forward, loss, backward, Adam) of a
default-profile splatnet (LoRA; untrained weights, so the Gaussians' footprints are the initial ones) per
context-view count, or (--per-scene) the per-scene baseline's fit per scene with its time / PSNR curve.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import types
from pathlib import Path

import numpy as np
import torch


def _setup(root: Path):
    from reconbench import config
    from reconbench.families import StageContext
    from reconbench.families.splat import dataset as DS
    from reconbench.families.splat.config import SplatConfig
    from reconbench.synthetic.tabletop import ingest

    repo = Path(__file__).resolve().parents[4]
    cfg = config.section(SplatConfig, "splat", repo / "params.yaml", profile="default")
    cfg.data.val_scenes, cfg.data.test_scenes, cfg.data.real_scenes = 0, 1, []
    raw = config.resolve(config.load_raw(repo / "params.yaml"), "default")
    opts = next(s for s in raw["ingest"]["sources"] if s["name"] == "tabletop")["options"]
    src = types.SimpleNamespace(name="tabletop", options={**opts, "n_scenes": 2, "supersample": 1})
    ingest(src, root / "data" / "scenes", types.SimpleNamespace(seed=0))
    ctx = StageContext(root=root, family="splat")
    DS.build(cfg, ctx)
    return cfg, ctx


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--views", type=int, nargs="+", default=[2, 4, 8])
    ap.add_argument("--run", default="lora")
    ap.add_argument("--per-scene", action="store_true")
    ap.add_argument("--oracle", action="store_true", help="per-scene with ground-truth depth init and labels")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    from reconbench.families.base import build_model
    from reconbench.families.splat import evaluate as EV
    from reconbench.families.splat.data import load_views
    from reconbench.families.splat.train import dims_for, draw_episode, episode, splat_loss

    with tempfile.TemporaryDirectory() as tmp:
        cfg, ctx = _setup(Path(tmp))
        train = load_views(ctx.dataset, "train")
        run = cfg.models[a.run]
        net = build_model(run, dims_for(cfg, 5))
        loss_fn = splat_loss(run.options)
        opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=1e-4)
        print(f"splatnet {a.run} ({run.options.mode}), {a.threads} thread(s), image {cfg.data.image_size}, "
              f"stride {run.options.gaussian_stride}, window {run.options.window}, {run.options.targets} targets")
        for n in ([] if a.per_scene else a.views):
            times, cpu = [], []
            for i in range(a.steps + 1):
                c, t = draw_episode(train, np.random.default_rng([1, n, i]), n, run.options.targets)
                b = {**episode(train, c, t), "seed": i}
                t0, c0 = time.perf_counter(), time.process_time()
                loss, _ = loss_fn(net, b)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                if i:                       # the first step warms up
                    times.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
            print(f"  {n:2d} context views: {1000 * np.mean(times):7.0f} ms / training step, "
                  f"{1000 * np.mean(cpu):7.0f} ms CPU "
                  f"({n * (cfg.data.image_size // run.options.gaussian_stride) ** 2} Gaussians)")
        if a.per_scene:
            ps = next(r for r in cfg.models.values() if r.model == "per_scene")
            if a.oracle:
                ps.options.init, ps.options.labels = "depth", True
            model = build_model(ps, dims_for(cfg, 5))
            for n in a.views:
                eps = EV.episodes(train, n, cfg.eval.targets, 1, 0)
                curves: list = []
                sc, ms = EV.eval_per_scene(model, train, eps[:1], 0, curves)
                pts = ", ".join(f"step {st}: {1000 * t:.0f} ms {p:.2f} dB" for st, t, p in (curves[0] if curves else []))
                print(f"  per-scene fit ({'fair' if ps.options.fair else 'oracle'} inputs), {n:2d} context views, "
                      f"{ps.options.steps} steps: {ms:7.0f} ms / scene, PSNR {sc.summary()['psnr']:.2f} ({pts})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Runs one step (dataset | train | evaluate) of one family: the body of the `<step>@<family>` DVC stages."""

from __future__ import annotations

import dataclasses
import json

from reconbench.atomic import write_json
from reconbench.families import FAMILIES, StageContext, family_module
from reconbench.pipeline import StageEnv
from reconbench.tracking import log_model_tests

STEPS = ("dataset", "train", "evaluate")


def family_config(family: str, params: dict):
    """The typed config of `family` from resolved params (profile applied)."""
    from reconbench.config import from_dict

    cfg_cls = getattr(family_module(family, "config"), FAMILIES[family].config_class)
    return from_dict(cfg_cls, params.get(family, {}), family)


def load_family_config(family: str, env: StageEnv):
    return family_config(family, env.params)


def run_family_step(step: str, family: str, env: StageEnv) -> None:
    if step not in STEPS:
        raise ValueError(f"unknown step {step!r}; valid steps: {list(STEPS)}")
    cfg = load_family_config(family, env)
    poses_source = getattr(cfg, "poses_source", "gt")
    ctx = StageContext(root=env.root, family=family, seed=env.seed, poses_source=poses_source)
    env.tracker.log_params({family: dataclasses.asdict(cfg)})
    if step == "dataset":
        family_module(family, "dataset").build(cfg, ctx)
    elif step == "train":
        from reconbench.families.base import train_all

        summary = train_all(family_module(family, "train").TRAINING, cfg, ctx, env.tracker)
        if summary:
            env.tracker.log_metrics({"summary": _numeric_leaves(summary)})
    else:
        metrics = family_module(family, "evaluate").evaluate_all(cfg, ctx)
        write_json(ctx.metrics_file, metrics)
        env.tracker.log_metrics(_numeric_leaves(metrics))
        log_model_tests(env.tracker, metrics, {n: r.model for n, r in cfg.models.items()})
        env.tracker.log_artifact(ctx.metrics_file)
        figs = ctx.eval / "figures"
        env.tracker.log_artifact(figs, "figures")


def _numeric_leaves(d: dict) -> dict:
    """Keep only the numeric leaves of a nested dict (for MLflow metrics)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            sub = _numeric_leaves(v)
            if sub:
                out[k] = sub
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[k] = v
    return json.loads(json.dumps(out))

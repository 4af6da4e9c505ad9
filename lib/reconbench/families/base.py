"""The family contract and everything the model families share.

A family (`reconbench.families.<name>`, listed in `families.FAMILIES`) supplies only what is its own, each
role in the same file in every family. `ROLES` is this table as data (tests/test_family_base.py checks every
family against it; dvc.yaml's family stages depend on the same role files):

| file          | provides                                            | used by                                  |
|---------------|-----------------------------------------------------|------------------------------------------|
| `config.py`   | the typed config class `FamilySpec.config_class`    | `runner.family_config` (params load)     |
| `registry.py` | `MODELS: dict[str, ModelSpec]`, the registry as     | configs, `build_model`, `load_model`     |
|               | data, and its `RunConfig` subclass                  |                                          |
| `models.py`   | the networks the registry's `lazy` builds import    | `build_model`                            |
| `data.py`     | the family's split containers and loaders           | dataset, train, evaluate                 |
| `losses.py`   | the training losses                                 | train                                    |
| `dataset.py`  | `build(cfg, ctx)`                                   | `dataset@<family>`                       |
| `train.py`    | `TRAINING: FamilyTraining`                          | `train@<family>` (`train_all`)           |
| `predict.py`  | `predict(model, inputs, *, batch_size, progress)`   | evaluate, reconstruct (`family_predict`) |
|               | (the `Predict` protocol)                            |                                          |
| `evaluate.py` | `evaluate_all(cfg, ctx) -> dict` (the metrics file) | `evaluate@<family>`                      |
| `report.py`   | `section(metrics, ctx, fig_dir) -> str`             | the report stage                         |

Each trained run's config is a `RunConfig` subclass whose `options` are parsed into the model's options
dataclass when params load (a misspelt option fails first); adding a model is one `MODELS` entry plus one
run in params.

This module runs every configured run the same way (`train_all`): one folder per run under
`data/models/<family>/<run>/` holding `run.json` (what the run is: model, typed options, data dims,
fingerprint), `last.pt` (resumable checkpoint), `model.pt` (final weights) and `train.json`
(the TrainResult summary); one MLflow child run per model; `load_model(run_dir)` rebuilds any
trained run from its folder alone, and the family's `predict` turns inputs of the model's input kind
into its outputs.

A checkpoint is resumed only when its fingerprint matches (`fingerprint`): the run's whole config, the
dataset manifest's hash, the source of the modules that define its model, loss and batching, and the
seed. Otherwise the run starts over and one log line names what changed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import logging
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from reconbench.atomic import write_json
from reconbench.config import ConfigError, from_dict
from reconbench.training.config import DEVICES, TrainConfig

log = logging.getLogger(__name__)

LossFn = Callable[[Any, Any], tuple[Any, dict[str, float]]]       # (model, batch) -> (loss, metrics)
SampleBatch = Callable[[np.random.Generator, int], Any]           # (rng, batch_size) -> batch
Validate = Callable[[Any], dict[str, float]]                      # model -> metrics


# role file -> the names it must define (the table above)
ROLES: dict[str, tuple[str, ...]] = {
    "config": (),            # the class named by FamilySpec.config_class
    "registry": ("MODELS",),
    "models": (),
    "data": (),
    "losses": (),
    "dataset": ("build",),
    "train": ("TRAINING",),
    "predict": ("predict",),
    "evaluate": ("evaluate_all",),
    "report": ("section",),
}


# ----------------------------------------------------------------------------- registry entries

@dataclass(frozen=True)
class ModelSpec:
    """One registered model.

    build(options, dims) -> model: `options` an instance of `options` (the model's options dataclass,
    or None when it has none), `dims` the family's data-shape dataclass (or None).
    input_kind / output_kind: what the model reads and returns, in the family's own vocabulary
    (volumetric: "partial" | "image" -> "voxel" | "points" | "mesh"); the family's hooks dispatch on them.
    losses: the loss names a run of this model may use (empty: the family has one loss per model).
    """

    name: str
    summary: str
    build: Callable[[Any, Any], Any]
    options: type | None = None
    input_kind: str = ""
    output_kind: str = ""
    learned: bool = True
    losses: tuple[str, ...] = ()

    def parse_options(self, raw: Any, where: str) -> Any:
        """Typed options from params (a dict, or already an instance); ConfigError lists valid keys."""
        if self.options is None:
            if raw:
                raise ConfigError(f"{where}: model {self.name!r} takes no options, got {sorted(dict(raw))}")
            return None
        if isinstance(raw, self.options):
            return raw
        return from_dict(self.options, dict(raw or {}), where)

    def create(self, options: Any = None, dims: Any = None) -> Any:
        """The model from raw or typed options (tests, benchmarks; runs go through build_model)."""
        model = self.build(self.parse_options(options, f"options of model {self.name!r}"), dims)
        model.input_kind, model.output_kind = self.input_kind, self.output_kind
        return model


@dataclass
class RunConfig:
    """One run of a family's model: params `<family>.models.<run name>`.

    Subclasses set `registry()` to their family's MODELS and may add fields (e.g. a loss). `options`
    becomes the model's typed options dataclass in __post_init__, so a misspelt option is an error
    when params load, before anything trains.
    """

    model: str = ""
    train: TrainConfig = field(default_factory=TrainConfig)
    options: Any = field(default_factory=dict)
    device: str = "cpu"          # "auto" (CUDA when available), "cpu" or "cuda": training and prediction

    @classmethod
    def registry(cls) -> dict[str, ModelSpec]:
        raise NotImplementedError(f"{cls.__name__} must define registry()")

    def __post_init__(self) -> None:
        models = self.registry()
        if self.model not in models:
            raise ValueError(f"model {self.model!r} is not registered; valid models: {sorted(models)}")
        if self.device not in DEVICES:
            raise ValueError(f"device must be one of {list(DEVICES)}, got {self.device!r}")
        self.options = models[self.model].parse_options(self.options, f"options of model {self.model!r}")

    @property
    def spec(self) -> ModelSpec:
        return self.registry()[self.model]

    @property
    def learned(self) -> bool:
        return self.spec.learned


RUN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def check_run_names(models: dict[str, Any], where: str) -> None:
    """Run names become folder and file names (data/models/<family>/<run>/) and report labels: letters,
    digits and `_ . -` only, starting with a letter or digit."""
    for name in models:
        if not isinstance(name, str) or not RUN_NAME.fullmatch(name) or len(name) > 100:
            raise ConfigError(f"{where}: run name {name!r} is not allowed; use letters, digits and _ . - only "
                              f"(it names the run's folder under data/models)")


# ----------------------------------------------------------------------------- what a family supplies

@dataclass
class TrainData:
    """A family's training data, loaded once for all its runs.

    train / val: the family's split objects (val may be None); dims: the data-shape dataclass models
    are built for (saved in run.json); manifest_hash: hash of the dataset manifest, part of every
    run's fingerprint so a rebuilt dataset retrains.
    """

    train: Any
    val: Any | None
    dims: Any
    manifest_hash: str


@dataclass
class RunHooks:
    """What the generic loop calls for one run (see reconbench.training.train)."""

    loss_fn: LossFn
    sample_batch: SampleBatch
    validate: Validate | None = None
    summary: dict[str, Any] = field(default_factory=dict)       # extra train.json fields (e.g. pos_weight)
    fingerprint: dict[str, Any] = field(default_factory=dict)   # extra inputs that must match to resume


class Hooks(Protocol):
    def __call__(self, name: str, run: RunConfig, model: Any, data: TrainData, device: Any) -> RunHooks: ...


@dataclass(frozen=True)
class FamilyTraining:
    """A family's training surface: `train.py` defines one as `TRAINING`.

    load_data(cfg, ctx) -> TrainData; hooks(name, run, model, data, device) -> RunHooks;
    code: modules (besides the model's own) whose source is part of every fingerprint (loss, batching).
    """

    family: str
    models: dict[str, ModelSpec]
    load_data: Callable[[Any, Any], TrainData]
    hooks: Hooks
    code: tuple[str, ...] = ()


# ----------------------------------------------------------------------------- fingerprint

def _source_hash(module_names: set[str]) -> dict[str, str]:
    """{module: sha256[:12] of its source file} for the reconbench modules named."""
    out = {}
    for name in sorted(module_names):
        if not name.startswith("reconbench"):
            continue
        mod = sys.modules.get(name) or importlib.import_module(name)
        path = getattr(mod, "__file__", None)
        if path and Path(path).is_file():
            out[name] = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
    return out


def model_modules(model: Any) -> set[str]:
    """The modules defining a model's class and every submodule's class (torch or not)."""
    mods = {type(model).__module__}
    sub = getattr(model, "modules", None)
    if callable(sub):
        mods |= {type(m).__module__ for m in sub()}
    return mods


def jsonable(obj: Any) -> Any:
    """Dataclasses, tuples and numpy scalars -> plain JSON types (stable for hashing and run.json)."""
    return json.loads(json.dumps(dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) else obj,
                                 default=lambda o: o.item() if hasattr(o, "item") else str(o)))


def fingerprint(run: RunConfig, dims: Any, manifest_hash: str, code_modules: set[str],
                extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """What a checkpoint must match to be resumed: one entry per cause, so a mismatch can be named."""
    return {
        "config": jsonable(run),
        "dims": jsonable(dims),
        "dataset": manifest_hash,
        "code": _source_hash(code_modules),
        "seed": run.train.seed,
        "extra": jsonable(extra or {}),
    }


def fingerprint_hash(fp: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(fp, sort_keys=True).encode()).hexdigest()[:16]


def what_changed(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Human-readable causes of a fingerprint mismatch, e.g. ['config.options.label', 'code of ...losses']."""
    out = []
    for key in new:
        if old.get(key) == new[key]:
            continue
        if key == "code":
            mods = sorted(set(old.get("code", {})) | set(new["code"]))
            out += [f"source of {m}" for m in mods if old.get("code", {}).get(m) != new["code"].get(m)]
        elif isinstance(new[key], dict) and isinstance(old.get(key), dict):
            out += [f"{key}.{p}" for p in _diff_paths(old[key], new[key])]
        else:
            out.append(key)
    return out or ["fingerprint format"]


def _diff_paths(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _diff_paths(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [prefix.rstrip(".")]


def array_digest(*objs: Any) -> str:
    """sha256[:16] over the numeric arrays of split objects (dataclasses of arrays, dicts, or arrays):
    the dataset part of a fingerprint, so a rebuilt dataset with other contents retrains."""
    h = hashlib.sha256()

    def feed(x: Any) -> None:
        if x is None:
            h.update(b"<none>")
        elif isinstance(x, np.ndarray):
            h.update(str((x.dtype.str, x.shape)).encode())
            h.update(np.ascontiguousarray(x).tobytes() if x.dtype != object else repr(x.tolist()).encode())
        elif dataclasses.is_dataclass(x):
            for f in dataclasses.fields(x):
                h.update(f.name.encode())
                feed(getattr(x, f.name))
        elif isinstance(x, dict):
            for k in sorted(x):
                h.update(str(k).encode())
                feed(x[k])
        else:
            h.update(repr(x).encode())

    for o in objs:
        feed(o)
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------- training all runs

def count_parameters(model: Any, trainable_only: bool = False) -> int:
    """Parameters of a torch module (trainable_only: those with requires_grad); 0 for a model without any."""
    params = getattr(model, "parameters", None)
    if not callable(params):
        return 0
    return sum(p.numel() for p in params() if p.requires_grad or not trainable_only)


def lazy(target: str) -> Callable[[Any, Any], Any]:
    """A ModelSpec.build that imports `"package.module:callable"` on first call, so a registry (pure data,
    read when params load) does not import the networks."""
    def build(options: Any, dims: Any) -> Any:
        return _resolve(target)(options, dims)

    build.target = target
    return build


def build_model(run: RunConfig, dims: Any) -> Any:
    """A fresh model of one run, seeded by run.train.seed (so two builds are identical)."""
    import torch

    torch.manual_seed(run.train.seed)
    model = run.spec.build(run.options, dims)
    model.input_kind, model.output_kind = run.spec.input_kind, run.spec.output_kind
    return model


def train_all(training: FamilyTraining, cfg: Any, ctx: Any, tracker: Any = None,
              progress: bool = True) -> dict[str, dict]:
    """Train every learned run of `cfg.models` into `ctx.models/<run>/`; returns {run: train.json}.

    Every run name is checked before any trains. Each run gets an MLflow child run of the stage's run (when `tracker` tracks) with its typed options as params, its per-step losses, its
    summary and its weights as an MLflow PyTorch model.
    """
    check_run_names(cfg.models, f"{training.family}.models")
    runs = {name: run for name, run in cfg.models.items() if run.learned}
    if not runs:
        return {}
    data = training.load_data(cfg, ctx)
    out = {}
    for name, run in runs.items():
        child = tracker.child_run(name, {"model": run.model, "options": jsonable(run.options),
                                         "train": jsonable(run.train), "device": run.device}) \
            if tracker is not None and hasattr(tracker, "child_run") else _NullChild()
        with child as ct:
            t0 = time.perf_counter()
            out[name] = train_run(training, name, run, data, Path(ctx.models) / name,
                                  log=ct.log_metrics if ct else None, progress=progress)
            out[name]["wall_seconds"] = time.perf_counter() - t0
            if ct:
                ct.log_metrics({k: v for k, v in out[name].items()
                                if isinstance(v, (int, float)) and not isinstance(v, bool)})
                ct.log_model(Path(ctx.models) / name)
    return out


class _NullChild:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def train_run(training: FamilyTraining, name: str, run: RunConfig, data: TrainData, out_dir: str | Path,
              log: Callable[[dict[str, float], int], None] | None = None, progress: bool = True) -> dict:
    """Train one run into `out_dir` through the generic loop; write run.json first, train.json last."""
    from reconbench.training import resolve_device, train

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    device = resolve_device(run.device)
    model = build_model(run, data.dims).to(device)
    hooks = training.hooks(name, run, model, data, device)
    # the registry module is not part of it: its option defaults are in the config already, and adding a
    # model there must not retrain the others
    code = model_modules(model) | set(training.code)
    fp = fingerprint(run, data.dims, data.manifest_hash, code, hooks.fingerprint)
    run_json = out_dir / "run.json"
    previous = json.loads(run_json.read_text()) if run_json.is_file() else None
    if previous is not None and previous.get("fingerprint") != fp:
        changes = what_changed(previous.get("fingerprint") or {}, fp)
        logging.getLogger(f"reconbench.families.{training.family}").info(
            "%s: training starts over, the saved run had another %s", name, ", ".join(changes[:6]))
        # the old weights are not this run's: never let load_model return them
        for stale in ("model.pt", "train.json"):
            (out_dir / stale).unlink(missing_ok=True)
    write_json(run_json, {"family": training.family, "run": name, "model": run.model,
                          "options": jsonable(run.options), "dims": jsonable(data.dims),
                          "dims_class": f"{type(data.dims).__module__}:{type(data.dims).__qualname__}"
                          if data.dims is not None else None,
                          "run_config": jsonable(run),
                          "run_class": f"{type(run).__module__}:{type(run).__qualname__}",
                          "fingerprint": fp, "fingerprint_hash": fingerprint_hash(fp)})
    result = train(name, model, hooks.loss_fn, hooks.sample_batch, run.train, out_dir, validate=hooks.validate,
                   log=log, progress=progress, fingerprint=fingerprint_hash(fp))
    summary = {"run": name, "model": run.model, "options": jsonable(run.options), "train": jsonable(run.train),
               "parameters": count_parameters(model), "device": str(device), **hooks.summary,
               **dataclasses.asdict(result),
               "final_val": result.val_history[-1] if result.val_history else None}
    write_json(out_dir / "train.json", summary)
    return summary


# ----------------------------------------------------------------------------- loading trained runs

def _resolve(qualname: str) -> Any:
    module, _, attr = qualname.partition(":")
    obj = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def read_run(run_dir: str | Path) -> dict:
    """run.json of a trained run folder, with a clear error when the run was never trained."""
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no trained run here; run the train stage of its family "
                                f"(e.g. `dvc repro train@<family>`)")
    return json.loads(path.read_text())


def load_model(run_dir: str | Path, run: RunConfig | None = None, device: str | None = None) -> Any:
    """Rebuild a trained run from its folder alone (run.json + model.pt); eval mode.

    run: the run's config as params have it now; when given, it must match what the folder was
    trained with (otherwise ValueError: the weights are not this run's; rerun training).
    """
    import torch
    from reconbench.training import resolve_device

    run_dir = Path(run_dir)
    meta = read_run(run_dir)
    run_cls = _resolve(meta["run_class"])
    saved = from_dict(run_cls, meta["run_config"], f"{run_dir / 'run.json'}")
    if run is not None and jsonable(run) != jsonable(saved):
        raise ValueError(f"{run_dir}: run {meta['run']!r} was trained with another config than params now give "
                         f"({', '.join(_diff_paths(jsonable(saved), jsonable(run))[:5])}); rerun its train stage")
    dims = None
    if meta.get("dims_class"):
        dims_cls = _resolve(meta["dims_class"])
        dims = from_dict(dims_cls, meta["dims"], f"{run_dir / 'run.json'}: dims") \
            if dataclasses.is_dataclass(dims_cls) else meta["dims"]
    model = build_model(saved, dims)
    weights = run_dir / "model.pt"
    if not weights.is_file():
        raise FileNotFoundError(f"{weights}: training of run {meta['run']!r} did not finish; rerun its train stage")
    model.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    model.run_config = saved
    return model.to(resolve_device(device or saved.device)).eval()


# ----------------------------------------------------------------------------- prediction

class Predict(Protocol):
    """Every family's prediction entry point: `predict` in its `predict.py` (`family_predict` imports it).

    model: a trained model (`load_model`) or a freshly built one; inputs: what the model's input kind
    reads, in the family's own container (a split, an array, episodes); batch_size bounds memory;
    progress shows a bar. Family-specific switches come after these as keyword-only arguments.
    """

    def __call__(self, model: Any, inputs: Any, *, batch_size: int = ..., progress: bool = False) -> Any: ...


def predict_batches(model: Any, n: int, step: Callable[[np.ndarray], Any], *, batch_size: int,
                    progress: bool = False, desc: str = "predict") -> list[Any]:
    """[step(idx) for consecutive index batches idx (int64, <= batch_size long) covering range(n)], with a
    torch `model` in eval mode and autograd off; [] for n == 0. The batching loop every `predict` shares."""
    import torch
    from tqdm.auto import tqdm

    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if isinstance(model, torch.nn.Module):
        model.eval()
    with torch.no_grad():
        return [step(np.arange(s, min(s + batch_size, n), dtype=np.int64))
                for s in tqdm(range(0, n, batch_size), desc=desc, disable=not progress, mininterval=2.0)]


def family_predict(family: str) -> Predict:
    """The `predict` function of a registered family (its `predict.py`)."""
    from reconbench.families import family_module

    return family_module(family, "predict").predict


def model_for_eval(run: RunConfig, run_dir: str | Path, dims: Any = None) -> Any:
    """A learned run's trained model (load_model, checked against `run`); a non-learned one freshly built."""
    if run.learned:
        return load_model(run_dir, run)
    return build_model(run, dims)


def describe(models: dict[str, ModelSpec]) -> list[dict[str, str]]:
    """Registry rows for docs and the report: name, summary, input, output, options fields."""
    rows = []
    for spec in models.values():
        opts = [f.name for f in dataclasses.fields(spec.options)] if spec.options else []
        rows.append({"model": spec.name, "summary": spec.summary, "input": spec.input_kind,
                     "output": spec.output_kind, "learned": spec.learned, "options": ", ".join(opts)})
    return rows

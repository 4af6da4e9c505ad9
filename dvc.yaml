# The pipeline graph: the only place stages are wired. Every stage is `python stages/<name>.py`
# (the venv's python: run through `reconbench run`, `make repro`, or with .venv/bin on PATH).
# Each stage depends on its own params section in the active profile AND in every profile, so a
# change to any profile's section re-runs only that stage (DVC cannot follow the `profile:` switch).
# Deps are the files each stage imports or reads, no more (tests/test_stage_deps.py and the end-to-end test
# check imports against them), so an edit re-runs only the stages it can change. A family's stages use the
# same role files in every family (config, registry, data, dataset, models, losses, train, evaluate, report)
# plus the family's own extras named in `vars.family_code` (a slot may repeat a role file when the family has
# no extra there). Metrics files are `cache: false`: committed to git, so `dvc metrics diff` works anywhere.
# Outs are `persist: true`: DVC leaves the previous output in place while a stage runs; the stage
# itself replaces it atomically at the end, so a failed run never destroys the last good output
# (and training checkpoints survive a crash, for resume).
vars:
  - family_code:        # the families (keep in step with params `families`) and their extra modules
      volumetric:
        data_extra: lib/reconbench/synthetic/trees.py
        model_extra: lib/reconbench/families/volumetric/models.py
        train_extra: lib/reconbench/metrics
        eval_extra: lib/reconbench/families/volumetric/report.py        # evaluate draws the figures
        eval_extra2: lib/reconbench/synthetic/trees.py
      mvs:
        data_extra: lib/reconbench/families/mvs/fusion.py
        model_extra: lib/reconbench/families/mvs/modules.py
        train_extra: lib/reconbench/families/mvs/modules.py
        eval_extra: lib/reconbench/families/mvs/plane_sweep.py
        eval_extra2: lib/reconbench/families/mvs/bench.py
      mono_depth:
        data_extra: lib/reconbench/synthetic/room.py
        model_extra: lib/reconbench/families/mono_depth/grid_lstm.py
        train_extra: lib/reconbench/metrics
        eval_extra: lib/reconbench/families/mono_depth/bench.py
        eval_extra2: lib/reconbench/families/mono_depth/sanity.py

stages:
  ingest:
    cmd: python stages/ingest.py
    deps:
      - stages/ingest.py
      - lib/reconbench/__init__.py
      - lib/reconbench/atomic.py
      - lib/reconbench/config.py
      - lib/reconbench/pipeline.py
      - lib/reconbench/tracking.py
      - lib/reconbench/depcheck.py
      - lib/reconbench/ingest
      - lib/reconbench/synthetic
      - lib/reconbench/scene.py
    params:
      - profile
      - seed
      - ingest
      - profiles.default.ingest
      - profiles.tiny.ingest
      - profiles.large.ingest
    outs:
      - data/scenes:
          persist: true

  poses:
    cmd: python stages/poses.py
    deps:
      - stages/poses.py
      - lib/reconbench/__init__.py
      - lib/reconbench/atomic.py
      - lib/reconbench/config.py
      - lib/reconbench/pipeline.py
      - lib/reconbench/tracking.py
      - lib/reconbench/depcheck.py
      - lib/reconbench/scene.py
      - lib/reconbench/poses
      - lib/reconbench/metrics/__init__.py
      - lib/reconbench/metrics/poses.py
      - lib/reconbench/geometry.py
      - data/scenes
    params:
      - profile
      - poses
      - profiles.default.poses
      - profiles.tiny.poses
      - profiles.large.poses
    outs:
      - data/poses:
          persist: true
    metrics:
      - reports/metrics/poses.json:
          cache: false
          persist: true

  dataset:
    foreach: ${family_code}
    do:
      cmd: python stages/family.py dataset ${key}
      deps:
        - lib/reconbench/__init__.py
        - lib/reconbench/atomic.py
        - lib/reconbench/config.py
        - lib/reconbench/pipeline.py
        - lib/reconbench/tracking.py
        - lib/reconbench/depcheck.py
        - lib/reconbench/scene.py
        - stages/family.py
        - lib/reconbench/families/__init__.py
        - lib/reconbench/families/base.py
        - lib/reconbench/families/runner.py
        - lib/reconbench/training/__init__.py
        - lib/reconbench/training/config.py
        - lib/reconbench/families/${key}/__init__.py
        - lib/reconbench/families/${key}/config.py
        - lib/reconbench/families/${key}/registry.py
        - lib/reconbench/families/${key}/data.py
        - lib/reconbench/families/${key}/dataset.py
        - ${item.data_extra}
        - lib/reconbench/synthetic/__init__.py
        - lib/reconbench/synthetic/ring_scene.py
        - lib/reconbench/synthetic/tabletop.py
        - lib/reconbench/geometry.py
        - data/scenes
        - data/poses
      params:
        - profile
        - seed
        - ${key}
        - profiles.default.${key}
        - profiles.tiny.${key}
        - profiles.large.${key}
      outs:
        - data/datasets/${key}:
            persist: true

  train:
    foreach: ${family_code}
    do:
      cmd: python stages/family.py train ${key}
      deps:
        - lib/reconbench/__init__.py
        - lib/reconbench/atomic.py
        - lib/reconbench/config.py
        - lib/reconbench/pipeline.py
        - lib/reconbench/tracking.py
        - lib/reconbench/depcheck.py
        - lib/reconbench/scene.py
        - stages/family.py
        - lib/reconbench/families/__init__.py
        - lib/reconbench/families/base.py
        - lib/reconbench/families/runner.py
        - lib/reconbench/training/__init__.py
        - lib/reconbench/training/config.py
        - lib/reconbench/families/${key}/__init__.py
        - lib/reconbench/families/${key}/config.py
        - lib/reconbench/families/${key}/registry.py
        - lib/reconbench/families/${key}/data.py
        - lib/reconbench/families/${key}/models.py
        - lib/reconbench/families/${key}/losses.py
        - lib/reconbench/families/${key}/train.py
        - ${item.model_extra}
        - ${item.train_extra}
        - lib/reconbench/training/loop.py
        - data/datasets/${key}
      params:
        - profile
        - seed
        - ${key}
        - profiles.default.${key}
        - profiles.tiny.${key}
        - profiles.large.${key}
      outs:
        - data/models/${key}:
            persist: true

  evaluate:
    foreach: ${family_code}
    do:
      cmd: python stages/family.py evaluate ${key}
      deps:
        - lib/reconbench/__init__.py
        - lib/reconbench/atomic.py
        - lib/reconbench/config.py
        - lib/reconbench/pipeline.py
        - lib/reconbench/tracking.py
        - lib/reconbench/depcheck.py
        - lib/reconbench/scene.py
        - stages/family.py
        - lib/reconbench/families/__init__.py
        - lib/reconbench/families/base.py
        - lib/reconbench/families/runner.py
        - lib/reconbench/training/__init__.py
        - lib/reconbench/training/config.py
        - lib/reconbench/families/${key}/__init__.py
        - lib/reconbench/families/${key}/config.py
        - lib/reconbench/families/${key}/registry.py
        - lib/reconbench/families/${key}/data.py
        - lib/reconbench/families/${key}/dataset.py
        - lib/reconbench/families/${key}/models.py
        - lib/reconbench/families/${key}/losses.py
        - lib/reconbench/families/${key}/train.py
        - lib/reconbench/families/${key}/evaluate.py
        - ${item.data_extra}
        - ${item.model_extra}
        - ${item.eval_extra}
        - ${item.eval_extra2}
        - lib/reconbench/synthetic/__init__.py
        - lib/reconbench/synthetic/ring_scene.py
        - lib/reconbench/synthetic/tabletop.py
        - lib/reconbench/geometry.py
        - lib/reconbench/metrics
        - lib/reconbench/training/loop.py
        - data/datasets/${key}
        - data/models/${key}
        - data/scenes
      params:
        - profile
        - seed
        - ${key}
        - profiles.default.${key}
        - profiles.tiny.${key}
        - profiles.large.${key}
      outs:
        - data/eval/${key}:
            persist: true
      metrics:
        - reports/metrics/${key}.json:
            cache: false
            persist: true

  report:
    cmd: python stages/report.py
    deps:
      - stages/report.py
      - lib/reconbench/__init__.py
      - lib/reconbench/atomic.py
      - lib/reconbench/config.py
      - lib/reconbench/pipeline.py
      - lib/reconbench/tracking.py
      - lib/reconbench/depcheck.py
      - lib/reconbench/scene.py
      - lib/reconbench/report
      - lib/reconbench/poses/report.py
      - lib/reconbench/families/__init__.py
      - lib/reconbench/families/volumetric/report.py
      - lib/reconbench/families/mvs/report.py
      - lib/reconbench/families/mono_depth/report.py
      - ../shared/reference/published.yaml       # the seeds' published numbers (labelled reference rows)
      - benchmarks/results/mvs_steps            # the measured training-budget curves (benchmarks/bench_mvs_steps.py)
      - data/scenes                             # the Scenes table
      - data/poses
      - reports/metrics/poses.json
      - data/eval/volumetric
      - reports/metrics/volumetric.json
      - data/eval/mvs
      - reports/metrics/mvs.json
      - data/eval/mono_depth
      - reports/metrics/mono_depth.json
      - benchmarks/results/mono_depth.json      # the cost benchmark (benchmarks/bench_mono_depth.py)
    params:
      - profile
      - seed
      - families
      - mvs
      - volumetric
      - mono_depth
    outs:
      - reports/index.html
      - reports/report.md
      - reports/figures:
          persist: true

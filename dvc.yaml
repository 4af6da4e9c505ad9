# The pipeline graph: the only place stages are wired. Every stage is `scripts/python stages/<name>.py`
# (scripts/python finds the venv's python: activated venv, the repo's .venv, or PATH; so plain
# `dvc repro` in an activated venv and `.venv/bin/dvc repro` both work).
# Each stage depends on its own params section in the active profile AND in every profile, so a
# change to any profile's section re-runs only that stage (DVC cannot follow the `profile:` switch).
# Outs are `persist: true`: DVC leaves the previous output in place while a stage runs; the stage
# itself replaces it atomically at the end, so a failed run never destroys the last good output
# (and training checkpoints survive a crash, for resume).
stages:
  ingest:
    cmd: scripts/python stages/ingest.py
    deps:
      - stages/ingest.py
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
    cmd: scripts/python stages/poses.py
    deps:
      - stages/poses.py
      - lib/reconbench/poses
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
          persist: true

  dataset:
    foreach: ${families}
    do:
      cmd: scripts/python stages/family.py dataset ${item}
      deps:
        - stages/family.py
        - lib/reconbench/families/runner.py
        - lib/reconbench/families/${item}
        - lib/reconbench/synthetic
        - lib/reconbench/metrics
        - data/scenes
        - data/poses
      params:
        - profile
        - seed
        - ${item}
        - profiles.default.${item}
        - profiles.tiny.${item}
        - profiles.large.${item}
      outs:
        - data/datasets/${item}:
            persist: true

  train:
    foreach: ${families}
    do:
      cmd: scripts/python stages/family.py train ${item}
      deps:
        - stages/family.py
        - lib/reconbench/training
        - lib/reconbench/families/${item}
        - data/datasets/${item}
      params:
        - profile
        - seed
        - ${item}
        - profiles.default.${item}
        - profiles.tiny.${item}
        - profiles.large.${item}
      outs:
        - data/models/${item}:
            persist: true

  evaluate:
    foreach: ${families}
    do:
      cmd: scripts/python stages/family.py evaluate ${item}
      deps:
        - stages/family.py
        - lib/reconbench/families/${item}
        - lib/reconbench/metrics
        - data/datasets/${item}
        - data/models/${item}
        - data/scenes
      params:
        - profile
        - seed
        - ${item}
        - profiles.default.${item}
        - profiles.tiny.${item}
        - profiles.large.${item}
      outs:
        - data/eval/${item}:
            persist: true
      metrics:
        - reports/metrics/${item}.json:
            persist: true

  report:
    cmd: scripts/python stages/report.py
    deps:
      - stages/report.py
      - lib/reconbench/report
      - lib/reconbench/poses/report.py
      - reports/metrics/poses.json
      - data/poses
      - lib/reconbench/families
      - reports/metrics/volumetric.json
      - data/eval/volumetric
      - reports/metrics/mvs.json
      - data/eval/mvs
      - benchmarks/results/mvs_steps     # the measured training-budget curves (benchmarks/bench_mvs_steps.py)
    params:
      - profile
      - families
    outs:
      - reports/index.html
      - reports/report.md
      - reports/figures:
          persist: true

# The pipeline graph: the only place stages are wired. Every stage is `scripts/python stages/<name>.py`
# (scripts/python finds the venv's python: activated venv, the repo's .venv, or PATH; so plain
# `dvc repro` in an activated venv and `.venv/bin/dvc repro` both work).
# Each stage depends on its own params section (a family's: its few keys shared with ingest in params.yaml,
# the rest in `params/<family>.yaml`) and on that section's overrides in the active profile's file
# (`profiles/${profile}.yaml`: dvc.yaml interpolates params.yaml's `profile:`), so an edit of a section
# re-runs only its stages, an edit of an inactive profile re-runs nothing, and a profile switch re-runs all
# (the profile file's name changes). One file per family and per profile keeps the no-op `dvc repro` fast:
# DVC parses each params file a stage tracks once per stage. Two stages track less than their section:
# a dataset build reads only its data keys (`vars.family_code.<family>.data_params`; not the runs or
# eval), and the report reads only the MVS config (the other families reach it through their metrics).
# Every tracked value is copied into dvc.lock per stage, so this keeps the lock (parsed twice per
# `dvc repro`) about a quarter smaller.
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
        data_params: volumetric.data            # (trees, render: params.yaml)
        data_extra: lib/reconbench/synthetic/trees.py
        model_extra: lib/reconbench/families/volumetric/models.py
        train_extra: lib/reconbench/metrics
        eval_extra: lib/reconbench/families/volumetric/figures.py       # evaluate draws the figures
        eval_extra2: lib/reconbench/tables.py               # the figures' published reference points
        train_extra2: lib/reconbench/metrics
      mvs:
        data_params: mvs.data                          # (tabletop: params.yaml)
        data_extra: lib/reconbench/families/mvs/fusion.py
        model_extra: lib/reconbench/families/mvs/modules.py
        train_extra: lib/reconbench/families/mvs/modules.py
        eval_extra: lib/reconbench/families/mvs/plane_sweep.py
        eval_extra2: lib/reconbench/families/mvs/bench.py
        train_extra2: lib/reconbench/families/mvs/modules.py
      mono_depth:
        data_params: mono_depth.rooms
        data_extra: lib/reconbench/synthetic/room.py
        model_extra: lib/reconbench/families/mono_depth/grid_lstm.py
        train_extra: lib/reconbench/metrics
        eval_extra: lib/reconbench/families/mono_depth/bench.py
        eval_extra2: lib/reconbench/families/mono_depth/sanity.py
        train_extra2: lib/reconbench/metrics
      splat:
        data_params: splat.data                      # (no other key: data again)
        data_extra: lib/reconbench/families/splat/data.py             # (no extra: the role file again)
        model_extra: lib/reconbench/families/splat/nets               # backbone, heads, SplatNet, rays, per-scene
        train_extra: lib/reconbench/render                            # the rasterizer
        train_extra2: lib/reconbench/metrics                          # the D-SSIM loss (metrics/images.py)
        eval_extra: lib/reconbench/render
        eval_extra2: lib/reconbench/families/splat/probe_real.py  # forgetting on real frames (reads ../shared/data/rgbd_osd_tabletop by path)
  # the ingest sources that are captures (a user's photos, posed sets, RGB-D frames, point-cloud trees): each gets
  # `reconstruct@<source>` (docs/families/reconstruct.md); a source `reconbench ingest` adds belongs here too.
  # Procedural sources (ring, tabletop, trees) and the rectified stereo pair (cones) are benchmark data, not captures.
  - reconstruct_sources: [fountain_p11, herzjesu_p8, temple_sparse_ring, sacre_coeur, rgbd_real, trees_real]

stages:
  ingest:
    cmd: scripts/python stages/ingest.py
    deps:
      - stages/ingest.py
      - lib/reconbench/__init__.py
      - lib/reconbench/atomic.py
      - lib/reconbench/config.py
      - lib/reconbench/pipeline.py
      - lib/reconbench/tracking.py
      - lib/reconbench/depcheck.py
      - lib/reconbench/procs.py
      - lib/reconbench/digest.py
      - lib/reconbench/scene_views.py
      - lib/reconbench/families/__init__.py      # the params check lists the registered families
      - lib/reconbench/ingest
      - lib/reconbench/synthetic
      - lib/reconbench/scene.py
      - lib/reconbench/geometry.py
    params:
      - seed
      - ingest
      - profiles/${profile}.yaml:
          - ingest
    outs:
      - data/scenes:
          persist: true

  poses:
    cmd: scripts/python stages/poses.py
    deps:
      - stages/poses.py
      - lib/reconbench/__init__.py
      - lib/reconbench/atomic.py
      - lib/reconbench/config.py
      - lib/reconbench/pipeline.py
      - lib/reconbench/tracking.py
      - lib/reconbench/depcheck.py
      - lib/reconbench/procs.py
      - lib/reconbench/scene.py
      - lib/reconbench/geometry.py
      - lib/reconbench/families/__init__.py
      - lib/reconbench/poses
      - lib/reconbench/metrics/__init__.py
      - lib/reconbench/metrics/poses.py
      - lib/reconbench/scene_views.py
      - lib/reconbench/digest.py
      - data/scenes/.contents.json             # stands for the whole folder (reconbench/scene_views.py)
      - data/scenes/.sources.json              # how its digest views group the scenes
    params:
      - poses
      - profiles/${profile}.yaml:
          - poses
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
      cmd: scripts/python stages/family.py dataset ${key}
      deps:
        - lib/reconbench/__init__.py
        - lib/reconbench/atomic.py
        - lib/reconbench/config.py
        - lib/reconbench/pipeline.py
        - lib/reconbench/tracking.py
        - lib/reconbench/depcheck.py
        - lib/reconbench/procs.py
        - lib/reconbench/scene.py
        - stages/family.py
        - lib/reconbench/families/__init__.py
        - lib/reconbench/families/base.py
        - lib/reconbench/families/runner.py
        - lib/reconbench/training/__init__.py
        - lib/reconbench/training/config.py
        - lib/reconbench/pretrained.py           # the frozen ImageNet backbones (weights pinned by digest)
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
        - lib/reconbench/scene_views.py
        - lib/reconbench/digest.py
        - data/scenes/.benchmark.json            # the scenes of benchmark sources, not `benchmark: false` captures
        - data/poses/.benchmark.json
      params:
        - seed
        - ${key}                                 # the keys it shares with ingest (params.yaml)
        - params/${key}.yaml:                    # what a dataset build reads: not the runs, not eval
            - ${key}.data
            - ${item.data_params}
        - profiles/${profile}.yaml:
            - ${key}
      outs:
        - data/datasets/${key}:
            persist: true

  train:
    foreach: ${family_code}
    do:
      cmd: scripts/python stages/family.py train ${key}
      deps:
        - lib/reconbench/__init__.py
        - lib/reconbench/atomic.py
        - lib/reconbench/config.py
        - lib/reconbench/pipeline.py
        - lib/reconbench/tracking.py
        - lib/reconbench/depcheck.py
        - lib/reconbench/procs.py
        - lib/reconbench/digest.py
        - lib/reconbench/scene.py
        - stages/family.py
        - lib/reconbench/families/__init__.py
        - lib/reconbench/families/base.py
        - lib/reconbench/families/runner.py
        - lib/reconbench/training/__init__.py
        - lib/reconbench/training/config.py
        - lib/reconbench/pretrained.py           # the frozen ImageNet backbones (weights pinned by digest)
        - lib/reconbench/families/${key}/__init__.py
        - lib/reconbench/families/${key}/config.py
        - lib/reconbench/families/${key}/registry.py
        - lib/reconbench/families/${key}/data.py
        - lib/reconbench/families/${key}/models.py
        - lib/reconbench/families/${key}/losses.py
        - lib/reconbench/families/${key}/train.py
        - lib/reconbench/families/${key}/predict.py
        - ${item.model_extra}
        - ${item.train_extra}
        - ${item.train_extra2}
        - lib/reconbench/training/loop.py
        - lib/reconbench/geometry.py
        - ${item.data_extra}
        - lib/reconbench/synthetic/__init__.py      # the family configs embed their generators' configs
        - lib/reconbench/synthetic/ring_scene.py
        - lib/reconbench/synthetic/tabletop.py
        - data/datasets/${key}
      params:
        - seed
        - ${key}                                 # the keys it shares with ingest (params.yaml)
        - params/${key}.yaml:
            - ${key}
        - profiles/${profile}.yaml:
            - ${key}
      outs:
        - data/models/${key}:
            persist: true

  evaluate:
    foreach: ${family_code}
    do:
      cmd: scripts/python stages/family.py evaluate ${key}
      deps:
        - lib/reconbench/__init__.py
        - lib/reconbench/atomic.py
        - lib/reconbench/config.py
        - lib/reconbench/pipeline.py
        - lib/reconbench/tracking.py
        - lib/reconbench/depcheck.py
        - lib/reconbench/procs.py
        - lib/reconbench/digest.py
        - lib/reconbench/scene.py
        - lib/reconbench/scene_views.py
        - stages/family.py
        - lib/reconbench/families/__init__.py
        - lib/reconbench/families/base.py
        - lib/reconbench/families/runner.py
        - lib/reconbench/training/__init__.py
        - lib/reconbench/training/config.py
        - lib/reconbench/pretrained.py           # the frozen ImageNet backbones (weights pinned by digest)
        - lib/reconbench/families/${key}/__init__.py
        - lib/reconbench/families/${key}/config.py
        - lib/reconbench/families/${key}/registry.py
        - lib/reconbench/families/${key}/data.py
        - lib/reconbench/families/${key}/dataset.py
        - lib/reconbench/families/${key}/models.py
        - lib/reconbench/families/${key}/losses.py
        - lib/reconbench/families/${key}/train.py
        - lib/reconbench/families/${key}/predict.py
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
        - data/scenes/.benchmark.json
      params:
        - seed
        - ${key}                                 # the keys it shares with ingest (params.yaml)
        - params/${key}.yaml:
            - ${key}
        - profiles/${profile}.yaml:
            - ${key}
      outs:
        - data/eval/${key}:
            persist: true
      metrics:
        - reports/metrics/${key}.json:
            cache: false
            persist: true

  reconstruct:   # per capture: depth, fused clouds, mesh (reads the trained MVS models; nothing reads it but the report)
    foreach: ${reconstruct_sources}
    do:
      cmd: scripts/python stages/reconstruct.py ${item}
      deps:
        - stages/reconstruct.py
        - lib/reconbench/__init__.py
        - lib/reconbench/atomic.py
        - lib/reconbench/config.py
        - lib/reconbench/pipeline.py
        - lib/reconbench/tracking.py
        - lib/reconbench/depcheck.py
        - lib/reconbench/procs.py
        - lib/reconbench/scene.py
        - lib/reconbench/geometry.py
        - lib/reconbench/reconstruct
        - lib/reconbench/render                   # the novel views' rasterizer (reconstruct/gaussians.py)
        - lib/reconbench/families/__init__.py
        - lib/reconbench/families/base.py
        - lib/reconbench/families/runner.py
        - lib/reconbench/families/mvs/__init__.py
        - lib/reconbench/families/mvs/config.py
        - lib/reconbench/families/mvs/registry.py
        - lib/reconbench/families/mvs/data.py
        - lib/reconbench/families/mvs/dataset.py
        - lib/reconbench/families/mvs/fusion.py
        - lib/reconbench/families/mvs/models.py
        - lib/reconbench/families/mvs/predict.py
        - lib/reconbench/families/mvs/modules.py
        - lib/reconbench/families/mvs/plane_sweep.py
        - lib/reconbench/families/mono_depth/__init__.py     # the monocular fallback (reconstruct/mono.py)
        - lib/reconbench/families/mono_depth/config.py
        - lib/reconbench/families/mono_depth/registry.py
        - lib/reconbench/families/mono_depth/data.py
        - lib/reconbench/families/mono_depth/models.py
        - lib/reconbench/families/mono_depth/grid_lstm.py
        - lib/reconbench/families/mono_depth/predict.py
        - lib/reconbench/synthetic/room.py          # (the mono_depth config embeds the room generator's)
        - lib/reconbench/families/volumetric/__init__.py     # the completion of point-cloud trees (reconstruct/trees.py)
        - lib/reconbench/families/volumetric/config.py
        - lib/reconbench/families/volumetric/registry.py
        - lib/reconbench/families/volumetric/data.py
        - lib/reconbench/families/volumetric/dataset.py
        - lib/reconbench/families/volumetric/models.py
        - lib/reconbench/families/volumetric/predict.py
        - lib/reconbench/families/volumetric/evaluate.py
        - lib/reconbench/families/volumetric/losses.py
        - lib/reconbench/families/volumetric/train.py
        - lib/reconbench/metrics/voxels.py
        - lib/reconbench/metrics/images.py          # PSNR / SSIM of the splat-family held-out check
        - lib/reconbench/synthetic/trees.py
        - lib/reconbench/families/splat/__init__.py          # novel views from the splat family (reconstruct/splat_views.py)
        - lib/reconbench/families/splat/config.py
        - lib/reconbench/families/splat/registry.py
        - lib/reconbench/families/splat/models.py
        - lib/reconbench/families/splat/data.py
        - lib/reconbench/families/splat/dataset.py
        - lib/reconbench/families/splat/nets
        - lib/reconbench/pretrained.py
        - lib/reconbench/metrics/__init__.py
        - lib/reconbench/metrics/poses.py
        - lib/reconbench/synthetic/__init__.py
        - lib/reconbench/synthetic/ring_scene.py
        - lib/reconbench/synthetic/tabletop.py
        - lib/reconbench/training/__init__.py
        - lib/reconbench/training/config.py
        - lib/reconbench/scene_views.py
        - lib/reconbench/digest.py
        - data/scenes/.source.${item}.json       # this capture's scenes only (reconbench/scene_views.py)
        - data/poses/.source.${item}.json
        - data/models/mvs
        - data/models/mono_depth
        - data/models/volumetric
        - reports/metrics/volumetric.json           # which run completes real scans best, at which threshold
        - data/models/splat
        - data/datasets/splat/train.npz             # the training scenes' camera spacing sets a capture's scale
      params:
        - reconstruct
        - profiles/${profile}.yaml:
            - reconstruct
      outs:
        - data/reconstructions/${item}:
            persist: true

  report:
    cmd: scripts/python stages/report.py
    deps:
      - stages/report.py
      - lib/reconbench/__init__.py
      - lib/reconbench/atomic.py
      - lib/reconbench/config.py
      - lib/reconbench/pipeline.py
      - lib/reconbench/tracking.py
      - lib/reconbench/depcheck.py
      - lib/reconbench/procs.py
      - lib/reconbench/scene.py
      - lib/reconbench/geometry.py
      - lib/reconbench/report
      - lib/reconbench/tables.py
      - lib/reconbench/budget.py                 # the profile's time shares ("Where the time goes"; the stage
                                                 # times themselves are MLflow run metadata, not a dep)
      - lib/reconbench/published_extra.yaml      # the seeds' tables the shared file lacks
      # the family sections read only their metrics and evaluate's outputs (evaluate writes what they need,
      # such as learning rates and curve hashes), so an edit of a family's evaluation code reaches the
      # report through its metrics; tests/test_report_deps.py checks that no section imports it
      - lib/reconbench/families/__init__.py
      - lib/reconbench/families/volumetric/__init__.py
      - lib/reconbench/families/volumetric/report.py
      - lib/reconbench/families/volumetric/figures.py   # the figure names and study labels
      - lib/reconbench/families/mvs/__init__.py
      - lib/reconbench/families/mvs/report.py
      - lib/reconbench/families/mono_depth/__init__.py
      - lib/reconbench/families/mono_depth/report.py
      - lib/reconbench/families/splat/__init__.py
      - lib/reconbench/families/splat/report.py
      - lib/reconbench/metrics/__init__.py
      - lib/reconbench/metrics/curves.py           # where a budget curve crosses the baseline
      - lib/reconbench/metrics/stats.py            # bootstrap intervals (mono_depth)
      - lib/reconbench/metrics/poses.py            # the poses section
      - lib/reconbench/poses
      - ../shared/reference/published.yaml       # the seeds' published numbers (labelled reference rows)
      - benchmarks/results/mvs_steps            # the measured training-budget curves (benchmarks/bench_mvs_steps.py)
      - benchmarks/results/mvs_memory_d         # memory against D (benchmarks/bench_mvs_memory_d.py)
      - benchmarks/results/mvs_schedule         # schedule study and ablations (bench_mvs_steps.py --tag, mvs_refine_ablation.py)
      - data/scenes/.contents.json              # the Scenes table
      - data/poses
      - reports/metrics/poses.json
      - lib/reconbench/reconstruct              # the "Your captures" lines (one per vars.reconstruct_sources)
      - lib/reconbench/scene_views.py           # (reconstruct/run.py reads a capture's digest view)
      - lib/reconbench/digest.py
      - data/reconstructions/fountain_p11/manifest.json
      - data/reconstructions/herzjesu_p8/manifest.json
      - data/reconstructions/temple_sparse_ring/manifest.json
      - data/reconstructions/sacre_coeur/manifest.json
      - data/reconstructions/rgbd_real/manifest.json
      - data/reconstructions/trees_real/manifest.json
      - data/eval/volumetric
      - reports/metrics/volumetric.json
      - data/eval/mvs
      - reports/metrics/mvs.json
      - data/eval/mono_depth
      - reports/metrics/mono_depth.json
      - benchmarks/results/mono_depth.json      # the cost benchmark (benchmarks/bench_mono_depth.py)
      - data/eval/splat
      - reports/metrics/splat.json
      - benchmarks/results/render.json           # rasterizer figures (benchmarks/bench_render.py)
    params:                                     # the families reach the report through their metrics
      - profile
      - seed
      - families
    outs:
      - reports/index.html
      - reports/report.md
      - reports/figures:
          persist: true

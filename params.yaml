# reconbench parameters. Base values below and in `params/<family>.yaml` (each model family's section) are
# the `default` profile (CPU-sized: the whole pipeline within 45 minutes on 2 cores, `--jobs 2`); reconbench.config
# merges them. `profiles/<name>.yaml` holds a profile's overrides, merged recursively into
# the base sections (lists replace whole lists); switch with `reconbench run --profile tiny|default|large`
# (rewrites the `profile:` line). Every profile lists every section (possibly `{}`) because each DVC
# stage tracks `profiles/${profile}.yaml: <its section>`.
profile: default
seed: 0                   # feeds every generator: the same params give the same bytes
# model families run by dataset@/train@/evaluate@ (registry: lib/reconbench/families/__init__.py)
families: [volumetric, mvs, splat, mono_depth]

ingest:
  max_image_size: 1600    # long side in px; larger images (Strecha 3072x2048) are downscaled, K scaled to match
  png_compress_level: 3
  # Source paths are relative to the repo root. The real sets are optional: a missing folder is
  # skipped with one log line, so the pipeline also runs on a machine without ../shared.
  sources:
    - {name: ring, kind: synthetic_ring, options: {n_views: 24, width: 640, height: 480}}
    - {name: fountain_p11, kind: strecha, path: ../shared/data/strecha_fountain-P11, optional: true}
    - {name: herzjesu_p8, kind: strecha, path: ../shared/data/strecha_Herz-Jesus-P8, optional: true}
    - {name: temple_sparse_ring, kind: middlebury_mvs, path: ../shared/data/middlebury_mvs/templeSparseRing, optional: true}
    - {name: cones, kind: middlebury_stereo, path: ../shared/data/middlebury_stereo/cones, optional: true}
    - {name: rgbd_real, kind: rgbd, path: ../shared/data/rgbd_real, optional: true}
    - {name: osd_tabletop, kind: rgbd, path: ../shared/data/rgbd_osd_tabletop, optional: true,
       options: {provenance: "mOSD learn split (Richtsfeld et al., IROS 2012), via PointCloudLibrary/data"}}
    - {name: nyu_frames, kind: rgbd, path: ../shared/data/rgbd_nyu_frames, optional: true,
       options: {provenance: "NYU Depth v2 (Silberman et al., ECCV 2012), via Metric3D's demo data"}}
    - {name: sacre_coeur, kind: images, path: ../shared/data/sacre_coeur_unposed/mapping, optional: true,
       options: {provenance: "Image Matching Challenge 2021 / YFCC100M, via hloc"}}
    - {name: trees_real, kind: pointcloud, path: ../shared/data/tree_pointclouds_real, optional: true,
       options: {provenance: "AdTree laser scans (Du et al., Remote Sensing 2019)"}}
    # procedural DTU-like tabletops for the mvs family (seed 002); `mvs.tabletop` aliases these options
    - {name: tabletop, kind: synthetic_tabletop, options: &mvs_tabletop {n_scenes: 10, views: 30, width: 128,
       height: 96, fov_deg: 50.0, radius: 0.75, elevation_deg: [25.0, 60.0], table_size: 1.2, objects: [4, 7],
       plain_share: 0.25, supersample: 2, seed: 0}}
    # synthetic trees for the volumetric family (seed 003); `volumetric.trees/render` alias these
    - name: trees
      kind: synthetic_trees
      options:
        trees: &vol_trees
          n_trees: 150
          species: [olive, maple, walnut, pine, linden]
          flushes: [3, 7]
          prune_height: 0.4
          scale: 0.6
          bark_sides: 6
          leaf_density: 1.0
          max_segments: 2500
          seed_offset: 0
        render: &vol_render
          n_views: 24
          view_step_deg: 15.0
          distance: 1.5
          fov_deg: 90.0
          image_size: 128
          light: [0.4, -0.6, 0.7]

poses:
  matcher: auto                 # exhaustive up to exhaustive_max_images, sequential above
  exhaustive_max_images: 60
  sequential_overlap: 10
  camera_model: SIMPLE_RADIAL
  camera_mode: single
  intrinsics_prior: fixed       # ground-truth or user-calibrated K held fixed; EXIF focal is a refined prior; "none" = plain SfM
  final_ba: true                # self-calibrated models: a last global BA of the shared intrinsics, principal point included
  uncalibrated: true            # GT scenes are also scored by a run that does not see GT K (poses.json "uncalibrated")
  rescue: true                  # a scene leaving views unregistered is rerun with a lower SIFT threshold, guided matching, affine + DSP SIFT on denoised copies
  gate_max_epipolar_px: 2.0     # pose gate: a view is dropped when its verified pairs disagree with its pose (0 = off)
  failed_scene_policy: continue # a scene below min_registered_ratio is marked failed, its poses kept in partial/; "fail" stops the stage
  min_registered_ratio: 0.5     # a GT scene registering a smaller share of its views is failed
  min_images: 3
  abs_pose_min_num_inliers: 15  # COLMAP's 30 leaves templeSparseRing views unregistered
  num_threads: -1
  seed: 0
  sift:
    max_image_size: 1600
    max_num_features: 8192

# The model families' sections are in params/<family>.yaml. Here: only the keys a family shares with
# an ingest source above (one definition, YAML anchor; an anchor cannot cross files).
volumetric:
  trees: *vol_trees     # = the ingest source `trees` (one definition, YAML anchor)
  render: *vol_render
mvs:
  tabletop: *mvs_tabletop   # = the ingest source `tabletop` (one definition, YAML anchor)
mono_depth: {}
splat: {}

# per-capture products (`reconstruct@<source>`, sources in dvc.yaml vars.reconstruct_sources; fields:
# lib/reconbench/reconstruct/config.py): depth maps at this long side, fused clouds, a Poisson mesh
reconstruct:
  long_side: 320
  num_depth: 48
  poisson_depth: 8

flow:
  retries: 1              # a failed DVC stage is retried this many times by the Prefect flow
  retry_delay_s: 10
  cron: "0 3 * * *"       # schedule of `reconbench serve`
  deployment: reconbench-nightly
  # more than one machine (`reconbench deploy --pool NAME`, README "On more than one machine"):
  pool_deployment: reconbench-pool   # the pool pipeline deployment's name
  pipeline_queue: default            # work queue of the pipeline and of the chains not listed below
  queues: {}                         # family -> work queue, e.g. {mvs: gpu}: workers started with --queue gpu

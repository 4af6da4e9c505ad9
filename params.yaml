# reconbench parameters. Base values below are the `default` profile (CPU-sized: the whole pipeline in
# about 45 minutes on 2 cores). `profiles.<name>` holds overrides merged recursively into the base
# sections (lists replace whole lists); switch with `reconbench run --profile tiny|default|large`
# (rewrites the `profile:` line). Every profile lists every section (possibly `{}`) because each DVC
# stage tracks `profiles.<name>.<its section>`.
profile: default
seed: 0                   # feeds every generator: the same params give the same bytes
# model families run by dataset@/train@/evaluate@ (registry: lib/reconbench/families/__init__.py)
families: []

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
    - {name: sacre_coeur, kind: images, path: ../shared/data/sacre_coeur_unposed/mapping, optional: true,
       options: {provenance: "Image Matching Challenge 2021 / YFCC100M, via hloc"}}
    - {name: trees_real, kind: pointcloud, path: ../shared/data/tree_pointclouds_real, optional: true,
       options: {provenance: "AdTree laser scans (Du et al., Remote Sensing 2019)"}}

poses:
  matcher: auto                 # exhaustive up to exhaustive_max_images, sequential above
  exhaustive_max_images: 60
  sequential_overlap: 10
  camera_model: SIMPLE_RADIAL
  camera_mode: single
  intrinsics_prior: fixed       # ground-truth (calibrated) K held fixed; EXIF focal is a refined prior; "none" = plain SfM
  min_registered_ratio: 0.5     # the stage fails if registered/total views over GT scenes falls below this
  min_images: 3
  abs_pose_min_num_inliers: 15  # COLMAP's 30 leaves 3 templeSparseRing views unregistered
  num_threads: -1
  seed: 0
  sift:
    max_image_size: 1600
    max_num_features: 8192

flow:
  retries: 1              # a failed DVC stage is retried this many times by the Prefect flow
  retry_delay_s: 10
  cron: "0 3 * * *"       # schedule of `reconbench serve`
  deployment: reconbench-nightly

profiles:
  default:
    ingest: {}
    poses: {}
  tiny:
    ingest:
      max_image_size: 640
      sources:
        - {name: ring, kind: synthetic_ring, options: {n_views: 24, width: 320, height: 240}}  # 15 deg steps: SIFT needs them
    poses:
      sift: {max_image_size: 640, max_num_features: 2048}
  large:
    ingest:
      max_image_size: 3072      # Strecha at full resolution
      sources:
        - {name: ring, kind: synthetic_ring, options: {n_views: 48, width: 1280, height: 960}}
        - {name: fountain_p11, kind: strecha, path: ../shared/data/strecha_fountain-P11, optional: true}
        - {name: herzjesu_p8, kind: strecha, path: ../shared/data/strecha_Herz-Jesus-P8, optional: true}
        - {name: temple_sparse_ring, kind: middlebury_mvs, path: ../shared/data/middlebury_mvs/templeSparseRing, optional: true}
        - {name: cones, kind: middlebury_stereo, path: ../shared/data/middlebury_stereo/cones, optional: true}
        - {name: rgbd_real, kind: rgbd, path: ../shared/data/rgbd_real, optional: true}
        - {name: sacre_coeur, kind: images, path: ../shared/data/sacre_coeur_unposed/mapping, optional: true,
           options: {provenance: "Image Matching Challenge 2021 / YFCC100M, via hloc"}}
        - {name: trees_real, kind: pointcloud, path: ../shared/data/tree_pointclouds_real, optional: true,
           options: {provenance: "AdTree laser scans (Du et al., Remote Sensing 2019)"}}
    poses:
      exhaustive_max_images: 150
      sequential_overlap: 20
      sift: {max_image_size: 3200, max_num_features: 16384}

# reconbench parameters. Base values below are the `default` profile (CPU-sized: the whole pipeline in
# about 45 minutes on 2 cores). `profiles/<name>.yaml` holds a profile's overrides, merged recursively into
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
  rescue: true                  # a scene leaving views unregistered is rerun with a lower SIFT threshold + guided matching
  min_registered_ratio: 0.5     # the stage fails if any GT scene registers a smaller share of its views
  min_images: 3
  abs_pose_min_num_inliers: 15  # COLMAP's 30 leaves 3 templeSparseRing views unregistered
  num_threads: -1
  seed: 0
  sift:
    max_image_size: 1600
    max_num_features: 8192

volumetric:
  trees: *vol_trees     # = the ingest source `trees` (one definition, YAML anchor)
  render: *vol_render
  data:
    grid: 32
    grid_extent: 0.66
    views_per_tree: 6
    d2d_input: rgb
    d3d_input: leafy
    target: skeleton
    splits: {train: 0.7, val: 0.15, test: 0.15}
    n_points: 1000
    image_size: 64
    depth_size: 160
    shard_size: 256
    export_binvox: false
    # scan-like D3D inputs (simulated laser scans; ranges drawn per sample; measured on the real scans, README)
    scan:
      enabled: true
      positions: [2, 4]
      distance: [1.2, 2.0]
      height: [0.05, 0.35]
      angular_step_deg: 0.1
      points: [7000, 29000]
      noise: [0.0, 0.002]
      leaf_keep: [0.0, 1.0]
      hpr_factor: 100.0
  # M3D-S + WBCE is the main run and gets the largest share of the training budget; the study runs
  # (losses, variants, M2D) share a smaller equal budget, so they are fair among themselves.
  models:
    m3d_s_wbce:
      model: m3d_s
      loss: wbce
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      loss_options: {weight_power: 0.5}
      train: {steps: 100, batch_size: 8, lr: 0.002, checkpoint_every: 50, val_every: 25, log_every: 10}
    m3d_s_scan_wbce:          # the same run on the scan-like inputs (sim-to-real)
      model: m3d_s
      loss: wbce
      input: scan
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      loss_options: {weight_power: 0.5}
      train: {steps: 100, batch_size: 8, lr: 0.002, checkpoint_every: 50, val_every: 50, log_every: 10}
    m3d_s_bce:
      model: m3d_s
      loss: bce
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      train: {steps: 100, batch_size: 8, lr: 0.002, checkpoint_every: 50, val_every: 50, log_every: 10}
    m3d_s_f1:
      model: m3d_s
      loss: f1
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      train: {steps: 100, batch_size: 8, lr: 0.002, checkpoint_every: 50, val_every: 50, log_every: 10}
    m3d_s_hybrid:
      model: m3d_s
      loss: hybrid
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      loss_options: {weight_power: 0.5, f1_weight: 1.0}
      train: {steps: 100, batch_size: 8, lr: 0.002, checkpoint_every: 50, val_every: 50, log_every: 10}
    m3d_ns_wbce:
      model: m3d_ns
      loss: wbce
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      loss_options: {weight_power: 0.5}
      train: {steps: 100, batch_size: 8, lr: 0.002, checkpoint_every: 50, val_every: 25, log_every: 10}
    m3d_d_wbce:
      model: m3d_d
      loss: wbce
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
        deep_extra_levels: 1
        deep_extra_convs: 1
      loss_options: {weight_power: 0.5}
      train: {steps: 100, batch_size: 8, lr: 0.002, checkpoint_every: 50, val_every: 25, log_every: 10}
    m2d_voxel_leafy:
      model: m2d_voxel
      loss: wbce
      image: leafy
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
      loss_options: {weight_power: 0.5}
      train: {steps: 100, batch_size: 8, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
    m2d_voxel_leafy_bce:      # study 1 of the seed trains M2D with BCE too
      model: m2d_voxel
      loss: bce
      image: leafy
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
      train: {steps: 100, batch_size: 8, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
    m2d_voxel_leafless:
      model: m2d_voxel
      loss: wbce
      image: leafless
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
      loss_options: {weight_power: 0.5}
      train: {steps: 100, batch_size: 8, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
    m2d_points:
      model: m2d_points
      loss: chamfer
      image: leafless
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
      train: {steps: 100, batch_size: 8, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
    m2d_points_emd:           # the seed's section 5.1 loss study: Chamfer vs EMD vs density-aware Chamfer
      model: m2d_points
      loss: emd
      image: leafless
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
      train: {steps: 100, batch_size: 8, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
    m2d_points_dcd:
      model: m2d_points
      loss: dcd
      image: leafless
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
      # alpha 10 (the eval metric uses 40): at 40 the untrained decoder's points are so far from the tree that
      # exp(-alpha d) vanishes; measured on the tiny fixture, 100 steps at 40 only took DCD@40 from 0.98 to
      # 0.82, 30 steps at 10 reached 0.83
      loss_options: {dcd_alpha: 10.0}
      train: {steps: 100, batch_size: 8, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
    m2d_mesh:
      model: m2d_mesh
      loss: chamfer
      image: leafless
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
        n_vertices_subdiv: 2
        template_radius: 0.3
      loss_options: {mesh_edge_weight: 0.1}
      train: {steps: 100, batch_size: 8, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
  eval:
    thresholds: [0.3, 0.4, 0.5, 0.55]
    sweep: [0.05, 0.95, 0.025]
    fscore_tau: 0.02
    emd_points: 500
    dcd_alpha: 40.0         # density-aware Chamfer metric (Wu et al. 2021), plain distances in grid-cube units
    n_figure_trees: 4
    batch_size: 16
    real_trees: {enabled: true, source: trees_real, runs: [m3d_s_wbce, m3d_s_scan_wbce]}

mvs:
  tabletop: *mvs_tabletop   # = the ingest source `tabletop` (one definition, YAML anchor)
  data:
    n_src: 2
    height: 96
    width: 128
    size_multiple: 32
    depth_margin: 0.05
    depth_percentiles: [1.0, 99.0]
    val_scenes: 1
    test_scenes: 2
    neighbors: 6
    real_scenes: [fountain_p11, herzjesu_p8, temple_sparse_ring]
    real_long_side: 256
    stereo_scenes: [cones]
    stereo_width: 224
    poses_source: gt
    max_triangulated: 20000
    view_selection: {theta0_deg: 5.0, sigma1_deg: 1.0, sigma2_deg: 10.0, min_score: 0.001, sparse_points: 3000}
  # plane_sweep is the classical baseline (no learning); the learned runs train through the shared loop
  models:
    plane_sweep:
      model: plane_sweep
      options: {num_depth: 48, window: 5, best_k: 0, temperature: 0.1, min_texture: 0.01}
    mvsnet:
      model: mvsnet
      train: {steps: 2500, batch_size: 2, lr: 0.001, lr_schedule: cosine, grad_clip: 1.0, checkpoint_every: 250, val_every: 500,
        log_every: 10, seed: 0, threads: 0}
      options: {num_depth: 48, feat_base: 8, feat_out: 16, reg_base: 8, refine: true, refine_channels: 16}
    rmvsnet:
      model: rmvsnet
      train: {steps: 300, batch_size: 2, lr: 0.001, lr_schedule: cosine, grad_clip: 1.0, checkpoint_every: 100, val_every: 150,
        log_every: 10, seed: 0, threads: 0}
      options:
        num_depth: 48
        feat_base: 8
        feat_out: 16
        gru_channels: [16, 4, 2]
        refine: learned
        refine_channels: 16
        refine_weight: 1.0
        subhypothesis_window: 1
        label: two_hot
    # R-MVSNet as published (registry.RMVSNetOptions.paper): the 2D U-Net features, a 2D conv before the
    # GRUs, the negated cost, one-hot cross-entropy, plain winner-take-all, variational refinement at test
    # time; hypotheses uniform in depth as the paper on DTU. Same steps as the variant above.
    rmvsnet_paper:
      model: rmvsnet
      train: {steps: 300, batch_size: 2, lr: 0.001, lr_schedule: cosine, grad_clip: 1.0, checkpoint_every: 100, val_every: 150,
        log_every: 10, seed: 0, threads: 0}
      options:
        num_depth: 48
        feat_base: 8
        feat_out: 16
        gru_channels: [16, 4, 2]
        features: unet
        pre_conv: true
        negate_cost: true
        sampling: depth
        refine: variational
        subhypothesis_window: 0
        label: nearest
        variational_iters: 10
    casmvsnet:
      model: casmvsnet
      train: {steps: 500, batch_size: 2, lr: 0.001, lr_schedule: cosine, grad_clip: 1.0, checkpoint_every: 100, val_every: 250,
        log_every: 10, seed: 0, threads: 0}
      options:
        num_depth: 48
        hypotheses: [16, 8, 4]
        interval_ratios: [3.0, 1.5, 0.75]
        feat_base: 8
        reg_base: 8
        stage_weights: [0.5, 1.0, 2.0]
  fusion:
    {min_consistent: 2, reproj_px: 1.0, rel_depth: 0.01, min_confidence: 0.3, neighbors: 6}
  eval:
    spacing: 0.002        # DTU procedure: the fused cloud thinned greedily by this radius, the GT as is
    thinning: radius      # radius (DTUeval-python) | grid (both clouds to one point per spacing-sized cell)
    outlier_cut: 0.05     # ~10 pixel footprints at 128 x 96 (DTU's 20 mm is ~100 at its resolution); see the README
    cut_sensitivity: [0.02, 0.1]   # also scored at these cuts: the report's "outlier cut" table
    fscore_tau: 0.005
    depth_thresholds: [0.002, 0.004, 0.008]
    gt_points: 600000
    gt_visibility_tol: 0.01
    batch_size: 4
    figure_views: 3
    real_spacing_px: 1.0
    real_outlier_px: 10.0
    real_tau_px: 2.0
    bench_runs: 3
    bench_height: 192
    bench_width: 256
    bench_threads: 1
    render_scale: 2.0

mono_depth:
  # procedural indoor rooms, rendered by dataset@mono_depth (RoomConfig, lib/reconbench/synthetic/room.py)
  # 64 rooms (8 test): with 8 (5 training rooms) the depth models barely beat the constant baseline
  rooms: {n_scenes: 64, views: 6, width: 128, height: 96, fov_deg: 58.0, room_size: [3.0, 7.0], room_height: [2.2, 3.1],
    pitch_deg: [-10.0, 25.0],
    furniture: [3, 8], lights: [1, 3], supersample: 2, seed: 0}
  data: {height: 48, width: 64, room_test: 8, room_val: 1, tabletop_kind: synthetic_tabletop, tabletop_test: 2,
    tabletop_val: 1, train_kinds: [synthetic_ring], real_kind: rgbd, min_valid_share: 0.05, max_depth: 10.0,
    color_jitter: 0.4}
  digits: {test_fraction: 0.2, seed: 0, max_shift: -1}     # -1: the seed's 0-4 px on 28 px, scaled (1 px)
  addition: {digits: 15, n_test: 100, seed: 0}
  # digits: the seed's 3-LSTM (4 sequential corner layers) and its ablations; depth: Grid LSTM vs Eigen CNN
  models:
    grid_lstm_digits:
      model: grid_lstm_digits
      train: {steps: 1200, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 400, val_every: 1200, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: false, cell_output: paper}, patch: 2, width: 512}
    grid_lstm_digits_priority:
      model: grid_lstm_digits
      train: {steps: 1200, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 400, val_every: 1200, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: true, cell_output: paper}, patch: 2, width: 512}
    grid_lstm_digits_parallel:      # 4 corner scans side by side in one layer (the same 4 scans as sequential)
      model: grid_lstm_digits
      train: {steps: 1200, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 400, val_every: 1200, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 1, directions: 4, multidir: parallel, priority: false, cell_output: paper}, patch: 2, width: 512}
    grid_lstm_digits_dir1:
      model: grid_lstm_digits
      train: {steps: 1200, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 400, val_every: 1200, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 1, multidir: sequential, priority: false, cell_output: paper}, patch: 2, width: 512}
    grid_lstm_digits_dir2:
      model: grid_lstm_digits
      train: {steps: 1200, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 400, val_every: 1200, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 2, multidir: sequential, priority: false, cell_output: paper}, patch: 2, width: 512}
    lenet:
      model: lenet
      train: {steps: 1200, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 400, val_every: 1200, log_every: 10, seed: 0, threads: 1}
      options: {channels: [16, 32], width: 128}
    grid_lstm_addition:
      model: grid_lstm_addition
      train: {steps: 600, batch_size: 32, lr: 0.002, lr_schedule: cosine, checkpoint_every: 300, val_every: 600, log_every: 10, seed: 0, threads: 1}
      options: {hidden: 64, layers: 2, tie_depth: true, cell_output: paper}
    stacked_lstm:
      model: stacked_lstm
      train: {steps: 600, batch_size: 32, lr: 0.002, lr_schedule: cosine, checkpoint_every: 300, val_every: 600, log_every: 10, seed: 0, threads: 1}
      options: {hidden: 64, layers: 2}
    grid_lstm_depth:
      model: grid_lstm_depth
      loss: si_log
      train: {steps: 1000, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 250, val_every: 250, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: false, cell_output: paper}, patch: 4, refine_channels: 8}
    eigen:
      model: eigen
      loss: si_log
      train: {steps: 1000, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 250, val_every: 250, log_every: 10, seed: 0, threads: 1}
      options: {coarse_channels: [16, 32, 32], coarse_fc: 48, fine_channels: 32}
    # the same two depth models at training seeds 1 and 2: the one NYU frame's AbsRel moved between 0.18 and
    # 0.34 across small changes of the training data, so the report's depth verdicts use the mean over seeds
    grid_lstm_depth_seed1:
      model: grid_lstm_depth
      loss: si_log
      train: {steps: 1000, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 250, val_every: 250, log_every: 10, seed: 1, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: false, cell_output: paper}, patch: 4, refine_channels: 8}
    eigen_seed1:
      model: eigen
      loss: si_log
      train: {steps: 1000, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 250, val_every: 250, log_every: 10, seed: 1, threads: 1}
      options: {coarse_channels: [16, 32, 32], coarse_fc: 48, fine_channels: 32}
    grid_lstm_depth_seed2:
      model: grid_lstm_depth
      loss: si_log
      train: {steps: 1000, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 250, val_every: 250, log_every: 10, seed: 2, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: false, cell_output: paper}, patch: 4, refine_channels: 8}
    eigen_seed2:
      model: eigen
      loss: si_log
      train: {steps: 1000, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 250, val_every: 250, log_every: 10, seed: 2, threads: 1}
      options: {coarse_channels: [16, 32, 32], coarse_fc: 48, fine_channels: 32}
  eval: {min_depth: 0.05, max_depth: 10.0, bench_batch: 16, bench_runs: 3, bench_threads: 1, figure_views: 3}
splat:
  # feed-forward Gaussian splatting (seed 004) on the tabletop scenes of the ingest source `tabletop`
  # (their class / instance masks); real scenes are evaluated only (cross-dataset)
  data: {image_size: 64, val_scenes: 1, test_scenes: 2, real_scenes: [fountain_p11, temple_sparse_ring], poses_source: gt}
  # order matters: the teacher trains first; the teacher branch (frozen backbone, trains decoder, heads and
  # H_reg) next; the three students start from it with H_reg frozen and equal budgets (Table 8)
  models:
    teacher:
      model: teacher2d
      train: {steps: 150, batch_size: 8, lr: 0.001, lr_schedule: cosine, checkpoint_every: 50, val_every: 150,
        log_every: 10, seed: 0, threads: 0}
      options: {dim: 128, depth: 6, heads: 4, decoder_width: 32, depth_weight: 1.0}
    teacher_branch:
      model: splatnet
      # 300 steps: at 120 the students' PSNR (16.1 dB at 2 views) was below the trivial mean-colour baseline's
      # (16.75 dB), though their SSIM, depth and mIoU were above it; the family's share had ~4.6 min to spare
      train: &splat_train {steps: 300, batch_size: 1, lr: 0.0005, lr_schedule: cosine, grad_clip: 1.0,
        checkpoint_every: 100, val_every: 300, log_every: 10, seed: 0, threads: 0}
      options: &splat_opts {mode: frozen, rank: 8, teacher: teacher, init_from: "", freeze_reg_head: false, window: 4,
        intra_layers: 2, n_local: 2, decoder_width: 32, sem_dim: 8, ins_dim: 8, reg_dim: 32, gaussian_stride: 2,
        scale_max: 0.06, depth_min: 0.2, depth_max: 1.5, context: 2, targets: 2, tile_size: 8}
    frozen:
      model: splatnet
      train: *splat_train
      options: {<<: *splat_opts, mode: frozen, init_from: teacher_branch, freeze_reg_head: true}
    full:
      model: splatnet
      train: *splat_train
      options: {<<: *splat_opts, mode: full, init_from: teacher_branch, freeze_reg_head: true}
    lora:
      model: splatnet
      train: *splat_train
      options: {<<: *splat_opts, mode: lora, init_from: teacher_branch, freeze_reg_head: true}
    per_scene_opt:
      model: per_scene
      options: {steps: 50, lr: 0.01, stride: 2, scale: 0.01, opacity: 0.5, w_dssim: 0.2, w_sem: 0.2, tile_size: 8}
  eval: {views: [2, 4, 8], targets: 2, episodes: 2, probe_steps: 150, probe_lr: 0.05, seed: 0}

flow:
  retries: 1              # a failed DVC stage is retried this many times by the Prefect flow
  retry_delay_s: 10
  cron: "0 3 * * *"       # schedule of `reconbench serve`
  deployment: reconbench-nightly
  # more than one machine (`reconbench deploy --pool NAME`, README "On more than one machine"):
  pool_deployment: reconbench-pool   # the pool pipeline deployment's name
  pipeline_queue: default            # work queue of the pipeline and of the chains not listed below
  queues: {}                         # family -> work queue, e.g. {mvs: gpu}: workers started with --queue gpu

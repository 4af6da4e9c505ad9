# The `tiny` profile: overrides of params.yaml for the tests (seconds per stage). Merged recursively into
# the base sections (lists replace whole lists). Every section is listed: each DVC stage tracks its own.
ingest:
  max_image_size: 640
  sources:
    - {name: ring, kind: synthetic_ring, options: {n_views: 24, width: 320, height: 240}}  # 15 deg steps: SIFT needs them
    - {name: tabletop, kind: synthetic_tabletop, options: &tiny_tabletop {n_scenes: 3, views: 8, width: 64,
       height: 48, supersample: 1}}
    - {name: trees, kind: synthetic_trees, options: {trees: &tiny_trees {n_trees: 6, flushes: [3, 4]},
       render: &tiny_render {n_views: 8, view_step_deg: 45.0, image_size: 64}}}
    - {name: trees_real, kind: pointcloud, path: ../shared/data/tree_pointclouds_real, optional: true,
       options: {provenance: "AdTree laser scans (Du et al., Remote Sensing 2019)"}}
poses:
  sift: {max_image_size: 640, max_num_features: 2048}
volumetric:
  trees: *tiny_trees
  render: *tiny_render
  data: {grid: 16, views_per_tree: 2, depth_size: 80, image_size: 32, n_points: 128, shard_size: 64,
         scan: {points: [2000, 6000], angular_step_deg: 0.2}}
  models:
    m3d_s_wbce:
      options:
        widths: [16, 16]
        convs_per_level: 1
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m3d_s_scan_wbce:
      options:
        widths: [16, 16]
        convs_per_level: 1
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m3d_s_bce:
      options:
        widths: [16, 16]
        convs_per_level: 1
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m3d_s_f1:
      options:
        widths: [16, 16]
        convs_per_level: 1
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m3d_s_hybrid:
      options:
        widths: [16, 16]
        convs_per_level: 1
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m3d_ns_wbce:
      options:
        widths: [16, 16]
        convs_per_level: 1
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m3d_d_wbce:
      options:
        widths: [16, 16]
        convs_per_level: 1
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m2d_voxel_leafy:
      options:
        base_width: 16
        latent: 64
        hidden: [64]
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m2d_voxel_leafy_bce:
      options:
        base_width: 16
        latent: 64
        hidden: [64]
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m2d_voxel_leafless:
      options:
        base_width: 16
        latent: 64
        hidden: [64]
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m2d_points:
      options:
        base_width: 16
        latent: 64
        hidden: [64]
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m2d_points_emd:
      options:
        base_width: 16
        latent: 64
        hidden: [64]
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m2d_points_dcd:
      options:
        base_width: 16
        latent: 64
        hidden: [64]
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
    m2d_mesh:
      options:
        base_width: 16
        latent: 64
        hidden: [64]
        n_vertices_subdiv: 1
      train: {steps: 2, batch_size: 2, checkpoint_every: 2, val_every: 2, log_every: 1}
  eval:
    sweep: [0.1, 0.9, 0.1]
    emd_points: 64
    n_figure_trees: 2
    batch_size: 4
mvs:
  tabletop: *tiny_tabletop
  data:
    height: 48
    width: 64
    size_multiple: 16
    real_scenes: []
    stereo_width: 64
    neighbors: 4
    test_scenes: 1      # 3 tiny tabletops: 1 train, 1 val, 1 test
  eval: {gt_points: 50000, figure_views: 1, bench_runs: 1, bench_height: 48, bench_width: 64, batch_size: 2}
  models:
    plane_sweep:
      options: {num_depth: 16}
    mvsnet:
      train: {steps: 4, batch_size: 1, checkpoint_every: 2, val_every: 4, log_every: 1}
      options: {num_depth: 16, feat_base: 4, feat_out: 8, reg_base: 4, refine_channels: 8}
    rmvsnet:
      train: {steps: 4, batch_size: 1, checkpoint_every: 2, val_every: 4, log_every: 1}
      options:
        num_depth: 16
        feat_base: 4
        feat_out: 8
        gru_channels: [8, 4, 2]
        refine_channels: 8
    rmvsnet_paper:
      train: {steps: 4, batch_size: 1, checkpoint_every: 2, val_every: 4, log_every: 1}
      options: {num_depth: 16, feat_base: 4, feat_out: 8, gru_channels: [8, 4, 2], variational_iters: 3}
    casmvsnet:
      train: {steps: 4, batch_size: 1, checkpoint_every: 2, val_every: 4, log_every: 1}
      options:
        num_depth: 16
        hypotheses: [8, 4, 4]
        interval_ratios: [2.0, 1.0, 0.5]
        feat_base: 4
        reg_base: 4
mono_depth:
  rooms: {n_scenes: 3, views: 2, width: 32, height: 24, supersample: 1}
  data: {height: 24, width: 32, room_test: 1, room_val: 1, tabletop_test: 1, tabletop_val: 1}
  eval: {bench_batch: 2, bench_runs: 1, figure_views: 1}
  models:
    grid_lstm_digits: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {grid: {hidden: 4, layers: 2, directions: 2}, width: 16}}
    grid_lstm_digits_priority: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {grid: {hidden: 4, layers: 2, directions: 2, priority: true}, width: 16}}
    grid_lstm_digits_parallel: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {grid: {hidden: 4, layers: 1, directions: 2}, width: 16}}
    grid_lstm_digits_dir1: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {grid: {hidden: 4, layers: 2, directions: 1}, width: 16}}
    grid_lstm_digits_dir2: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {grid: {hidden: 4, layers: 2, directions: 2}, width: 16}}
    lenet: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {channels: [4, 4], width: 8}}
    grid_lstm_addition: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {hidden: 8}}
    stacked_lstm: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {hidden: 8}}
    grid_lstm_addition_seed1: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {hidden: 8}}
    stacked_lstm_seed1: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {hidden: 8}}
    grid_lstm_addition_seed2: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {hidden: 8}}
    stacked_lstm_seed2: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {hidden: 8}}
    grid_lstm_depth: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {grid: {hidden: 4, layers: 2, directions: 2}, refine_channels: 2}}
    eigen: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {coarse_channels: [4, 4, 4], coarse_fc: 8, fine_channels: 4}}
    grid_lstm_depth_seed1: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {grid: {hidden: 4, layers: 2, directions: 2}, refine_channels: 2}}
    eigen_seed1: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {coarse_channels: [4, 4, 4], coarse_fc: 8, fine_channels: 4}}
    grid_lstm_depth_seed2: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {grid: {hidden: 4, layers: 2, directions: 2}, refine_channels: 2}}
    eigen_seed2: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {coarse_channels: [4, 4, 4], coarse_fc: 8, fine_channels: 4}}
    pretrained_conv: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {width: 4, refine_channels: 2}}
    pretrained_grid_lstm: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {width: 4, grid: {hidden: 4, layers: 1, directions: 2}, refine_channels: 2}}
    pretrained_grid_lstm_seed1: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {width: 4, grid: {hidden: 4, layers: 1, directions: 2}, refine_channels: 2}}
    pretrained_grid_lstm_seed2: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {width: 4, grid: {hidden: 4, layers: 1, directions: 2}, refine_channels: 2}}
    pretrained_conv_seed1: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {width: 4, refine_channels: 2}}
    pretrained_conv_seed2: {train: {steps: 3, batch_size: 4, checkpoint_every: 2, val_every: 3, log_every: 1}, options: {width: 4, refine_channels: 2}}
splat:
  data: {image_size: 32, val_scenes: 1, test_scenes: 1, real_scenes: []}
  models:
    teacher:
      train: {steps: 6, batch_size: 4, checkpoint_every: 3, val_every: 6, log_every: 2}
      options: {dim: 32, depth: 4, heads: 2, decoder_width: 8}
    teacher_branch: &tiny_splat
      train: {steps: 3, checkpoint_every: 2, val_every: 3, log_every: 1}
      options: {decoder_width: 8, sem_dim: 4, ins_dim: 4, reg_dim: 8, rank: 2, window: 2, intra_layers: 1,
        context_max: 3}
    frozen: *tiny_splat
    full: *tiny_splat
    lora: *tiny_splat
    per_scene_opt:
      options: {steps: 3, curve: [0, 3]}
  eval: {views: [2, 4, 8, 16], targets: 2, episodes: 1, probe_steps: 5, probe_bootstrap: 50}
reconstruct: {long_side: 128, num_depth: 32, poisson_depth: 7, max_views: 12}

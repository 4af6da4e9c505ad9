# The `large` profile: overrides of params.yaml for a GPU machine. Merged recursively into the base
# sections (lists replace whole lists). Every section is listed: each DVC stage tracks its own.
ingest:
  max_image_size: 3072      # Strecha at full resolution
  sources:
    - {name: ring, kind: synthetic_ring, options: {n_views: 48, width: 1280, height: 960}}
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
    - {name: tabletop, kind: synthetic_tabletop, options: &large_tabletop {n_scenes: 40, views: 49, width: 640,
       height: 512, supersample: 2}}
    - {name: trees, kind: synthetic_trees, options: {trees: &large_trees {n_trees: 1000},
       render: &large_render {image_size: 256}}}
poses:
  exhaustive_max_images: 150
  sequential_overlap: 20
  sift: {max_image_size: 3200, max_num_features: 16384}
volumetric:
  trees: *large_trees
  render: *large_render
  data: {grid: 64, views_per_tree: 8, depth_size: 320, image_size: 128, shard_size: 128}
  models:
    m3d_s_wbce:
      options:
        widths: [64, 128, 256]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m3d_s_scan_wbce:
      options:
        widths: [64, 128, 256]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m3d_s_bce:
      options:
        widths: [64, 128, 256]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m3d_s_f1:
      options:
        widths: [64, 128, 256]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m3d_s_hybrid:
      options:
        widths: [64, 128, 256]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m3d_ns_wbce:
      options:
        widths: [64, 128, 256]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m3d_d_wbce:
      options:
        widths: [64, 128, 256]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m2d_voxel_leafy:
      options:
        base_width: 64
        latent: 512
        hidden: [1024, 2048, 4096, 4096, 8096]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m2d_voxel_leafy_bce:
      options:
        base_width: 64
        latent: 512
        hidden: [1024, 2048, 4096, 4096, 8096]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m2d_voxel_leafless:
      options:
        base_width: 64
        latent: 512
        hidden: [1024, 2048, 4096, 4096, 8096]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m2d_points:
      options:
        base_width: 64
        latent: 512
        hidden: [1024, 2048, 4096, 4096, 8096]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m2d_points_emd:
      options:
        base_width: 64
        latent: 512
        hidden: [1024, 2048, 4096, 4096, 8096]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m2d_points_dcd:
      options:
        base_width: 64
        latent: 512
        hidden: [1024, 2048, 4096, 4096, 8096]
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
    m2d_mesh:
      options:
        base_width: 64
        latent: 512
        hidden: [1024, 2048, 4096, 8192]
        n_vertices_subdiv: 3
      train: {steps: 10000, batch_size: 16, lr: 5.0e-05, weight_decay: 1.0e-05, checkpoint_every: 1000, val_every: 100,
        log_every: 50}
  eval: {batch_size: 8}
mvs:
  tabletop: *large_tabletop
  data:
    n_src: 4
    height: 512
    width: 640
    real_long_side: 1024
    stereo_width: 448
    neighbors: 10
    max_triangulated: 100000
    view_selection: {sparse_points: 20000}
  fusion: {min_consistent: 3, neighbors: 10}
  eval: {spacing: 0.0005, outlier_cut: 0.02, fscore_tau: 0.002, gt_points: 5000000, figure_views: 6, bench_height: 512,
    bench_width: 640, bench_threads: 0, batch_size: 1}
  models:
    plane_sweep:
      options: {num_depth: 192, window: 7}
    mvsnet:
      device: auto      # CUDA when torch sees one (the large profile is for a GPU box)
      train: {steps: 20000, batch_size: 4, checkpoint_every: 1000, val_every: 1000, log_every: 50, threads: 0}
      options: {num_depth: 192, feat_base: 8, feat_out: 32, reg_base: 8, refine_channels: 32}
    rmvsnet:
      device: auto      # CUDA when torch sees one (the large profile is for a GPU box)
      # the papers' lr at the papers' budget (the default profile's 0.005 was chosen for 300 CPU steps)
      train: {steps: 20000, batch_size: 4, lr: 0.001, checkpoint_every: 1000, val_every: 1000, log_every: 50, threads: 0}
      options:
        num_depth: 192
        feat_base: 8
        feat_out: 32
        gru_channels: [16, 4, 2]
        refine_channels: 32
    rmvsnet_paper:
      device: auto      # CUDA when torch sees one (the large profile is for a GPU box)
      train: {steps: 20000, batch_size: 4, lr: 0.001, checkpoint_every: 1000, val_every: 1000, log_every: 50, threads: 0}
      options: {num_depth: 192, feat_base: 8, feat_out: 32, gru_channels: [16, 4, 2]}
    casmvsnet:
      device: auto      # CUDA when torch sees one (the large profile is for a GPU box)
      train: {steps: 20000, batch_size: 4, checkpoint_every: 1000, val_every: 1000, log_every: 50, threads: 0}
      options:
        num_depth: 192
        hypotheses: [48, 32, 8]
        interval_ratios: [4.0, 2.0, 1.0]
        feat_base: 8
        reg_base: 8
mono_depth:
  rooms: {n_scenes: 60, views: 20, width: 256, height: 192}
  data: {height: 96, width: 128, room_test: 6, room_val: 4}
  eval: {bench_batch: 64, bench_threads: 0}
  addition: {digits: 15}           # the seed's 15-digit sums
  models:
    grid_lstm_digits: {device: auto, train: {steps: 20000, batch_size: 128, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {grid: {hidden: 100, layers: 4, directions: 4}, patch: 2, width: 4096}}
    grid_lstm_digits_priority: {device: auto, train: {steps: 20000, batch_size: 128, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {grid: {hidden: 100, priority: true}, patch: 2, width: 4096}}
    grid_lstm_digits_parallel: {device: auto, train: {steps: 20000, batch_size: 128, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {grid: {hidden: 100, layers: 1}, patch: 2, width: 1024}}
    grid_lstm_digits_dir1: {device: auto, train: {steps: 20000, batch_size: 128, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {grid: {hidden: 100, directions: 1}, patch: 2, width: 4096}}
    grid_lstm_digits_dir2: {device: auto, train: {steps: 20000, batch_size: 128, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {grid: {hidden: 100, directions: 2}, patch: 2, width: 4096}}
    lenet: {device: auto, train: {steps: 20000, batch_size: 128, checkpoint_every: 1000, val_every: 1000, log_every: 50}}
    grid_lstm_addition: {device: auto, train: {steps: 100000, batch_size: 15, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {hidden: 128, layers: 4}}
    stacked_lstm: {device: auto, train: {steps: 100000, batch_size: 15, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {hidden: 128, layers: 2}}
    grid_lstm_addition_seed1: {device: auto, train: {steps: 100000, batch_size: 15, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {hidden: 128, layers: 4}}
    stacked_lstm_seed1: {device: auto, train: {steps: 100000, batch_size: 15, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {hidden: 128, layers: 2}}
    grid_lstm_addition_seed2: {device: auto, train: {steps: 100000, batch_size: 15, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {hidden: 128, layers: 4}}
    stacked_lstm_seed2: {device: auto, train: {steps: 100000, batch_size: 15, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {hidden: 128, layers: 2}}
    grid_lstm_depth: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {grid: {hidden: 64}, patch: 4, refine_channels: 16}}
    eigen: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {coarse_channels: [32, 64, 64], coarse_fc: 512, fine_channels: 63}}
    grid_lstm_depth_seed1: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {grid: {hidden: 64}, patch: 4, refine_channels: 16}}
    eigen_seed1: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {coarse_channels: [32, 64, 64], coarse_fc: 512, fine_channels: 63}}
    grid_lstm_depth_seed2: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {grid: {hidden: 64}, patch: 4, refine_channels: 16}}
    eigen_seed2: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {coarse_channels: [32, 64, 64], coarse_fc: 512, fine_channels: 63}}
    pretrained_conv: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {width: 64}}
    pretrained_conv_seed1: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {width: 64}}
    pretrained_conv_seed2: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {width: 64}}
    pretrained_grid_lstm: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {width: 64, grid: {hidden: 64}}}
    pretrained_grid_lstm_seed1: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {width: 64, grid: {hidden: 64}}}
    pretrained_grid_lstm_seed2: {device: auto, train: {steps: 20000, batch_size: 32, checkpoint_every: 1000, val_every: 1000, log_every: 50}, options: {width: 64, grid: {hidden: 64}}}
splat:
  data: {image_size: 128, test_scenes: 4}
  models:
    teacher:
      device: auto
      train: {steps: 20000, batch_size: 64, checkpoint_every: 2000, val_every: 2000, log_every: 50}
      options: {dim: 384, depth: 12, heads: 6, decoder_width: 64}
    teacher_branch: &large_splat
      device: auto
      train: {steps: 20000, checkpoint_every: 1000, val_every: 1000, log_every: 50, lr: 0.0001}
      options: {decoder_width: 64, sem_dim: 64, ins_dim: 8, reg_dim: 64, rank: 16, window: 16, context: 2,
        context_max: 32,
        gaussian_stride: 1}
    frozen: *large_splat
    full: *large_splat
    lora: *large_splat
    per_scene_opt:
      options: {steps: 2000, stride: 1}
  eval: {views: [2, 4, 8, 16], episodes: 8, probe_steps: 1000}
reconstruct: {}

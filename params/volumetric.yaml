# Base values (the `default` profile) of the `volumetric` family; merged by reconbench.config.load_raw
# into params.yaml's `volumetric` section (which holds only what it shares with ingest).
volumetric:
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
    # scan-like D3D inputs (simulated laser scans; ranges drawn per sample; fitted to the real scans: docs/families/volumetric.md)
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
  # Every run trains 100 steps, so the studies compare equal budgets: the voxel-output runs (M3D and M2D voxel)
  # in batches of 4, the point and mesh decoders in batches of 8 (sized to the family's share of the default
  # profile; config.check_equal_budgets enforces it).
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
      train: {steps: 100, batch_size: 4, lr: 0.002, checkpoint_every: 50, val_every: 25, log_every: 10}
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
      train: {steps: 100, batch_size: 4, lr: 0.002, checkpoint_every: 50, val_every: 50, log_every: 10}
    m3d_s_bce:
      model: m3d_s
      loss: bce
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      train: {steps: 100, batch_size: 4, lr: 0.002, checkpoint_every: 50, val_every: 50, log_every: 10}
    m3d_s_f1:
      model: m3d_s
      loss: f1
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      train: {steps: 100, batch_size: 4, lr: 0.002, checkpoint_every: 50, val_every: 50, log_every: 10}
    m3d_s_hybrid:
      model: m3d_s
      loss: hybrid
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      loss_options: {weight_power: 0.5, f1_weight: 1.0}
      train: {steps: 100, batch_size: 4, lr: 0.002, checkpoint_every: 50, val_every: 50, log_every: 10}
    m3d_ns_wbce:
      model: m3d_ns
      loss: wbce
      options:
        widths: [16, 32, 64]
        convs_per_level: 2
        batch_norm: true
        one_hot: true
      loss_options: {weight_power: 0.5}
      train: {steps: 100, batch_size: 4, lr: 0.002, checkpoint_every: 50, val_every: 25, log_every: 10}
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
      train: {steps: 100, batch_size: 4, lr: 0.002, checkpoint_every: 50, val_every: 25, log_every: 10}
    m2d_voxel_leafy:
      model: m2d_voxel
      loss: wbce
      image: leafy
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
      loss_options: {weight_power: 0.5}
      train: {steps: 100, batch_size: 4, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
    m2d_voxel_leafy_bce:      # study 1 of the seed trains M2D with BCE too
      model: m2d_voxel
      loss: bce
      image: leafy
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
      train: {steps: 100, batch_size: 4, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
    m2d_voxel_leafless:
      model: m2d_voxel
      loss: wbce
      image: leafless
      options:
        base_width: 32
        latent: 512
        hidden: [512, 1024]
      loss_options: {weight_power: 0.5}
      train: {steps: 100, batch_size: 4, lr: 0.001, checkpoint_every: 50, val_every: 50, log_every: 10}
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
      # exp(-alpha d) vanishes (docs/results/volumetric.md)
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

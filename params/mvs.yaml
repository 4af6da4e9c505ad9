# Base values (the `default` profile) of the `mvs` family; merged by reconbench.config.load_raw
# into params.yaml's `mvs` section (which holds only what it shares with ingest).
mvs:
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
      train: {steps: 1100, batch_size: 2, lr: 0.001, lr_schedule: cosine, grad_clip: 1.0, checkpoint_every: 275, val_every: 275,
        log_every: 10, seed: 0, threads: 0}
      options: {num_depth: 48, feat_base: 8, feat_out: 16, reg_base: 8, refine: true, refine_channels: 16}
    # lr 0.005 for both R-MVSNet runs (the others keep lr 0.001), chosen by the training schedule study
    # (docs/results/mvs.md); the steps of every run are sized to the family's share of the default profile
    rmvsnet:
      model: rmvsnet
      train: {steps: 450, batch_size: 2, lr: 0.005, lr_schedule: cosine, grad_clip: 1.0, checkpoint_every: 150, val_every: 150,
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
      train: {steps: 450, batch_size: 2, lr: 0.005, lr_schedule: cosine, grad_clip: 1.0, checkpoint_every: 150, val_every: 150,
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
      train: {steps: 250, batch_size: 2, lr: 0.001, lr_schedule: cosine, grad_clip: 1.0, checkpoint_every: 125, val_every: 125,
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
    outlier_cut: 0.05     # ~10 pixel footprints at 128 x 96 (DTU's 20 mm is ~100 at its resolution); docs/results/mvs.md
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

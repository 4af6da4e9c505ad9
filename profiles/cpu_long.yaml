# The `cpu_long` profile: the default profile at its budgets before the 45-minute resize (2026-12-22): MVSNet
# 2500 steps, the R-MVSNet pair 1000, CasMVSNet 500; the voxel-output volumetric runs in batches of 8; mono_depth
# digits 1200 and depth 1000 steps; a bit over an hour with `--jobs 2` on 2 cores. At these budgets (the metrics
# of commit 7151b80) every learned MVS run beat the plane sweep on the fused cloud's overall error, which the
# default profile's share cannot hold. Merged recursively into the base sections; every section is listed.
ingest: {}
poses: {}
volumetric:
  models:
    m3d_s_wbce: {train: {batch_size: 8}}
    m3d_s_scan_wbce: {train: {batch_size: 8}}
    m3d_s_bce: {train: {batch_size: 8}}
    m3d_s_f1: {train: {batch_size: 8}}
    m3d_s_hybrid: {train: {batch_size: 8}}
    m3d_ns_wbce: {train: {batch_size: 8}}
    m3d_d_wbce: {train: {batch_size: 8}}
    m2d_voxel_leafy: {train: {batch_size: 8}}
    m2d_voxel_leafy_bce: {train: {batch_size: 8}}
    m2d_voxel_leafless: {train: {batch_size: 8}}
mvs:
  models:
    mvsnet: {train: {steps: 2500, checkpoint_every: 250, val_every: 500}}
    rmvsnet: {train: {steps: 1000, checkpoint_every: 250, val_every: 500}}
    rmvsnet_paper: {train: {steps: 1000, checkpoint_every: 250, val_every: 500}}
    casmvsnet: {train: {steps: 500, checkpoint_every: 100, val_every: 250}}
mono_depth:
  models:
    grid_lstm_digits: {train: {steps: 1200, checkpoint_every: 400, val_every: 1200}}
    grid_lstm_digits_priority: {train: {steps: 1200, checkpoint_every: 400, val_every: 1200}}
    grid_lstm_digits_parallel: {train: {steps: 1200, checkpoint_every: 400, val_every: 1200}}
    grid_lstm_digits_dir1: {train: {steps: 1200, checkpoint_every: 400, val_every: 1200}}
    grid_lstm_digits_dir2: {train: {steps: 1200, checkpoint_every: 400, val_every: 1200}}
    lenet: {train: {steps: 1200, checkpoint_every: 400, val_every: 1200}}
    grid_lstm_depth: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    eigen: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    pretrained_conv: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    pretrained_grid_lstm: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    pretrained_conv_seed1: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    pretrained_grid_lstm_seed1: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    pretrained_conv_seed2: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    pretrained_grid_lstm_seed2: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    grid_lstm_depth_seed1: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    eigen_seed1: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    grid_lstm_depth_seed2: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
    eigen_seed2: {train: {steps: 1000, checkpoint_every: 250, val_every: 250}}
splat: {}
reconstruct: {}

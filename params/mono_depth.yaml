# Base values (the `default` profile) of the `mono_depth` family; merged by reconbench.config.load_raw
# into params.yaml's `mono_depth` section (which holds only what it shares with ingest).
mono_depth:
  # procedural indoor rooms, rendered by dataset@mono_depth (RoomConfig, lib/reconbench/synthetic/room.py)
  # 64 rooms (8 test); why not fewer: docs/results/mono_depth.md
  rooms: {n_scenes: 64, views: 6, width: 128, height: 96, fov_deg: 58.0, room_size: [3.0, 7.0], room_height: [2.2, 3.1],
    pitch_deg: [-10.0, 25.0],
    furniture: [3, 8], lights: [1, 3], supersample: 2, seed: 0}
  data: {height: 48, width: 64, room_test: 8, room_val: 1, tabletop_kind: synthetic_tabletop, tabletop_test: 2,
    tabletop_val: 1, train_kinds: [synthetic_ring], real_kind: rgbd, min_valid_share: 0.05, max_depth: 10.0,
    color_jitter: 0.4, pretrained_features: true, real_train_sources: [osd_tabletop], real_holdout_every: 3}
  digits: {test_fraction: 0.2, seed: 0, max_shift: -1}     # -1: the seed's 0-4 px on 28 px, scaled (1 px)
  # 2-digit sums (the seed: 15), sized so both models pass 0.5 digit accuracy in the family's CPU budget
  # (the sizing runs: docs/results/mono_depth.md)
  addition: {digits: 2, n_test: 100, seed: 0}
  # digits: the seed's 3-LSTM (4 sequential corner layers) and its ablations; depth: Grid LSTM vs Eigen CNN
  models:
    grid_lstm_digits:
      model: grid_lstm_digits
      train: {steps: 600, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 600, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: false, cell_output: paper}, patch: 2, width: 512}
    grid_lstm_digits_priority:
      model: grid_lstm_digits
      train: {steps: 600, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 600, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: true, cell_output: paper}, patch: 2, width: 512}
    # 4 corner scans side by side in one layer (the same 4 scans as sequential); its 4x wider cell output
    # feeds a 128-wide head so that both have the same parameter count (within 1%)
    grid_lstm_digits_parallel:
      model: grid_lstm_digits
      train: {steps: 600, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 600, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 1, directions: 4, multidir: parallel, priority: false, cell_output: paper}, patch: 2, width: 128}
    grid_lstm_digits_dir1:
      model: grid_lstm_digits
      train: {steps: 600, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 600, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 1, multidir: sequential, priority: false, cell_output: paper}, patch: 2, width: 512}
    grid_lstm_digits_dir2:
      model: grid_lstm_digits
      train: {steps: 600, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 600, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 2, multidir: sequential, priority: false, cell_output: paper}, patch: 2, width: 512}
    lenet:
      model: lenet
      train: {steps: 600, batch_size: 64, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 600, log_every: 10, seed: 0, threads: 1}
      options: {channels: [16, 32], width: 128}
    grid_lstm_addition:
      model: grid_lstm_addition
      train: {steps: 1000, batch_size: 32, lr: 0.002, lr_schedule: cosine, checkpoint_every: 500, val_every: 1000, log_every: 10, seed: 0, threads: 1}
      options: {hidden: 64, layers: 2, tie_depth: true, cell_output: paper}
    stacked_lstm:
      model: stacked_lstm
      train: {steps: 1000, batch_size: 32, lr: 0.002, lr_schedule: cosine, checkpoint_every: 500, val_every: 1000, log_every: 10, seed: 0, threads: 1}
      options: {hidden: 64, layers: 2}
    grid_lstm_addition_seed1:
      model: grid_lstm_addition
      train: {steps: 1000, batch_size: 32, lr: 0.002, lr_schedule: cosine, checkpoint_every: 500, val_every: 1000, log_every: 10, seed: 1, threads: 1}
      options: {hidden: 64, layers: 2, tie_depth: true, cell_output: paper}
    stacked_lstm_seed1:
      model: stacked_lstm
      train: {steps: 1000, batch_size: 32, lr: 0.002, lr_schedule: cosine, checkpoint_every: 500, val_every: 1000, log_every: 10, seed: 1, threads: 1}
      options: {hidden: 64, layers: 2}
    grid_lstm_addition_seed2:
      model: grid_lstm_addition
      train: {steps: 1000, batch_size: 32, lr: 0.002, lr_schedule: cosine, checkpoint_every: 500, val_every: 1000, log_every: 10, seed: 2, threads: 1}
      options: {hidden: 64, layers: 2, tie_depth: true, cell_output: paper}
    stacked_lstm_seed2:
      model: stacked_lstm
      train: {steps: 1000, batch_size: 32, lr: 0.002, lr_schedule: cosine, checkpoint_every: 500, val_every: 1000, log_every: 10, seed: 2, threads: 1}
      options: {hidden: 64, layers: 2}
    grid_lstm_depth:
      model: grid_lstm_depth
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 0, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: false, cell_output: paper}, patch: 4, refine_channels: 8}
    eigen:
      model: eigen
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 0, threads: 1}
      options: {coarse_channels: [16, 32, 32], coarse_fc: 48, fine_channels: 32}
    # the seed's question on equal pretrained features: a frozen ImageNet VGG16 encoder under a convolutional
    # or a Grid LSTM context module (the decoder trains on the dataset's cached encoder maps)
    pretrained_conv:
      model: pretrained_depth
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 0, threads: 1}
      options: {context: conv, width: 32, conv_layers: 2, refine_channels: 8, feature_cache: true}
    pretrained_grid_lstm:
      model: pretrained_depth
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 0, threads: 1}
      options: {context: grid_lstm, width: 32, grid: {hidden: 32, layers: 2, directions: 4, multidir: sequential, priority: false, cell_output: paper}, refine_channels: 8, feature_cache: true}
    pretrained_conv_seed1:
      model: pretrained_depth
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 1, threads: 1}
      options: {context: conv, width: 32, conv_layers: 2, refine_channels: 8, feature_cache: true}
    pretrained_grid_lstm_seed1:
      model: pretrained_depth
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 1, threads: 1}
      options: {context: grid_lstm, width: 32, grid: {hidden: 32, layers: 2, directions: 4, multidir: sequential, priority: false, cell_output: paper}, refine_channels: 8, feature_cache: true}
    pretrained_conv_seed2:
      model: pretrained_depth
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 2, threads: 1}
      options: {context: conv, width: 32, conv_layers: 2, refine_channels: 8, feature_cache: true}
    pretrained_grid_lstm_seed2:
      model: pretrained_depth
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 2, threads: 1}
      options: {context: grid_lstm, width: 32, grid: {hidden: 32, layers: 2, directions: 4, multidir: sequential, priority: false, cell_output: paper}, refine_channels: 8, feature_cache: true}
    # the same two depth models at training seeds 1 and 2: the report's depth verdicts use the mean over
    # seeds (why: docs/results/mono_depth.md)
    grid_lstm_depth_seed1:
      model: grid_lstm_depth
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 1, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: false, cell_output: paper}, patch: 4, refine_channels: 8}
    eigen_seed1:
      model: eigen
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 1, threads: 1}
      options: {coarse_channels: [16, 32, 32], coarse_fc: 48, fine_channels: 32}
    grid_lstm_depth_seed2:
      model: grid_lstm_depth
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 2, threads: 1}
      options: {grid: {hidden: 32, layers: 4, directions: 4, multidir: sequential, priority: false, cell_output: paper}, patch: 4, refine_channels: 8}
    eigen_seed2:
      model: eigen
      loss: si_log
      train: {steps: 600, batch_size: 8, lr: 0.002, lr_schedule: cosine, checkpoint_every: 200, val_every: 200, log_every: 10, seed: 2, threads: 1}
      options: {coarse_channels: [16, 32, 32], coarse_fc: 48, fine_channels: 32}
  eval: {min_depth: 0.05, max_depth: 10.0, bench_batch: 16, bench_runs: 3, bench_threads: 1, figure_views: 3,
    nyu_protocol: ["nyu_frames_*", "rgbd_real_nyu"], bootstrap: 2000}

# Base values (the `default` profile) of the `splat` family; merged by reconbench.config.load_raw
# into params.yaml's `splat` section (which holds only what it shares with ingest).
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
      # each step draws 2..8 context views (about 1.9x the CPU of a 2-view step, measured with
      # `python -m reconbench.families.splat.bench`), so the budget moved from 300 + 3 x 300 steps to 100 for the
      # branch (decoder / heads / H_reg warm start) and 200 for each student (equal budgets, Table 8)
      train: {steps: 100, batch_size: 1, lr: 0.0005, lr_schedule: cosine, grad_clip: 1.0,
        checkpoint_every: 50, val_every: 100, log_every: 10, seed: 0, threads: 0}
      options: &splat_opts {mode: frozen, rank: 8, teacher: teacher, init_from: "", freeze_reg_head: false, window: 3,
        intra_layers: 2, n_local: 2, decoder_width: 32, sem_dim: 8, ins_dim: 8, reg_dim: 32, gaussian_stride: 2,
        scale_max: 0.06, depth_min: 0.2, depth_max: 1.5, context: 2, context_max: 8, targets: 2, tile_size: 8}
    frozen:
      model: splatnet
      train: &splat_train {steps: 200, batch_size: 1, lr: 0.0005, lr_schedule: cosine, grad_clip: 1.0,
        checkpoint_every: 100, val_every: 200, log_every: 10, seed: 0, threads: 0}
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
      # the feed-forward model's inputs (context RGB + cameras): no ground-truth depth, no class masks;
      # `curve`: the targets' PSNR after that many steps, with the fit's time so far (equal-time reading)
      options: {steps: 50, lr: 0.01, stride: 2, max_gaussians: 4096, init: pose, labels: false, views_per_step: 2, curve: [0, 5, 20, 50],
        scale: 0.01, opacity: 0.5, w_dssim: 0.2, w_sem: 0.2, tile_size: 8}
  # probe_frames: real frames no model saw (read by path at evaluation; missing -> skipped with a log line)
  eval: {views: [2, 4, 8, 16], targets: 2, episodes: 2, probe_steps: 150, probe_lr: 0.05,
    probe_frames: ../shared/data/rgbd_osd_tabletop, probe_bootstrap: 500, seed: 0}

"""Multi-view stereo family (seed 002): plane sweep, MVSNet, R-MVSNet, CasMVSNet, depth fusion.

Modules (the family surface, see reconbench.families):
    config.MVSConfig               typed config of params section `mvs`
    dataset.build(cfg, ctx)        canonical scenes -> samples (data/datasets/mvs/)
    data.load_samples(dir, split)  the samples as MVSBatchArrays (the models' input contract)
    models.MODELS                  registered models; plane_sweep.py holds the classical baseline
    train.train_all(cfg, ctx)      trains the learned runs through reconbench.training.train
    fusion.fuse(...)               geometric-consistency depth fusion -> point cloud
    evaluate.evaluate_all(cfg, ctx)  depth, point-cloud, real-scene, stereo, runtime and memory metrics
    report.section(metrics, ctx, fig_dir)  the report's MVS section
Procedural scenes: reconbench.synthetic.tabletop (ingest kind `synthetic_tabletop`).
"""

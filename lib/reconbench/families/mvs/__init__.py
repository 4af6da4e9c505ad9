"""Multi-view stereo family (seed 002): plane sweep, MVSNet, R-MVSNet, CasMVSNet, depth fusion.

Modules (the family surface, see reconbench.families.base):
    config.MVSConfig               typed config of params section `mvs`
    dataset.build(cfg, ctx)        canonical scenes -> samples (data/datasets/mvs/)
    data.load_samples(dir, split)  the samples as MVSBatchArrays (the models' input contract)
    registry.MODELS                the models as data (options dataclasses, registry entries, run config)
    models.py, plane_sweep.py      the learned networks and the classical baseline
    predict.predict(model, arrays) depth and confidence of any MVS model (the family's base.Predict)
    train.TRAINING                 training hooks for the shared families.base.train_all
    fusion.fuse(...)               geometric-consistency depth fusion -> point cloud
    evaluate.evaluate_all(cfg, ctx)  depth, point-cloud, real-scene, stereo, runtime and memory metrics
    report.section(metrics, ctx, fig_dir)  the report's MVS section
Procedural scenes: reconbench.synthetic.tabletop (ingest kind `synthetic_tabletop`).
"""

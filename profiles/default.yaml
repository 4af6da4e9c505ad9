# The `default` profile (CPU-sized: the whole pipeline within 45 minutes on 2 cores with `--jobs 2`): no overrides, the base values of
# params.yaml. Every profile lists every section (possibly `{}`): each DVC stage tracks its section here.
ingest: {}
poses: {}
volumetric: {}
mvs: {}
mono_depth: {}
splat: {}
reconstruct: {}

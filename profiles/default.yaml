# The `default` profile (CPU-sized, about an hour on 2 cores): no overrides, the base values of
# params.yaml. Every profile lists every section (possibly `{}`): each DVC stage tracks its section here.
ingest: {}
poses: {}
volumetric: {}
mvs: {}
mono_depth: {}
splat: {}
reconstruct: {}

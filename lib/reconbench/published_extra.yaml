# Published tables that the seeds print and ../shared/reference/published.yaml does not hold (that file is
# shared and read-only here). `reconbench.tables.published` merges this file under it: a key present in both
# comes from the shared file.

mono_depth_make3d:           # seed 001, appendix "State-of-the-art results on Make3D dataset" (from its ref. [15])
  source: 001_52fa96dc27ad280f.txt
  # C1: pixels with ground truth below 70 m; C2: all pixels (Liu et al. 2015's two criteria)
  metrics: [abs_rel_c1, log10_c1, rmse_c1, abs_rel_c2, log10_c2, rmse_c2]
  rows:
    Make3D:                     [null, null, null, 0.370, 0.187, null]
    Semantic Labelling:         [null, null, null, 0.379, 0.148, null]
    DepthTransfer:              [0.355, 0.127, 9.20, 0.361, 0.148, 15.10]
    Discrete-continuous CRF:    [0.335, 0.137, 9.49, 0.338, 0.134, 13.29]
    Convolutional Neural Field: [0.314, 0.119, 8.60, 0.307, 0.125, 12.89]  # seed prints C1 rms 0.860, a typo for 8.60

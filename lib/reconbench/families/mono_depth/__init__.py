"""The mono_depth family (seed 001): multi-directional Grid LSTM (cell-by-cell and wavefront kernels)
vs CNNs on digits, 15-digit addition and monocular depth.

registry.py (models as data) / config.py / dataset.py / train.py / predict.py / evaluate.py / report.py form
the family surface of families/base.py; grid_lstm.py, models.py, losses.py, data.py hold the models and
data; bench.py measures cost in a fresh process; sanity.py trains the digit / addition studies alone.
"""

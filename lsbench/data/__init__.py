"""Inputs of the benchmark: the paper's families, labelled datasets and a suite's splits.

- :mod:`lsbench.data.families`: samplers of (k, μ, g) profiles (the paper's families and
  the out-of-distribution ones);
- :mod:`lsbench.data.datasets`: labelled, hashed, cached datasets (labels from the exact
  operator);
- :mod:`lsbench.data.splits`: the train/val/test splits a suite's tasks read.
"""

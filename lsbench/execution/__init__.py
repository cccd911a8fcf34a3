"""Running a suite: cells, worker isolation and executors.

- :mod:`lsbench.execution.runner`: expands a suite into (approximator × task × seed)
  cells, runs them and writes records to the store;
- :mod:`lsbench.execution.isolation`: worker processes with time limits and crash safety;
- :mod:`lsbench.execution.dask`: the same cells on a Dask distributed cluster.
"""
